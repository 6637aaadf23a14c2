"""``torch.compile`` of a training loss (``sdp train --compile``, ``sdp bench --compile``).

The network compiles to one graph per shape: its fast paths take their plain form while compiling (``S2Activation``,
``cached``, the small-row layer norm) and its constant tables (edge-frame Wigner maps, degree sums) are read from the
process-wide cache (:func:`sdp.so3._cache.constant_cache`) as constants. Those tables must exist before tracing: a
builder traced inside the encoder's loop over levels would break the graph there and send the whole loop back to eager
mode. :func:`compile_loss` therefore runs the loss once eagerly first. Only the input checks at the start of a loss
break the graph (they read tensor values).

The option is meant for GPUs. On a CPU, inductor compiled for long and the step was no faster than the eager fast
paths; worse, with PyTorch 2.13 its generated CPU code for the small test SDP's origin block (32 points onto one
query, after the block's RMS norms) corrupted memory (``free(): invalid next size``; each part alone, and
``aot_eager``, ran correctly), so inductor on a CPU device gets a warning. Measurements: docs/performance.md.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import torch

__all__ = ["compile_loss"]


def compile_loss(loss: Callable, example, backend: str) -> Callable:
    """``torch.compile(loss, backend=backend)`` after one eager call ``loss(example)`` without autograd (random state
    restored afterwards), so every constant table the loss reads is built before tracing."""
    devices = {v.device.type for v in example.values() if torch.is_tensor(v)} if isinstance(example, dict) else set()
    if backend == "inductor" and "cpu" in devices:
        warnings.warn("torch.compile with inductor on the CPU: slower than the eager fast paths here, and with PyTorch "
                      "2.13 its generated code crashed on the SDP encoder (docs/performance.md); meant for GPUs",
                      RuntimeWarning, stacklevel=2)
    with torch.no_grad(), torch.random.fork_rng():
        loss(example)
    return torch.compile(loss, backend=backend)
