"""Precomputed matrices between spherical coefficients and values on an S2 grid.

Calling e3nn's ``ToS2Grid`` / ``FromS2Grid`` per forward pass is much slower than two matrix products
(docs/performance.md), and an odd ``res_alpha`` sends e3nn down an FFT path; so the matrices are built once (float64)
and cached by ``(lmax, res)``.
Two quadratures: e3nn's equispaced grid (``"soft"``) and Gauss-Legendre polar nodes (``"gauss"``, the default).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from e3nn import o3

from ._cache import constant_cache
from ._layout import num_coeffs

__all__ = ["s2_grid_matrices", "QUADRATURES"]

QUADRATURES = ("gauss", "soft")


def _soft_weights(res_beta: int) -> torch.Tensor:
    """Kostelec-Rockmore quadrature weights ``(res_beta,)`` of the polar grid ``beta_j = pi (j + 1/2) / res_beta``.

    Computed in float64 here: e3nn computes them in float32, which caps the accuracy of ``FromS2Grid`` at about 1e-7.
    """
    b = res_beta // 2
    j = torch.arange(2 * b, dtype=torch.float64)[:, None]
    k = torch.arange(b, dtype=torch.float64)[None, :]
    s = (torch.sin((2 * j + 1) * (2 * k + 1) * math.pi / (4 * b)) / (2 * k + 1)).sum(-1)
    return (2.0 / b) * torch.sin(math.pi * (2 * j[:, 0] + 1) / (4 * b)) * s


@constant_cache
def _matrices_cpu(lmax: int, res_beta: int, res_alpha: int, quadrature: str) -> tuple[torch.Tensor, torch.Tensor]:
    k = num_coeffs(lmax)
    if quadrature == "soft":  # e3nn's grid: equispaced polar angles
        to_grid = o3.ToS2Grid(lmax, (res_beta, res_alpha), dtype=torch.float64)
        A = to_grid(torch.eye(k, dtype=torch.float64)).reshape(k, res_beta * res_alpha)  # (K, G)
        w_beta = _soft_weights(res_beta)
    else:  # Gauss-Legendre nodes in cos(beta): exact for polynomials of degree 2 res_beta - 1 along the polar axis
        nodes, weights = np.polynomial.legendre.leggauss(res_beta)
        beta = torch.from_numpy(np.arccos(nodes[::-1].copy()))
        alpha = torch.arange(res_alpha, dtype=torch.float64) * (2 * math.pi / res_alpha)
        b, a = torch.meshgrid(beta, alpha, indexing="ij")
        xyz = o3.angles_to_xyz(a, b).reshape(-1, 3)  # e3nn's (alpha, beta) -> point; polar axis y
        # e3nn's ToS2Grid "component" convention: unit-norm harmonics of each degree divided by sqrt(L+1)
        Y = o3.spherical_harmonics(list(range(lmax + 1)), xyz, normalize=True, normalization="norm")  # (G, K)
        A = (Y / math.sqrt(lmax + 1)).transpose(0, 1).contiguous()
        w_beta = torch.from_numpy(weights[::-1].copy())
    # quadrature: B[g, :] = w(beta_g) A[:, g] M^-1 with M = A diag(w) A^T, which is diagonal (per-degree scales) when
    # the grid integrates degree 2L exactly; then A @ B = I.
    w = w_beta.repeat_interleave(res_alpha)  # (G,)
    Bw = (A * w).transpose(0, 1)  # (G, K)
    B = Bw @ torch.linalg.inv(A @ Bw)
    return A.contiguous(), B.contiguous()


def s2_grid_matrices(lmax: int, res: tuple[int, int], dtype: torch.dtype = torch.float64,
                     device: torch.device | None = None,
                     quadrature: str = "gauss") -> tuple[torch.Tensor, torch.Tensor]:
    """``(A, B)`` with ``A (K, G)`` mapping coefficients to grid values and ``B (G, K)`` back;
    ``G = res_beta * res_alpha``.

    ``res = (res_beta, res_alpha)``: points in polar angle and in azimuth. Grid values follow e3nn's ``ToS2Grid``
    convention, so an activation sees the same numbers as e3nn's S2 activation would. ``quadrature``:

    - ``"gauss"`` (default): Gauss-Legendre polar nodes, integrating degree ``min(2 res_beta - 1, res_alpha - 1)``
      exactly; it reaches a given equivariance error with far fewer points than ``"soft"``.
    - ``"soft"``: e3nn's equispaced grid (``res_beta`` even) with Kostelec-Rockmore weights computed in float64.

    ``A @ B`` is the identity (to float64 precision) once the grid integrates degree ``2L`` exactly.
    """
    res_beta, res_alpha = int(res[0]), int(res[1])
    if quadrature not in QUADRATURES:
        raise ValueError(f"unknown S2 quadrature {quadrature!r}; choose one of {QUADRATURES}")
    if quadrature == "soft" and (res_beta % 2 or res_beta < 2 * (lmax + 1)):
        raise ValueError(f"the 'soft' S2 grid for lmax={lmax} needs an even res_beta >= {2 * (lmax + 1)}, got {res}")
    if res_beta < lmax + 1 or res_alpha < 2 * lmax + 1:
        raise ValueError(f"an S2 grid for lmax={lmax} needs res_beta >= {lmax + 1} and res_alpha >= {2 * lmax + 1}, "
                         f"got {res}")
    A, B = _matrices_cpu(lmax, res_beta, res_alpha, quadrature)
    return A.to(dtype=dtype, device=device), B.to(dtype=dtype, device=device)
