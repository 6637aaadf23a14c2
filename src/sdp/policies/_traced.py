"""Frozen TorchScript traces of a policy's per-step inference function, cached by input signature and weights.

At batch 1 a denoising step is hundreds of small operations, and the interpreter's cost per operation is a large share
of the step; a frozen trace runs the same operations (same numbers) without that cost, and freezing folds the weights
and the derived weights of the fast paths into the graph as constants. ``torch.compile`` would fuse more, but its
compilation on a CPU costs far more than it saves at inference. Timings: docs/performance.md.

A trace is only valid for the weights, shapes, dtypes and devices it was recorded with, so :class:`TraceCache` keys
every trace by the inputs' signature and stamps it with every parameter's and buffer's version counter and storage: an
optimizer step, ``load_state_dict`` or ``.to()`` makes the next call trace again.
The traced function must be a pure function of its tensor inputs and of the module's state, with no branch on tensor
values (shape checks are fine: they ran once, while tracing, for the same shapes). The eager function stays the
reference: ``tests/policies/test_traced.py`` checks that both give the same actions. The traces add to the process'
memory (measured for the ``paper`` SDP in docs/performance.md), and an evicted trace does not give all of it back:
TorchScript keeps the types it made for the traced submodules in its global compilation unit (measured per
``cpu-small`` SDP trace in docs/deployment.md, "Limits"). A process that meets
unboundedly many signatures (a server) therefore calls :meth:`TraceCache.freeze` once its own shapes are traced:
new signatures then run eagerly (the same numbers) and memory stays bounded.
"""

from __future__ import annotations

import logging
import warnings
from collections import OrderedDict
from collections.abc import Callable
from itertools import chain

import torch
from torch import nn

__all__ = ["TraceCache"]

_log = logging.getLogger(__name__)


class _Call(nn.Module):
    """``fn(*tensors)`` as a module that owns ``owner``, so tracing sees the owner's parameters as module state."""

    def __init__(self, owner: nn.Module, fn: Callable[..., torch.Tensor]):
        super().__init__()
        self.owner = owner
        self.fn = fn

    def forward(self, *tensors: torch.Tensor) -> torch.Tensor:
        return self.fn(*tensors)


def _signature(tensors: tuple[torch.Tensor, ...]) -> tuple:
    return tuple((tuple(t.shape), t.dtype, t.device) for t in tensors)


def _stamp(module: nn.Module) -> tuple:
    return tuple((t._version, t.data_ptr()) for t in chain(module.parameters(), module.buffers()))


class TraceCache:
    """Traced, frozen versions of ``fn`` for the last ``max_entries`` input signatures of one module.

    ``cache(name, owner, fn, *tensors)`` returns ``fn(*tensors)``: from the trace of that signature when it is still
    valid for ``owner``'s weights, otherwise after tracing ``fn`` again (on clones of ``tensors``, outside inference
    mode, with autograd off). Call it with autograd off (``no_grad`` or ``inference_mode``): a trace has no backward.
    """

    def __init__(self, max_entries: int = 4):
        self.max_entries = max_entries
        self.frozen = False
        self._traces: OrderedDict[tuple, tuple[tuple, torch.jit.ScriptModule | None]] = OrderedDict()

    def __getstate__(self) -> dict:  # copies and pickles of a policy start with no traces (they hold the old weights)
        return {"max_entries": self.max_entries}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["max_entries"])

    def __len__(self) -> int:
        return len(self._traces)

    def clear(self) -> None:
        self._traces.clear()

    def freeze(self) -> None:
        """Trace nothing new from now on: signatures not traced yet (or whose weights changed) run eagerly."""
        self.frozen = True

    def get(self, name: str, owner: nn.Module, fn: Callable[..., torch.Tensor],
            example: tuple[torch.Tensor, ...]) -> Callable[..., torch.Tensor]:
        """The frozen trace of ``fn`` for inputs shaped like ``example`` and ``owner``'s current weights; ``fn`` itself
        where tracing is not available or failed (once per signature and weights: a failure is remembered)."""
        key = (name, _signature(example))
        stamp = _stamp(owner)
        hit = self._traces.get(key)
        if hit is not None and hit[0] == stamp:
            self._traces.move_to_end(key)
            return fn if hit[1] is None else hit[1]
        if self.frozen:
            return fn
        traced = self._trace(owner, fn, example)
        self._traces[key] = (stamp, traced)
        self._traces.move_to_end(key)
        while len(self._traces) > self.max_entries:
            self._traces.popitem(last=False)
        return fn if traced is None else traced

    def __call__(self, name: str, owner: nn.Module, fn: Callable[..., torch.Tensor],
                 *tensors: torch.Tensor) -> torch.Tensor:
        return self.get(name, owner, fn, tensors)(*tensors)

    @staticmethod
    def _trace(owner: nn.Module, fn: Callable[..., torch.Tensor], example: tuple[torch.Tensor, ...]
               ) -> torch.jit.ScriptModule | None:
        if not hasattr(torch.jit, "trace") or not hasattr(torch.jit, "freeze"):
            return None
        modes = [m.training for m in owner.modules()]
        call = _Call(owner, fn)
        try:
            with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
                # PyTorch 2.13 marks torch.jit.trace deprecated (in favour of torch.compile, slow to compile on a CPU,
                # and torch.export); it still works, and where it stops working the eager path runs instead
                warnings.simplefilter("ignore", DeprecationWarning)
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                inputs = tuple(t.clone() for t in example)  # ordinary tensors even when the caller is in inference mode
                traced = torch.jit.trace(call.eval(), inputs, check_trace=False)
                return torch.jit.freeze(traced)
        except Exception as err:  # noqa: BLE001 - any tracing failure falls back to the (reference) eager function
            _log.warning("tracing %s failed (%s: %s); running it eagerly", type(owner).__name__, type(err).__name__,
                         err)
            return None
        finally:  # .eval() above reached the owner's modules: give them their own modes back
            for m, mode in zip(owner.modules(), modes):
                m.training = mode
