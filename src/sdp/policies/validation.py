"""Checks and preparation of observation and training batches, before any of it reaches a network.

Every failure names the key, what was expected and what was found. What can be repaired without guessing is repaired
on a copy (the caller's tensors are never modified), with a warning:

- a point count other than the configured one: resampled deterministically by farthest point sampling (more points)
  or accepted as is (fewer points, at least ``MIN_POINTS``); fewer than ``MIN_POINTS`` is refused;
- rotation matrices with small drift (``ROT_REPAIR < |R^T R - I| <= ROT_REFUSE``) are projected back onto SO(3);
  larger errors and reflections (``det <= 0``) are refused.
"""

from __future__ import annotations

import warnings

import torch

from sdp.geometry.poses import project_to_so3

from .config import PolicyConfig

__all__ = ["validate_batch", "expected_shapes", "MIN_POINTS", "ROT_REPAIR", "ROT_REFUSE"]

MIN_POINTS = 16
ROT_REPAIR = 1e-5  # above this |R^T R - I| (float32 round-off) matrices are re-orthonormalised, with a warning
ROT_REFUSE = 1e-2  # above this it is not drift: refused


def expected_shapes(config: PolicyConfig, batch: int, with_action: bool) -> dict[str, tuple]:
    """Expected shape per key; ``None`` entries are free (the number of points)."""
    to, a = config.n_obs_steps, config.n_arms
    shapes = {
        "point_cloud": (batch, to, None, 6),
        "ee_pos": (batch, to, a, 3),
        "ee_rot": (batch, to, a, 3, 3),
        "gripper": (batch, to, a, 1),
    }
    if with_action:
        shapes["action"] = (batch, config.horizon, a, 13)
    return shapes


def _fmt(shape: tuple) -> str:
    return "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"


def _check_rotations(key: str, R: torch.Tensor) -> torch.Tensor:
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    err = (R.transpose(-1, -2) @ R - eye).abs().amax(dim=(-1, -2))
    det = torch.linalg.det(R)
    worst = err.max().item()
    if (det <= 0).any():
        raise ValueError(f"{key!r} holds a matrix with determinant {det.min().item():.3f}: rotations need det = +1")
    if worst > ROT_REFUSE:
        raise ValueError(f"{key!r} is not a rotation: max |R^T R - I| = {worst:.3g} (more than {ROT_REFUSE:g} "
                         "cannot be drift; check the layout: columns must be the gripper axes in the world frame)")
    if worst > ROT_REPAIR:
        warnings.warn(f"{key!r}: re-orthonormalised rotation matrices with drift {worst:.2g}", stacklevel=3)
        return project_to_so3(R)
    return R


def _resample_points(pc: torch.Tensor, n: int) -> torch.Tensor:
    from sdp.encoders import farthest_point_sampling, gather_points

    b, to, m, c = pc.shape
    flat = pc.reshape(b * to, m, c)
    idx = farthest_point_sampling(flat[..., :3], n)  # deterministic, rotation invariant start
    return gather_points(flat, idx).reshape(b, to, n, c)


def validate_batch(batch: dict[str, torch.Tensor], config: PolicyConfig, with_action: bool) -> dict[str, torch.Tensor]:
    """Check keys, shapes, dtypes and values; return the batch, repaired on a copy where that is safe.

    Raises ``KeyError`` (missing key), ``TypeError`` (not a floating-point tensor) or ``ValueError`` (shape, NaN/inf,
    too few points, not a rotation).
    """
    kind = "batch" if with_action else "observation"
    if not isinstance(batch, dict):
        raise TypeError(f"{kind} must be a dict of tensors, got {type(batch).__name__}")
    if "ee_pos" not in batch:
        raise KeyError(f"{kind} is missing key 'ee_pos' (expected shape (B, To, A, 3))")
    shapes = expected_shapes(config, -1, with_action)
    for key, shape in shapes.items():
        if key not in batch:
            raise KeyError(f"{kind} is missing key {key!r} (expected shape {_fmt(shape)})")
        x = batch[key]
        if not isinstance(x, torch.Tensor):
            raise TypeError(f"{key!r} must be a torch.Tensor, got {type(x).__name__}")
        if not x.is_floating_point():
            raise TypeError(f"{key!r} must be a floating-point tensor, got {x.dtype}")
    b = batch["ee_pos"].shape[0] if batch["ee_pos"].dim() > 0 else -1
    for key, shape in expected_shapes(config, b, with_action).items():
        x = batch[key]
        if x.dim() != len(shape) or any(s is not None and s != d for s, d in zip(shape, x.shape)):
            raise ValueError(f"{key!r} must have shape {_fmt(shape)}, got {tuple(x.shape)}")
        if not torch.isfinite(x).all():
            raise ValueError(f"{key!r} contains NaN or inf")
    out = dict(batch)
    n = batch["point_cloud"].shape[2]
    if n < MIN_POINTS:
        raise ValueError(f"'point_cloud' has {n} points; at least {MIN_POINTS} are needed "
                         f"(configured: {config.n_points})")
    if n > config.n_points:
        warnings.warn(f"'point_cloud' has {n} points, the policy expects {config.n_points}: resampling by farthest "
                      "point sampling", stacklevel=2)
        out["point_cloud"] = _resample_points(batch["point_cloud"], config.n_points)
    out["ee_rot"] = _check_rotations("ee_rot", batch["ee_rot"])
    if with_action:
        R = batch["action"][..., 3:12].unflatten(-1, (3, 3)).transpose(-1, -2)
        _check_rotations("action (rotation columns 3:12)", R)
    return out
