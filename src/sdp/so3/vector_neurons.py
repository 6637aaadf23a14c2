"""Vector-neuron layers (Deng et al., 2021): SO(3)-equivariant maps of degree-1 features, used by the EquiBot-style
baseline.

A vector-neuron feature is a list of ``C`` 3-vectors, laid out ``(..., C, 3)`` (channels, then x y z); a rotation ``R``
acts on every vector: ``V -> V R^T``. Everything here commutes with that action exactly:

- :class:`VNLinear`: channel mixing ``W V`` (no bias: a bias vector would pick a direction);
- :class:`VNLeakyReLU`: for each channel a learned direction ``k = U V``; the part of ``v`` pointing against ``k``
  is removed (leaky: kept with weight ``negative_slope``);
- :class:`VNLayerNorm`: divides by the RMS of the channel norms (an invariant), times a per-channel gain;
- :class:`VNInvariant`: invariant scalars ``<a, b / |b|>`` of two learned linear combinations ``a = A V``, ``b = B V``;
- :func:`vn_max_pool` (:class:`VNMaxPool`): per channel, the vector whose projection on a direction (the channel's
  mean) is largest; :func:`vn_mean_pool`.

These are the degree-1 analogues of :mod:`sdp.so3` layers; the SDP paper's point is what degrees ``l >= 2`` add.
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["VNLinear", "VNLeakyReLU", "VNLayerNorm", "VNInvariant", "VNMaxPool", "vn_max_pool", "vn_mean_pool",
           "check_vectors"]


def check_vectors(v: torch.Tensor, channels: int, who: str) -> None:
    """Raise a ``ValueError`` naming ``who`` unless ``v`` has shape ``(..., channels, 3)``."""
    if v.dim() < 2 or v.shape[-1] != 3 or v.shape[-2] != channels:
        raise ValueError(f"{who}: expected vector features (..., {channels}, 3), got {tuple(v.shape)}")


class VNLinear(nn.Module):
    """``(..., C_in, 3) -> (..., C_out, 3)``: ``out_o = sum_c W[o, c] v_c``, the same weights on x, y and z."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.weight = nn.Parameter(torch.randn(out_channels, in_channels) / math.sqrt(in_channels))

    def extra_repr(self) -> str:
        return f"{self.in_channels} -> {self.out_channels} vectors"

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        check_vectors(v, self.in_channels, "VNLinear")
        return torch.matmul(self.weight.to(v.dtype), v)  # (O, C) @ (..., C, 3) -> (..., O, 3)


class VNLeakyReLU(nn.Module):
    """Vector-neuron leaky ReLU: ``(..., C, 3) -> (..., C, 3)``.

    With ``k = U v`` (one learned direction per channel, or one for all with ``shared=True``) and ``d = <v, k>``:
    ``relu(v) = v`` if ``d >= 0`` else ``v - d k / (|k|^2 + eps)``; output ``a v + (1 - a) relu(v)``, ``a`` the slope.
    """

    def __init__(self, channels: int, negative_slope: float = 0.2, shared: bool = False, eps: float = 1e-6):
        super().__init__()
        if not 0.0 <= negative_slope < 1.0:
            raise ValueError(f"negative_slope must be in [0, 1), got {negative_slope}")
        self.channels, self.negative_slope, self.eps = channels, negative_slope, eps
        self.direction = VNLinear(channels, 1 if shared else channels)

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        check_vectors(v, self.channels, "VNLeakyReLU")
        k = self.direction(v)  # (..., C or 1, 3)
        d = (v * k).sum(-1, keepdim=True)  # (..., C, 1), invariant
        removed = v - d / (k.pow(2).sum(-1, keepdim=True) + self.eps) * k
        relu = torch.where(d >= 0, v, removed)
        return self.negative_slope * v + (1.0 - self.negative_slope) * relu


class VNLayerNorm(nn.Module):
    """``(..., C, 3) -> (..., C, 3)``: ``g_c v_c / sqrt(mean_c |v_c|^2 + eps)``; the statistics are over the
    channels."""

    def __init__(self, channels: int, eps: float = 1e-6):
        super().__init__()
        self.channels, self.eps = channels, eps
        self.gain = nn.Parameter(torch.ones(channels))

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        check_vectors(v, self.channels, "VNLayerNorm")
        rms = (v.pow(2).sum(-1).mean(-1, keepdim=True) + self.eps).sqrt()  # (..., 1)
        return v * (self.gain.to(v.dtype) / rms)[..., None]


class VNInvariant(nn.Module):
    """Rotation-invariant scalars of vector features: ``(..., C, 3) -> (..., S)``,
    ``s_o = <a_o, b_o> / sqrt(|b_o|^2 + eps^2)``.

    ``a = A v`` and ``b = B v`` are two learned :class:`VNLinear` maps; the result is the signed length of ``a_o``
    along ``b_o``, so it scales like the input (degree 1), unlike a plain dot product.
    """

    def __init__(self, in_channels: int, out_channels: int, eps: float = 1e-6):
        super().__init__()
        self.eps = eps
        self.a = VNLinear(in_channels, out_channels)
        self.b = VNLinear(in_channels, out_channels)

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        a, b = self.a(v), self.b(v)  # (..., S, 3) each
        return (a * b).sum(-1) / (b.pow(2).sum(-1) + self.eps**2).sqrt()  # smooth at b = 0


def vn_mean_pool(v: torch.Tensor, dim: int) -> torch.Tensor:
    """Mean of vector features over the axis ``dim`` (a point or time axis, not the channel or xyz axis)."""
    return v.mean(dim=dim)


def vn_max_pool(v: torch.Tensor, direction: torch.Tensor, dim: int) -> torch.Tensor:
    """Per channel, the vector of ``v`` with the largest projection on ``direction`` (same shape), over axis ``dim``.

    ``v, direction (..., N, ..., C, 3)`` -> ``(..., C, 3)`` without the axis ``dim``. Equivariant: the projections are
    invariant, so the same element is picked after a rotation (ties aside).
    """
    if v.shape != direction.shape:
        raise ValueError(f"vn_max_pool: v {tuple(v.shape)} and direction {tuple(direction.shape)} must have one shape")
    score = (v * direction).sum(-1, keepdim=True)  # (..., N, ..., C, 1)
    idx = score.argmax(dim=dim, keepdim=True).expand_as(v.narrow(dim, 0, 1))
    return v.gather(dim, idx).squeeze(dim)


class VNMaxPool(nn.Module):
    """:func:`vn_max_pool` over the points of ``(B, N, C, 3) -> (B, C, 3)``; each channel's direction is its mean over
    N.

    The direction is not learned: a hard pick passes no gradient to whatever chooses it (a learned direction, as in
    the VN paper, would stay at its initial value), while the channel mean is an equivariant, data-dependent choice.
    """

    def __init__(self, channels: int):
        super().__init__()
        self.channels = channels

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        check_vectors(v, self.channels, "VNMaxPool")
        if v.dim() != 4:
            raise ValueError(f"VNMaxPool: expected (B, N, C, 3), got {tuple(v.shape)}")
        return vn_max_pool(v, v.mean(dim=1, keepdim=True).expand_as(v), dim=1)
