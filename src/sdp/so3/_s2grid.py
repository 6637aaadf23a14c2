"""Precomputed matrices between spherical coefficients and values on an S2 grid (from e3nn's ``ToS2Grid`` / ``FromS2Grid``).

Calling e3nn's modules per forward pass is about 10x slower than two matrix products with their matrices, and an odd
``res_alpha`` sends e3nn down an FFT path; so we evaluate the modules once on the identity and cache the result by
``(lmax, res)``.
"""

from __future__ import annotations

import math
from functools import cache

import torch
from e3nn import o3

from ._layout import num_coeffs

__all__ = ["s2_grid_matrices"]


def _quadrature_weights(res_beta: int) -> torch.Tensor:
    """Kostelec-Rockmore quadrature weights ``(res_beta,)`` of the polar grid ``beta_j = pi (j + 1/2) / res_beta``.

    Computed in float64 here: e3nn computes them in float32, which caps the accuracy of ``FromS2Grid`` at about 1e-7.
    """
    b = res_beta // 2
    j = torch.arange(2 * b, dtype=torch.float64)[:, None]
    k = torch.arange(b, dtype=torch.float64)[None, :]
    s = (torch.sin((2 * j + 1) * (2 * k + 1) * math.pi / (4 * b)) / (2 * k + 1)).sum(-1)
    return (2.0 / b) * torch.sin(math.pi * (2 * j[:, 0] + 1) / (4 * b)) * s


@cache
def _matrices_cpu(lmax: int, res_beta: int, res_alpha: int) -> tuple[torch.Tensor, torch.Tensor]:
    k = num_coeffs(lmax)
    to_grid = o3.ToS2Grid(lmax, (res_beta, res_alpha), dtype=torch.float64)
    A = to_grid(torch.eye(k, dtype=torch.float64)).reshape(k, res_beta * res_alpha)  # (K, G)
    # quadrature: B[g, :] = w(beta_g) A[:, g] M^-1 with M = A diag(w) A^T, which is diagonal (per-degree scales of
    # e3nn's normalisation) whenever the quadrature is exact for degree 2L; then A @ B = I.
    w = _quadrature_weights(res_beta).repeat_interleave(res_alpha)  # (G,)
    Bw = (A * w).transpose(0, 1)  # (G, K)
    B = Bw @ torch.linalg.inv(A @ Bw)
    return A.contiguous(), B.contiguous()


def s2_grid_matrices(lmax: int, res: tuple[int, int], dtype: torch.dtype = torch.float64,
                     device: torch.device | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """``(A, B)`` with ``A (K, G)`` mapping coefficients to grid values and ``B (G, K)`` back; ``G = res_beta * res_alpha``.

    ``res = (res_beta, res_alpha)``: points in polar angle and in azimuth. ``A @ B`` is the identity (to float64 precision) for
    an even ``res_beta >= 2(L+1)`` and ``res_alpha >= 2L+1``.
    """
    res_beta, res_alpha = int(res[0]), int(res[1])
    if res_beta % 2 or res_beta < 2 * (lmax + 1) or res_alpha < 2 * lmax + 1:
        raise ValueError(
            f"an S2 grid for lmax={lmax} needs an even res_beta >= {2 * (lmax + 1)} and res_alpha >= {2 * lmax + 1}, got {res}"
        )
    A, B = _matrices_cpu(lmax, res_beta, res_alpha)
    return A.to(dtype=dtype, device=device), B.to(dtype=dtype, device=device)
