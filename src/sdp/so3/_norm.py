"""Equivariant RMS normalisation of spherical features."""

from __future__ import annotations

import torch
from torch import nn

from ._coeff_major import cached, recording
from ._layout import degree_of_coeff, num_coeffs

__all__ = ["SO3RMSNorm"]


class SO3RMSNorm(nn.Module):
    r"""RMS normalisation over channels and degrees, acting on block norms only.

    For each position (every leading index), with ``s_l = mean_c |x_{c,l}|^2 / (2l+1)`` the mean squared coefficient of
    degree ``l``, the scale is ``rms = sqrt(mean_l s_l + eps)`` (each degree weighs the same). Output:
    ``y_{c,l,m} = w_{l,c} x_{c,l,m} / rms``, plus a bias ``b_c`` on degree 0. With ``center=True`` the degree-0 channels
    are first centred (their mean over channels removed; degree 0 is invariant, so this is allowed). No shift is ever
    applied to ``l > 0``.

    Shapes: ``x (..., C, K) -> (..., C, K)``; :meth:`forward_cm` on the coefficient-major ``(K, ..., C)``.
    """

    def __init__(self, channels: int, lmax: int, eps: float = 1e-5, affine: bool = True, center: bool = True):
        super().__init__()
        self.channels, self.lmax, self.eps, self.center = channels, lmax, eps, center
        self.weight = nn.Parameter(torch.ones(lmax + 1, channels)) if affine else None
        self.bias = nn.Parameter(torch.zeros(channels)) if affine else None
        deg = degree_of_coeff(lmax)
        self.register_buffer("degree_index", deg, persistent=False)
        # weight per coefficient for the balanced mean: 1 / ((L+1) (2l+1))
        self.register_buffer("balance", 1.0 / ((lmax + 1) * (2 * deg + 1).double()), persistent=False)

    def extra_repr(self) -> str:
        return f"{self.channels}x(0..{self.lmax}), eps={self.eps}, center={self.center}"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-2:] != (self.channels, num_coeffs(self.lmax)):
            raise ValueError(f"SO3RMSNorm expects (..., {self.channels}, {num_coeffs(self.lmax)}), "
                             f"got {tuple(x.shape)}")
        k = x.shape[-1]
        if self.center:  # torch.split, not slicing: one concatenation in the backward, no zero-filled copies
            x0, rest = torch.split(x, [1, k - 1], dim=-1)
            x = torch.cat([x0 - x0.mean(dim=-2, keepdim=True), rest], dim=-1)
        ms = (x.square() @ self.balance.to(x.dtype)).mean(-1)  # (..., C, K) @ (K,) -> (..., C) -> (...,)
        y = x * torch.rsqrt(ms + self.eps)[..., None, None]
        if self.weight is not None:  # per-degree per-channel scale and the degree-0 bias in one fused pass
            w = self.weight.t()[:, self.degree_index]  # (C, K)
            y = torch.addcmul(torch.nn.functional.pad(self.bias[:, None], (0, k - 1)), y, w)
        return y

    def forward_cm(self, z: torch.Tensor) -> torch.Tensor:
        """Coefficient-major ``(K, ..., C) -> (K, ..., C)``; equals :meth:`forward` in the other layout.

        The balanced mean square is one ``(1, K) @ (K, ... C)`` product; scale, per-degree weights and the degree-0 bias
        are three passes (in place while autograd is not recording).
        """
        k, c = num_coeffs(self.lmax), self.channels
        if z.dim() < 2 or z.shape[0] != k or z.shape[-1] != c:
            raise ValueError(f"SO3RMSNorm.forward_cm expects ({k}, ..., {c}), got {tuple(z.shape)}")
        if self.center:  # split, not z[0] / z[1:]: see forward
            x0, rest = torch.split(z, [1, k - 1])
            z = torch.cat([x0 - x0.mean(dim=-1, keepdim=True), rest])
        balance = cached(self, ("balance", z.dtype), lambda: self.balance.to(z.dtype)[None], [self.balance])  # (1, K)
        # (1, K) @ (K, N C) -> (..., 1)
        ms = (balance @ z.square().reshape(k, -1)).view(z.shape[1:]).mean(-1, keepdim=True)
        inv = torch.rsqrt(ms + self.eps)
        if self.weight is None:
            return z * inv
        w = cached(self, ("weight_cm", z.dim()),
                   lambda: self.weight[self.degree_index].reshape(k, *[1] * (z.dim() - 2), c),
                   [self.weight])  # (K, 1.., C) per-coefficient scale
        # the bias on degree 0 as a zero-padded (K, 1.., C) term: one fused pass
        if recording(z, self.weight, self.bias):
            b = torch.nn.functional.pad(self.bias[None], (0, 0, 0, k - 1)).view(k, *[1] * (z.dim() - 2), c)
            return torch.addcmul(b, z * inv, w)
        y = z.mul(inv) if not self.center else z.mul_(inv)  # z is our own copy when centred
        y.mul_(w)
        y[0].add_(self.bias)
        return y
