"""Spherical FiLM (SFiLM) conditioning, the paper's equation for SFiLM, with plain FiLM on degree 0."""

from __future__ import annotations

import torch
from torch import nn

from ._cache import constant_cache
from ._coeff_major import recording
from ._layout import degree_of_coeff, num_coeffs
from ._linear import SO3Linear

__all__ = ["spherical_film", "spherical_film_cm", "SphericalFiLM"]


def spherical_film(h: torch.Tensor, gamma: torch.Tensor, beta: torch.Tensor, eps: float = 1e-6,
                   gain: torch.Tensor | None = None) -> torch.Tensor:
    r"""``SFiLM(h | gamma, beta)`` per channel and degree.

    - ``l = 0``: ``gamma_0 h_0 + beta_0`` (plain FiLM: keeps the sign of ``h_0``, which the ``l > 0`` formula would
      drop).
    - ``l > 0``: ``(<gamma_l, h_l> / sqrt(|h_l|^2 + eps^2) + s_l) h_l + beta_l``, with ``s_l`` an optional invariant
      gain (``gain``, e.g. a function of the diffusion step: without it nothing but the scene's degree-``l`` part
      scales the degree-``l`` features).

    Shapes: ``h, gamma, beta (..., C, K)`` (broadcastable), ``gain (..., C, L)`` for degrees ``1 .. L``. Equivariant
    when ``h``, ``gamma`` and ``beta`` rotate together (``gain`` is invariant).
    """
    lmax = int(round(h.shape[-1] ** 0.5)) - 1
    deg = degree_of_coeff(lmax, h.device)
    gh = gamma * h  # (..., C, K)
    # per-degree sums over m: dot products <gamma_l, h_l> and squared norms |h_l|^2, gathered back per coefficient
    dots = torch.zeros(*gh.shape[:-1], lmax + 1, dtype=gh.dtype, device=gh.device).index_add_(-1, deg, gh)
    sq = torch.zeros(*h.shape[:-1], lmax + 1, dtype=h.dtype, device=h.device).index_add_(-1, deg, h * h)
    scale = dots / (sq + eps * eps).sqrt()  # (..., C, L+1)
    g0 = torch.broadcast_to(gamma[..., :1], scale[..., :1].shape)
    rest = scale[..., 1:] if gain is None else scale[..., 1:] + gain
    scale = torch.cat([g0, rest], dim=-1)
    return h * scale[..., deg] + beta


def spherical_film_cm(h: torch.Tensor, gamma: torch.Tensor, beta: torch.Tensor, eps: float = 1e-6,
                      gamma0: torch.Tensor | None = None, beta0: torch.Tensor | None = None,
                      gain: torch.Tensor | None = None) -> torch.Tensor:
    """:func:`spherical_film` on the coefficient-major layout: ``h (K, ..., C)``, ``gamma, beta`` broadcastable to it
    (the output has the shape of ``h``), ``gain (L, ..., C)`` broadcastable to ``h[1:L+1]``.

    ``gamma0, beta0 (..., C)`` (optional) replace ``gamma[0], beta[0]`` for degree 0 (so a caller adding a per-step term
    to degree 0 does not rebuild the whole condition). The per-degree sums over the orders and their expansion back to
    the coefficients are products with a fixed 0/1 matrix; degree 0 is one fused multiply-add.
    """
    K = h.shape[0]
    lmax = int(round(int(K) ** 0.5)) - 1  # int(): while tracing a size can be a 0-d tensor
    gamma0 = gamma[0] if gamma0 is None else gamma0
    beta0 = beta[0] if beta0 is None else beta0
    if lmax == 0:
        return torch.addcmul(beta0, gamma0, h[0])[None]
    S = _degree_sums(lmax, h.dtype, h.device)  # (L, K-1): 1 where the coefficient belongs to the degree
    h0, hr = torch.split(h, [1, K - 1])  # not h[0], h[1:]: a split's backward is one concatenation, no zero fill
    shape = hr.shape
    dots = S @ (gamma[1:] * hr).reshape(K - 1, -1)  # (L, K-1) @ (K-1, N) -> (L, N): <gamma_l, h_l>
    sq = S @ hr.square().reshape(K - 1, -1)  # |h_l|^2
    per_degree = dots * torch.rsqrt(sq + eps * eps)  # (L, N)
    if gain is not None:
        per_degree = per_degree + torch.broadcast_to(gain, (lmax, *shape[1:])).reshape(lmax, -1)
    scale = S.t() @ per_degree  # (K-1, L) @ (L, N) -> (K-1, N): per coefficient
    scale = scale.view(shape)
    if recording(h, gamma, beta, gamma0, beta0):
        return torch.cat([torch.addcmul(beta0, gamma0, h0.squeeze(0))[None], torch.addcmul(beta[1:], hr, scale)])
    out = torch.empty_like(h)
    torch.addcmul(beta0, gamma0, h0.squeeze(0), out=out[0])  # gamma_0 h_0 + beta_0
    torch.addcmul(beta[1:], hr, scale, out=out[1:])  # h_l <gamma_l, h_l> / |h_l| + beta_l
    return out


@constant_cache
def _degree_sums_cpu(lmax: int, dtype: torch.dtype) -> torch.Tensor:
    deg = degree_of_coeff(lmax)[1:]
    return (deg[None, :] == torch.arange(1, lmax + 1)[:, None]).to(dtype)


def _degree_sums(lmax: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """``(L, K-1)`` 0/1 matrix summing the coefficients of every degree ``l >= 1``."""
    S = _degree_sums_cpu(lmax, dtype)
    return S if device.type == "cpu" else S.to(device)


class SphericalFiLM(nn.Module):
    """SFiLM layer: ``gamma = Gamma(c)``, ``beta = B(c)`` by per-degree linear maps of the condition, then
    :func:`spherical_film`.

    The projections are linear, so a caller may split the condition into parts and project each once
    (:meth:`project`), e.g. the scene part once per action chunk and the timestep part per denoising step.

    Args:
        cond_channels: channels ``C_c`` of the condition ``c (..., C_c, K)``.
        channels: channels ``C`` of the modulated feature ``h (..., T, C, K)`` or ``(..., C, K)``.
        lmax: maximum degree.

    Shapes: ``h (..., C, K)``, ``cond (..., C_c, K)`` broadcast against ``h`` -> ``(..., C, K)``. The ``*_cm`` methods
    take and give the coefficient-major layout ``(K, ..., C)`` (:mod:`sdp.so3._coeff_major`).
    """

    def __init__(self, cond_channels: int, channels: int, lmax: int, eps: float = 1e-6):
        super().__init__()
        self.channels, self.lmax, self.eps = channels, lmax, eps
        self.proj = SO3Linear(cond_channels, 2 * channels, lmax, bias=True)
        with torch.no_grad():  # start close to identity modulation on degree 0
            self.proj.bias[:channels].fill_(1.0)

    def project(self, cond: torch.Tensor, bias: bool = True) -> torch.Tensor:
        """Linear projection ``cond (..., C_c, K) -> (..., 2C, K)`` (with or without the degree-0 bias)."""
        return self.proj(cond, with_bias=bias)

    def modulate(self, h: torch.Tensor, projected: torch.Tensor, gain: torch.Tensor | None = None) -> torch.Tensor:
        """Apply SFiLM with an already projected condition ``(..., 2C, K)`` (and an invariant ``gain (..., C, L)``)."""
        gamma, beta = projected.split(self.channels, dim=-2)
        return spherical_film(h, gamma, beta, self.eps, gain)

    def project_cm(self, cond: torch.Tensor, bias: bool = True) -> torch.Tensor:
        """Coefficient-major projection ``cond (K, ..., C_c) -> (K, ..., 2C)``."""
        return self.proj.forward_cm(cond, with_bias=bias)

    def modulate_cm(self, h: torch.Tensor, projected: torch.Tensor, shift0: torch.Tensor | None = None,
                    gain: torch.Tensor | None = None) -> torch.Tensor:
        """SFiLM on ``h (K, ..., C)`` with a projected condition ``(K, ..., 2C)`` (broadcast against ``h``).

        ``shift0 (..., 2C)``: an extra term added to the projection's degree 0 (e.g. the timestep part, projected per
        denoising step, while the scene part is projected once per chunk); ``gain (L, ..., C)``: invariant gains of
        the degrees ``1 .. L`` (:func:`spherical_film`).
        """
        c = self.channels
        if h.shape[0] != num_coeffs(self.lmax) or h.shape[-1] != c:
            raise ValueError(f"SphericalFiLM.modulate_cm expects h ({num_coeffs(self.lmax)}, ..., {c}), "
                             f"got {tuple(h.shape)}")
        gamma, beta = projected[..., :c], projected[..., c:]
        if shift0 is None:
            return spherical_film_cm(h, gamma, beta, self.eps, gain=gain)
        p0 = projected[0] + shift0  # (..., 2C)
        return spherical_film_cm(h, gamma, beta, self.eps, p0[..., :c], p0[..., c:], gain=gain)

    def forward(self, h: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        if h.shape[-2:] != (self.channels, num_coeffs(self.lmax)):
            raise ValueError(f"SphericalFiLM expects h (..., {self.channels}, {num_coeffs(self.lmax)}), "
                             f"got {tuple(h.shape)}")
        return self.modulate(h, self.project(cond))
