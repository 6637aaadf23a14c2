"""Rotation helpers in torch for the policies: equivariant projection onto SO(3) and 6-D / 13-D layouts."""

from __future__ import annotations

import torch

__all__ = ["project_to_so3", "gram_schmidt", "pose13_split", "pose13_join"]


def project_to_so3(M: torch.Tensor) -> torch.Tensor:
    """Nearest rotation to ``M (..., 3, 3)``: ``U diag(1, 1, det(U V^T)) V^T`` from the SVD.

    Equivariant: ``project_to_so3(R @ M) == R @ project_to_so3(M)`` for any rotation ``R``. Computed in at least
    float32. Raises ``FloatingPointError`` for NaN/inf input (a network that produced them), before the SVD would fail
    obscurely.
    """
    if not torch.isfinite(M).all():
        raise FloatingPointError("project_to_so3: the predicted rotation block contains NaN or inf")
    dtype = M.dtype
    work = M if dtype in (torch.float32, torch.float64) else M.float()
    U, _, Vh = torch.linalg.svd(work)
    d = torch.linalg.det(U @ Vh)
    ones = torch.ones_like(d)
    D = torch.stack([ones, ones, d], dim=-1)
    return ((U * D[..., None, :]) @ Vh).to(dtype)


def gram_schmidt(c0: torch.Tensor, c1: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Rotation from two column vectors ``(..., 3)`` by Gram-Schmidt (the 6-D rotation representation):
    ``(..., 3, 3)``."""
    a = c0 / c0.norm(dim=-1, keepdim=True).clamp_min(eps)
    b = c1 - (a * c1).sum(-1, keepdim=True) * a
    b = b / b.norm(dim=-1, keepdim=True).clamp_min(eps)
    return torch.stack([a, b, torch.linalg.cross(a, b)], dim=-1)


def pose13_split(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(..., 13)`` ``[p, R[:,0], R[:,1], R[:,2], g]`` -> ``p (..., 3)``, ``R (..., 3, 3)`` (columns),
    ``g (..., 1)``."""
    if x.shape[-1] != 13:
        raise ValueError(f"a pose layout needs a last axis of 13 [p, r0, r1, r2, g], got shape {tuple(x.shape)}")
    return x[..., :3], x[..., 3:12].unflatten(-1, (3, 3)).transpose(-1, -2), x[..., 12:13]


def pose13_join(p: torch.Tensor, R: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`pose13_split`."""
    return torch.cat([p, R.transpose(-1, -2).flatten(-2), g], dim=-1)
