"""Wigner-D matrices of batches of rotation matrices, block-diagonal up to degree L, in e3nn's real basis.

Fast path: ``D^0 = 1``, ``D^1 = R`` and the exact recursion ``D^l = (2l+1) C_l^T (D^1 (x) D^{l-1}) C_l`` with the
Clebsch-Gordan coefficients ``C_l = wigner_3j(1, l-1, l)`` of e3nn. It costs a few small batched products, compared with
e3nn's Euler-angle route (``o3.Irrep.D_from_matrix``), which is kept as the reference path (:func:`wigner_D_reference`).
"""

from __future__ import annotations

import torch
from e3nn import o3

from ._cache import constant_cache
from ._layout import degree_slice, num_coeffs

__all__ = ["wigner_D", "wigner_D_blocks", "wigner_D_reference", "rotate_features", "rand_rotation", "edge_rotation"]


@constant_cache
def _cg_cpu(l: int) -> torch.Tensor:
    # (3, 2l-1, 2l+1) -> (3*(2l-1), 2l+1), scaled so that D^l = C^T (D^1 (x) D^{l-1}) C
    c = o3.wigner_3j(1, l - 1, l, dtype=torch.float64)
    return (c.reshape(3 * (2 * l - 1), 2 * l + 1) * (2 * l + 1) ** 0.5).contiguous()


def _cg(l: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    return _cg_cpu(l).to(dtype=dtype, device=device)


def wigner_D_blocks(R: torch.Tensor, lmax: int) -> list[torch.Tensor]:
    """Per-degree Wigner-D matrices ``[D^0, ..., D^L]``, each ``(..., 2l+1, 2l+1)``, of rotations ``R (..., 3, 3)``."""
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must have shape (..., 3, 3), got {tuple(R.shape)}")
    batch = R.shape[:-2]
    blocks = [R.new_ones(*batch, 1, 1)]
    if lmax >= 1:
        blocks.append(R)
    for l in range(2, lmax + 1):
        c = _cg(l, R.dtype, R.device)  # (3*(2l-1), 2l+1)
        prev = blocks[-1]  # (..., 2l-1, 2l-1)
        n = 2 * l - 1
        # kron(R, prev): (..., 3, n, 3, n) -> (..., 3n, 3n)
        kron = (R[..., :, None, :, None] * prev[..., None, :, None, :]).reshape(*batch, 3 * n, 3 * n)
        blocks.append(c.transpose(0, 1) @ kron @ c)
    return blocks


def wigner_D(R: torch.Tensor, lmax: int) -> torch.Tensor:
    """Block-diagonal Wigner-D matrices ``(..., K, K)``, ``K = (lmax+1)**2``, of rotations ``R (..., 3, 3)``.

    Spherical features ``x (..., C, K)`` rotate as ``x @ D.transpose(-1, -2)`` (see :func:`rotate_features`).
    """
    k = num_coeffs(lmax)
    out = R.new_zeros(*R.shape[:-2], k, k)
    for l, block in enumerate(wigner_D_blocks(R, lmax)):
        s = degree_slice(l)
        out[..., s, s] = block
    return out


def wigner_D_reference(R: torch.Tensor, lmax: int) -> torch.Tensor:
    """Reference path through e3nn (``o3.Irrep(l, p).D_from_matrix``); same output as :func:`wigner_D`.

    e3nn builds some constants in the default dtype, so it is switched to ``R.dtype`` for the call (float64 inputs would
    otherwise carry float32 error).
    """
    k = num_coeffs(lmax)
    out = R.new_zeros(*R.shape[:-2], k, k)
    previous = torch.get_default_dtype()
    torch.set_default_dtype(R.dtype)
    try:
        for l in range(lmax + 1):
            s = degree_slice(l)
            out[..., s, s] = o3.Irrep(l, (-1) ** l).D_from_matrix(R)
    finally:
        torch.set_default_dtype(previous)
    return out


def rotate_features(x: torch.Tensor, D: torch.Tensor) -> torch.Tensor:
    """Rotate spherical features ``x (..., C, K)`` by Wigner-D ``D (..., K, K)`` (batch axes broadcast)."""
    return x @ D.transpose(-1, -2)


def rand_rotation(*shape: int, dtype: torch.dtype | None = None, generator: torch.Generator | None = None,
                  device: torch.device | None = None) -> torch.Tensor:
    """Uniformly random rotation matrices ``(*shape, 3, 3)`` (Haar measure), via normalised random quaternions."""
    q = torch.randn(*shape, 4, dtype=dtype or torch.get_default_dtype(), generator=generator)
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    R = torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*shape, 3, 3)
    return R if device is None else R.to(device)


def edge_rotation(r: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Rotations ``Q (..., 3, 3)`` that take each direction ``r (..., 3)`` onto e3nn's polar axis ``y``:
    ``Q r/|r| = e_y``.

    The roll of ``Q`` about ``y`` is arbitrary (a fixed choice that is smooth away from a switch); any function built
    from a map that commutes with rotations about ``y`` does not depend on it. Zero vectors give an arbitrary valid
    rotation.
    """
    n = r / r.norm(dim=-1, keepdim=True).clamp_min(eps)
    # helper axis: the world axis least aligned with n, so the cross product is well conditioned
    idx = n.abs().argmin(dim=-1)
    helper = torch.nn.functional.one_hot(idx, 3).to(n.dtype)
    a = torch.linalg.cross(n, helper)
    a = a / a.norm(dim=-1, keepdim=True).clamp_min(eps)
    b = torch.linalg.cross(a, n)
    # rows (a, n, b): Q n = (0, 1, 0); det = a . (n x b) = a . a = 1
    return torch.stack([a, n, b], dim=-2)
