"""A process-wide cache for constant tensors (grid matrices, Clebsch-Gordan maps, degree masks).

``functools.cache`` alone would keep whatever tensor the first call built: under ``torch.inference_mode`` that is an
*inference tensor*, which autograd later refuses to use ("Inference tensors cannot be saved for backward"), so a
prediction before the first training step would break training. :func:`constant_cache` builds outside inference
mode and without autograd, so the cached value is an ordinary constant in either mode; ``torch.compile`` takes it as
a constant of the graph.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

import torch

__all__ = ["constant_cache"]

F = TypeVar("F", bound=Callable)

_VALUES: dict[tuple, object] = {}


def constant_cache(fn: F) -> F:
    """``functools.cache`` for functions of hashable positional arguments returning constants: tensors (or tuples of
    them) that must stay ordinary tensors, or index tuples. Under ``torch.compile`` a value built before tracing is read
    as a constant (:mod:`sdp.training.compile`)."""

    def build(*args):
        with torch.inference_mode(False), torch.no_grad():
            return fn(*args)

    name = (fn.__module__, fn.__qualname__)

    def call(*args):
        # a plain dict lookup: torch.compile reads a value built earlier as a constant of its graph instead of tracing
        # the builder (random rotations, pseudo-inverses)
        value = _VALUES.get((name, args))
        if value is None:
            value = _VALUES[(name, args)] = build(*args)
        return value

    return functools.wraps(fn)(call)
