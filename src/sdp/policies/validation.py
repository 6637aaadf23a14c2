"""Checks of observation and training batches, with messages that name the key, the expected and the found shape."""

from __future__ import annotations

import torch

from .config import PolicyConfig

__all__ = ["validate_batch", "expected_shapes"]


def expected_shapes(config: PolicyConfig, batch: int, with_action: bool) -> dict[str, tuple]:
    """Expected shape per key; ``None`` entries are free (the batch size and the number of points)."""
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


def validate_batch(batch: dict[str, torch.Tensor], config: PolicyConfig, with_action: bool) -> None:
    """Raise ``KeyError`` / ``ValueError`` / ``TypeError`` for missing keys, wrong shapes, dtypes, or NaN/inf values."""
    if "ee_pos" not in batch:
        raise KeyError("observation is missing key 'ee_pos' (expected shape (B, To, A, 3))")
    b = batch["ee_pos"].shape[0] if batch["ee_pos"].dim() > 0 else -1
    for key, shape in expected_shapes(config, b, with_action).items():
        if key not in batch:
            raise KeyError(f"{'batch' if with_action else 'observation'} is missing key {key!r} (expected shape {_fmt(shape)})")
        x = batch[key]
        if not isinstance(x, torch.Tensor):
            raise TypeError(f"{key!r} must be a torch.Tensor, got {type(x).__name__}")
        if not x.is_floating_point():
            raise TypeError(f"{key!r} must be a floating-point tensor, got {x.dtype}")
        if x.dim() != len(shape) or any(s is not None and s != d for s, d in zip(shape, x.shape)):
            raise ValueError(f"{key!r} must have shape {_fmt(shape)}, got {tuple(x.shape)}")
        if not torch.isfinite(x).all():
            raise ValueError(f"{key!r} contains NaN or inf")
