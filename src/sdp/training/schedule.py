"""Optimiser and learning-rate schedule: AdamW, linear warm-up then cosine decay to zero (or constant).

``lr(step) = lr_max * f(step)`` with, for ``W`` warm-up steps out of ``S``:

    f(step) = (step + 1) / W                                         for step < W
    f(step) = 0.5 * (1 + cos(pi * (step - W) / max(1, S - W)))       afterwards (cosine), or 1 (constant)

``step`` counts optimiser steps already taken, so the very first update uses ``lr_max / W``, not zero.
"""

from __future__ import annotations

import math

import torch

from .config import SCHEDULES

__all__ = ["SCHEDULES", "lr_factor", "make_optimizer", "make_scheduler"]


def lr_factor(step: int, total_steps: int, warmup_steps: int, kind: str = "cosine") -> float:
    """Multiplier of the base learning rate at optimiser step ``step`` (0-based)."""
    if kind not in SCHEDULES:
        raise ValueError(f"unknown learning-rate schedule {kind!r}; choose one of {SCHEDULES}")
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    if kind == "constant":
        return 1.0
    progress = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    return 0.5 * (1.0 + math.cos(math.pi * progress))


def make_optimizer(params, lr: float, betas: tuple[float, float], weight_decay: float, eps: float = 1e-8):
    """AdamW over ``params``: the fused implementation where every parameter is a floating-point CPU or CUDA tensor
    (one kernel over all tensors instead of a loop over them, the same update; timing in docs/performance.md), the
    default one otherwise."""
    params = list(params)
    tensors = [q for g in params for q in (g["params"] if isinstance(g, dict) else [g])]
    fused = bool(tensors) and all(q.device.type in ("cpu", "cuda") and q.is_floating_point() for q in tensors)
    kwargs = dict(lr=lr, betas=tuple(betas), weight_decay=weight_decay, eps=eps)
    if fused:
        try:
            return torch.optim.AdamW(params, fused=True, **kwargs)
        except (RuntimeError, TypeError, ValueError):  # a build or dtype without the fused kernel
            pass
    return torch.optim.AdamW(params, **kwargs)


def make_scheduler(optimizer, total_steps: int, warmup_steps: int, kind: str = "cosine"):
    """``LambdaLR`` applying :func:`lr_factor`; call ``scheduler.step()`` once per optimiser step."""
    lr_factor(0, total_steps, warmup_steps, kind)  # validates kind
    return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, total_steps, warmup_steps, kind))
