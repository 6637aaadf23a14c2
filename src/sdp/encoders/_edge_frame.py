"""Rotations of node features into and out of edge frames, with the coefficient axis in the packed (order-major) layout.

For an edge with vector ``r`` let ``Q = edge_rotation(r)`` (``Q r/|r| = e_y``) and ``D = wigner_D(Q)``. Features
``x (C, K)`` of a node, seen from the edge, are ``D x`` (per channel). Reordering the rows of ``D`` by
:func:`~sdp.encoders._so2_linear.m_major_index` gives ``P = D[perm]`` ``(K', K)``, which rotates *and* packs in one
product: ``x_edge = P x`` ``(K', C)``; rotating back unpacks as well: ``x = P^T x_edge`` (``P`` has orthonormal rows).

Fast path for ``lmax <= 2`` (:func:`edge_frame_wigner`): ``D^0 = 1``, ``D^1 = Q`` and ``D^2`` is a fixed linear map of
the 9 x 9 products ``Q_ij Q_kl`` (a quadratic polynomial in ``Q``, like every degree-2 Wigner matrix); the map is fitted
once, exactly, from :func:`sdp.so3.wigner_D` on random rotations, and ``P`` is assembled by one gather. Larger ``lmax``
and the reference path (:func:`edge_frame_wigner_reference`) use :func:`sdp.so3.wigner_D` directly.
"""

from __future__ import annotations

import torch

from sdp.so3 import edge_rotation, rand_rotation, wigner_D
from sdp.so3._cache import constant_cache

from ._so2_linear import m_major_index, m_major_order

__all__ = ["SAFE_AXIS", "edge_frame_wigner", "edge_frame_wigner_reference", "to_edge_frame", "from_edge_frame"]

SAFE_AXIS = (0.0, 1.0, 0.0)
"""Direction substituted for invalid (zero-length or padding) edges, so no NaN reaches any gradient."""


def _exact_linear_map(features: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Minimum-norm ``W`` with ``features @ W = targets`` (an exact polynomial identity sampled on random rotations),
    with round-off entries set to zero (float64)."""
    W = torch.linalg.pinv(features, rtol=1e-10) @ targets
    return torch.where(W.abs() < 1e-13, torch.zeros_like(W), W)


@constant_cache
def _degree2_map_cpu() -> torch.Tensor:
    """``W (81, 25)`` with ``D^2(Q).flatten() = (Q (x) Q).flatten() @ W`` for every rotation ``Q`` (float64)."""
    Q = rand_rotation(200, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    kron = (Q.reshape(-1, 9, 1) * Q.reshape(-1, 1, 9)).reshape(-1, 81)  # Q_ij Q_kl at (3i + j) * 9 + 3k + l
    D2 = wigner_D(Q, 2)[:, 4:9, 4:9].reshape(-1, 25)
    # the 81 products span the 1 + 9 + 25 = 35 polynomials of degree <= 2 on SO(3) with relations; the minimum-norm
    # solution reproduces D^2 exactly on all of SO(3) (checked to 1e-14 in the tests)
    return _exact_linear_map(kron, D2)


@constant_cache
def _degree2_m0_map_cpu() -> torch.Tensor:
    """``W (9, 5)`` with ``D^2(Q)[m = 0, :] = (n (x) n).flatten() @ W`` for every rotation ``Q`` with ``Q n = e_y``.

    The ``m = 0`` row of a Wigner matrix in the edge frame depends only on the edge direction ``n = Q^T e_y`` (a
    rotation about ``y`` leaves it alone): degree 1 gives ``n`` itself, degree 2 a quadratic form in ``n`` (float64)."""
    Q = rand_rotation(200, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    n = Q[:, 1]  # (200, 3): the direction each rotation takes onto y
    nn2 = (n[:, :, None] * n[:, None, :]).reshape(-1, 9)
    D2 = wigner_D(Q, 2)[:, 6, 4:9]  # row (l = 2, m = 0)
    return _exact_linear_map(nn2, D2)


@constant_cache
def _m0_assembly_index(lmax: int) -> tuple[int, ...]:
    """For every entry of the ``m = 0`` rows ``(L+1, K)``, its column in ``[1, n (3), D^2 row (5), 0]``."""
    zero = 1 + (3 if lmax >= 1 else 0) + (5 if lmax >= 2 else 0)
    out = []
    for lr in range(lmax + 1):
        for col in range((lmax + 1) ** 2):
            lc = int(col**0.5)
            out.append(zero if lc != lr else (0, 1, 4)[lr] + col - lc * lc)
    return tuple(out)


@constant_cache
def _assembly_index(lmax: int, mmax: int) -> tuple[int, ...]:
    """For every entry of packed ``P (K', K)``, its column in ``[D^0 (1), D^1 (9), D^2 (25), 0]`` (the last is zero)."""
    offsets = {0: 0, 1: 1, 2: 10}
    zero = 10 + (25 if lmax >= 2 else 0) if lmax >= 1 else 1
    out = []
    for row in m_major_order(lmax, mmax):
        lr = int(row**0.5)
        for col in range((lmax + 1) ** 2):
            lc = int(col**0.5)
            if lr != lc:
                out.append(zero)
            else:
                n = 2 * lr + 1
                out.append(offsets[lr] + (row - lr * lr) * n + (col - lc * lc))
    return tuple(out)


def edge_frame_wigner(r: torch.Tensor, lmax: int, mmax: int) -> torch.Tensor:
    """Packed edge-frame rotations ``P (..., K', K)`` of edge vectors ``r (..., 3)`` (non-zero; any length unit)."""
    if lmax > 2:
        return edge_frame_wigner_reference(r, lmax, mmax)
    batch = r.shape[:-1]
    if mmax == 0:  # the m = 0 rows only: functions of the edge direction alone, no rotation matrix needed
        n = (r / r.norm(dim=-1, keepdim=True)).reshape(-1, 3)  # (E, 3)
        parts = [n.new_ones(n.shape[0], 1)]
        if lmax >= 1:
            parts.append(n)
        if lmax >= 2:
            W = _degree2_m0_map_cpu().to(dtype=n.dtype, device=n.device)
            parts.append((n[:, :, None] * n[:, None, :]).reshape(-1, 9) @ W)  # (E, 9) @ (9, 5)
        parts.append(n.new_zeros(n.shape[0], 1))
        index = torch.tensor(_m0_assembly_index(lmax), dtype=torch.long, device=n.device)
        return torch.cat(parts, dim=1)[:, index].reshape(*batch, lmax + 1, (lmax + 1) ** 2)
    Q = edge_rotation(r).reshape(-1, 9)  # (E, 9)
    parts = [Q.new_ones(Q.shape[0], 1)]
    if lmax >= 1:
        parts.append(Q)
    if lmax >= 2:
        W = _degree2_map_cpu().to(dtype=Q.dtype, device=Q.device)
        parts.append((Q[:, :, None] * Q[:, None, :]).reshape(-1, 81) @ W)  # (E, 81) @ (81, 25) -> D^2 (E, 25)
    parts.append(Q.new_zeros(Q.shape[0], 1))
    index = torch.tensor(_assembly_index(lmax, mmax), dtype=torch.long, device=Q.device)
    P = torch.cat(parts, dim=1)[:, index]  # (E, K' K)
    return P.reshape(*batch, -1, (lmax + 1) ** 2)


def edge_frame_wigner_reference(r: torch.Tensor, lmax: int, mmax: int) -> torch.Tensor:
    """Same as :func:`edge_frame_wigner` through the full block-diagonal :func:`sdp.so3.wigner_D` and a row gather."""
    D = wigner_D(edge_rotation(r), lmax)  # (..., K, K)
    return D[..., m_major_index(lmax, mmax, r.device), :]


def to_edge_frame(x: torch.Tensor, P: torch.Tensor) -> torch.Tensor:
    """Node features ``x (E, C, K)`` -> packed edge-frame features ``(E, K', C)`` with ``P (E, K', K)``."""
    return torch.matmul(P, x.transpose(-1, -2))  # (E, K', K) @ (E, K, C) -> (E, K', C)


def from_edge_frame(y: torch.Tensor, P: torch.Tensor) -> torch.Tensor:
    """Packed edge-frame features ``y (E, K', C)`` -> node-frame ``(E, K, C)`` (coefficient-major)."""
    return torch.matmul(P.transpose(-1, -2), y)  # (E, K, K') @ (E, K', C) -> (E, K, C)
