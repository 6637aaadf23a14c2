"""Random SO(3) augmentation of whole training samples: scene, robot state and actions rotated together.

For each sample a rotation ``R`` about a uniformly random axis by an angle uniform in ``[0, max_angle]`` is applied
about the centre ``c`` = the mean of the current (last-observation) gripper positions:

    x  -> R (x - c) + c        point xyz, ee_pos, action positions
    Re -> R Re                 ee_rot, and the rotation columns of actions (each column rotates as a vector)

Colours, finger openings and gripper commands are unchanged. This keeps every sample physically consistent (the
expert's motion relative to the scene is preserved) while showing a non-equivariant policy tilted scenes; SDP is
equivariant by construction and does not need it (off by default).
"""

from __future__ import annotations

import math

import torch

__all__ = ["random_rotations", "rotate_batch", "augment_rotation"]


def random_rotations(n: int, max_angle: float, generator: torch.Generator | None = None,
                     dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """``(n, 3, 3)`` rotations: axis uniform on the sphere, angle uniform in ``[0, max_angle]`` radians (Rodrigues)."""
    axis = torch.randn(n, 3, generator=generator, dtype=torch.float64)
    axis = axis / axis.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    angle = torch.rand(n, generator=generator, dtype=torch.float64) * max_angle
    x, y, z = axis.unbind(-1)
    zero = torch.zeros_like(x)
    K = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(n, 3, 3)
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    R = torch.eye(3, dtype=torch.float64) + s * K + (1 - c) * (K @ K)
    return R.to(dtype)


def rotate_batch(batch: dict[str, torch.Tensor], R: torch.Tensor) -> dict[str, torch.Tensor]:
    """Rotate each sample ``b`` of a training batch by ``R[b]`` about its gripper centre; returns a new dict.

    Keys (any subset): ``point_cloud (B, To, N, 6)``, ``ee_pos (B, To, A, 3)``, ``ee_rot (B, To, A, 3, 3)``,
    ``gripper``, ``action (B, H, A, 13)``; others are passed through. ``R``: ``(B, 3, 3)``.
    """
    R = R.to(device=batch["ee_pos"].device, dtype=batch["ee_pos"].dtype)
    c = batch["ee_pos"][:, -1].mean(dim=1)  # (B, 3) centre: mean current gripper position
    Rt = R.transpose(-1, -2)

    def move(x: torch.Tensor) -> torch.Tensor:  # x (B, ..., 3) -> R (x - c) + c, as row vectors: (x - c) R^T + c
        shape = x.shape
        xc = x.reshape(shape[0], -1, 3) - c[:, None]
        return (xc @ Rt + c[:, None]).reshape(shape)

    out = dict(batch)
    if "point_cloud" in batch:
        pc = batch["point_cloud"]
        out["point_cloud"] = torch.cat([move(pc[..., :3]), pc[..., 3:]], dim=-1)
    out["ee_pos"] = move(batch["ee_pos"])
    if "ee_rot" in batch:
        er = batch["ee_rot"]
        out["ee_rot"] = (R[:, None] @ er.reshape(er.shape[0], -1, 3, 3)).reshape(er.shape)  # (B, To*A, 3, 3)
    if "action" in batch:
        a = batch["action"]
        cols = a[..., 3:12].reshape(*a.shape[:-1], 3, 3)  # (B, H, A, 3 columns, 3 coords)
        cols = (cols.reshape(a.shape[0], -1, 3) @ Rt).reshape(cols.shape)
        out["action"] = torch.cat([move(a[..., :3]), cols.reshape(*a.shape[:-1], 9), a[..., 12:]], dim=-1)
    return out


def augment_rotation(batch: dict[str, torch.Tensor], max_angle_deg: float,
                     generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    """:func:`rotate_batch` with :func:`random_rotations` (drawn on the CPU, so results do not depend on the device)."""
    if max_angle_deg <= 0:
        return batch
    R = random_rotations(batch["ee_pos"].shape[0], math.radians(max_angle_deg), generator=generator)
    return rotate_batch(batch, R)
