"""A process-wide cache for constant tensors (grid matrices, Clebsch-Gordan maps, degree masks).

``functools.cache`` alone would keep whatever tensor the first call built: under ``torch.inference_mode`` that is an
*inference tensor*, which autograd later refuses to use ("Inference tensors cannot be saved for backward"), so a
prediction before the first training step would break training. :func:`constant_cache` builds outside inference
mode and without autograd, so the cached value is an ordinary constant in either mode.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

import torch

__all__ = ["constant_cache"]

F = TypeVar("F", bound=Callable)


def constant_cache(fn: F) -> F:
    """``functools.cache`` for functions returning tensors (or tuples of them) that must stay ordinary tensors."""

    @functools.cache
    def build(*args, **kwargs):
        with torch.inference_mode(False), torch.no_grad():
            return fn(*args, **kwargs)

    return functools.wraps(fn)(build)
