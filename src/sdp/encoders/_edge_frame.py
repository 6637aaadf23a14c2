"""Rotations of node features into and out of edge frames, with the coefficient axis in the packed (order-major) layout.

For an edge with vector ``r`` let ``Q = edge_rotation(r)`` (``Q r/|r| = e_y``) and ``D = wigner_D(Q)``. Features
``x (C, K)`` of a node, seen from the edge, are ``D x`` (per channel). Reordering the rows of ``D`` by
:func:`~sdp.encoders._so2_linear.m_major_index` gives ``P = D[perm]`` ``(K', K)``, which rotates *and* packs in one
product: ``x_edge = P x`` ``(K', C)``; rotating back unpacks as well: ``x = P^T x_edge`` (``P`` has orthonormal rows).
"""

from __future__ import annotations

import torch

from sdp.so3 import edge_rotation, wigner_D

from ._so2_linear import m_major_index

__all__ = ["SAFE_AXIS", "edge_frame_wigner", "to_edge_frame", "from_edge_frame"]

SAFE_AXIS = (0.0, 1.0, 0.0)
"""Direction substituted for invalid (zero-length or padding) edges, so no NaN reaches any gradient."""


def edge_frame_wigner(r: torch.Tensor, lmax: int, mmax: int) -> torch.Tensor:
    """Packed edge-frame rotations ``P (..., K', K)`` of edge vectors ``r (..., 3)`` (non-zero; metres or any unit)."""
    D = wigner_D(edge_rotation(r), lmax)  # (..., K, K)
    return D[..., m_major_index(lmax, mmax, r.device), :]


def to_edge_frame(x: torch.Tensor, P: torch.Tensor) -> torch.Tensor:
    """Node features ``x (E, C, K)`` -> packed edge-frame features ``(E, K', C)`` with ``P (E, K', K)``."""
    return torch.matmul(P, x.transpose(-1, -2))  # (E, K', K) @ (E, K, C) -> (E, K', C)


def from_edge_frame(y: torch.Tensor, P: torch.Tensor) -> torch.Tensor:
    """Packed edge-frame features ``y (E, K', C)`` -> node-frame ``(E, K, C)`` (coefficient-major)."""
    return torch.matmul(P.transpose(-1, -2), y)  # (E, K, K') @ (E, K', C) -> (E, K, C)
