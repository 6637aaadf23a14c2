"""Activation checkpointing of a network's blocks (the memory lever of the ``paper`` preset, docs/performance.md).

:func:`recompute` runs a block so that, while gradients are recorded, only its inputs are kept and it runs again in
the backward pass (``torch.utils.checkpoint``, non-reentrant): the same values and gradients for less memory and
about one more forward of the block. The encoder and the SDTU switch it per block with ``checkpoint_blocks``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.utils.checkpoint

__all__ = ["recompute"]


def recompute(enabled: bool, fn: Callable[..., torch.Tensor], *args: torch.Tensor) -> torch.Tensor:
    """``fn(*args)``, recomputed in the backward pass when ``enabled`` and gradients are being recorded (a plain call
    otherwise: inference and ``torch.no_grad`` keep nothing either way)."""
    if enabled and torch.is_grad_enabled():
        return torch.utils.checkpoint.checkpoint(fn, *args, use_reentrant=False)
    return fn(*args)
