"""Where a policy's time goes: wall time, calls and FLOPs per module, for one action chunk and one training step.

:func:`profile_policy` times every submodule of a policy down to ``depth`` levels with forward hooks (inclusive
time: a module's row holds its children's), on the eager path (a TorchScript trace hides its modules, so
``jit_inference`` is off while profiling; the traced chunk is faster, docs/performance.md). FLOPs per module come
from ``torch.utils.flop_counter.FlopCounterMode``, which follows the same module tree. The chunk is one
``predict_action`` with DDIM ``ddim_steps``: a module's ``calls`` say how often one chunk runs it (the encoder once,
a denoiser ``ddim_steps`` times). The training step is the forward of ``compute_loss`` per module, then the backward
and the optimiser step as rows of their own; its module FLOPs are the forward's, its total forward and backward.
Containers (``ModuleList``) are never called and have no row; layers entered through ``forward_cm`` (inside the
SDTU) are timed but their FLOPs are counted only in their caller's. ``sdp bench --profile`` prints the tables
(:func:`format_profile`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import torch
from torch import nn

from .speed import _ddim, _inference, _observation, bench_optimizer, synthetic_batch

__all__ = ["ModuleRow", "profile_policy", "format_profile"]


@dataclasses.dataclass
class ModuleRow:
    """One row of a profile: ``name`` (the module path, or a phase in brackets), its depth in the module tree, calls
    and wall seconds per chunk or step (mean over the repeats), GFLOP per chunk or step (None where not counted)."""

    name: str
    depth: int
    calls: float
    seconds: float
    gflop: float | None = None


class _Timers:
    """Each module's inclusive wall time and calls (modules down to ``depth`` levels): forward hooks, and a timing
    wrapper around the coefficient-major entry ``forward_cm`` of the layers that have one (the SDTU calls those)."""

    def __init__(self, root: nn.Module, depth: int):
        self.modules = {name: m for name, m in root.named_modules() if name and name.count(".") < depth}
        self.seconds = dict.fromkeys(self.modules, 0.0)
        self.calls = dict.fromkeys(self.modules, 0)
        self._start: dict[str, list[float]] = {name: [] for name in self.modules}
        self._handles = []
        self._wrapped = []
        for name, m in self.modules.items():
            self._handles.append(m.register_forward_pre_hook(self._pre(name)))
            self._handles.append(m.register_forward_hook(self._post(name)))
            if callable(getattr(m, "forward_cm", None)):
                m.forward_cm = self._timed(name, m.forward_cm)  # an instance attribute: removed again by remove()
                self._wrapped.append(m)

    def _timed(self, name: str, fn: Callable) -> Callable:
        def call(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[name] += time.perf_counter() - t0
                self.calls[name] += 1
        return call

    def _pre(self, name: str) -> Callable:
        def hook(module, args):
            self._start[name].append(time.perf_counter())
        return hook

    def _post(self, name: str) -> Callable:
        def hook(module, args, output):
            self.seconds[name] += time.perf_counter() - self._start[name].pop()
            self.calls[name] += 1
        return hook

    def remove(self) -> None:
        for h in self._handles:
            h.remove()
        for m in self._wrapped:
            del m.forward_cm


def _module_flops(fn: Callable[[], object], root: nn.Module) -> dict[str, float]:
    """GFLOP per module path of ``root`` in one call of ``fn`` (``""``: all). FlopCounterMode names a module by the
    class of the outermost module called (a policy is not called itself: its encoder and denoiser are) and the path
    below it; only modules entered through ``forward`` are seen."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        fn()
    counts = counter.get_flop_counts()
    paths = {}
    for child_name, child in root.named_children():
        for sub, _ in child.named_modules():
            paths[type(child).__name__ + (f".{sub}" if sub else "")] = child_name + (f".{sub}" if sub else "")
    out = {"": sum(counts.get("Global", {}).values()) / 1e9}
    for key, ops in counts.items():
        if key in paths:
            out[paths[key]] = sum(ops.values()) / 1e9
    return out


def _rows(timers: _Timers, repeats: int, flops: dict[str, float], total: float) -> list[ModuleRow]:
    """The total, what ran outside the top-level modules, then every module that ran, indented under the nearest
    module above it that ran (containers never run)."""
    called = [name for name in timers.modules if timers.calls[name]]
    ran = set(called)
    rows = [ModuleRow("(total)", 0, 1.0, total, flops.get(""))]
    for name in called:
        parts = name.split(".")
        depth = 1 + sum(".".join(parts[:i]) in ran for i in range(1, len(parts)))
        rows.append(ModuleRow(name, depth, timers.calls[name] / repeats, timers.seconds[name] / repeats,
                              flops.get(name)))
    top = sum(r.seconds for r in rows if r.depth == 1)
    rows.insert(1, ModuleRow("(outside the modules: frames, normaliser, sampler)", 1, 1.0, max(0.0, total - top)))
    return rows


def profile_policy(policy, *, batch: int = 1, train_batch: int = 8, ddim_steps: int = 8, depth: int = 4,
                   repeats: int = 3, device: str | torch.device = "cpu") -> dict[str, list[ModuleRow]]:
    """``{"chunk": rows, "train step": rows}`` (module docstring); the normaliser is fitted on a synthetic batch, and
    the policy's inference settings are restored afterwards."""
    device = torch.device(device)
    policy = policy.to(device)
    cfg = policy.config
    policy.fit_normalizer(synthetic_batch(cfg, 64, device))
    out = {}
    with _ddim(policy, ddim_steps), _inference(policy, jit_inference=False):
        obs = _observation(cfg, batch, device)
        policy.eval()

        def chunk():
            with torch.no_grad():
                policy.predict_action(obs)

        chunk()  # warm-up: allocations and caches
        timers = _Timers(policy, depth)
        t0 = time.perf_counter()
        for _ in range(repeats):
            chunk()
        total = (time.perf_counter() - t0) / repeats
        timers.remove()
        out["chunk"] = _rows(timers, repeats, _module_flops(chunk, policy), total)
    if train_batch:
        out["train step"] = _train_profile(policy, synthetic_batch(cfg, train_batch, device, seed=2), depth, repeats)
    return out


def _train_profile(policy, batch: dict[str, torch.Tensor], depth: int, repeats: int) -> list[ModuleRow]:
    policy.train()
    opt = bench_optimizer(policy)

    def forward():
        opt.zero_grad(set_to_none=True)
        return policy.compute_loss(batch)

    forward().backward()  # warm-up
    opt.step()
    timers = _Timers(policy, depth)
    phases = {"forward": 0.0, "backward": 0.0, "optimiser step": 0.0}
    for _ in range(repeats):
        t0 = time.perf_counter()
        loss = forward()
        t1 = time.perf_counter()
        loss.backward()
        t2 = time.perf_counter()
        opt.step()
        t3 = time.perf_counter()
        for k, dt in zip(phases, (t1 - t0, t2 - t1, t3 - t2)):
            phases[k] += dt / repeats
    timers.remove()
    flops = _module_flops(forward, policy)  # per module: the forward's (the counter's backward attribution is loose)
    flops[""] = _module_flops(lambda: forward().backward(), policy)[""]
    rows = _rows(timers, repeats, {"": flops[""]}, sum(phases.values()))
    rows[1] = ModuleRow("(forward outside the modules: frames, normaliser, noise, loss)", 1, 1.0,
                        max(0.0, phases["forward"] - sum(r.seconds for r in rows[2:] if r.depth == 1)))
    rows.insert(1, ModuleRow("(forward)", 0, 1.0, phases["forward"]))
    rows += [ModuleRow("(backward)", 0, 1.0, phases["backward"]),
             ModuleRow("(optimiser step)", 0, 1.0, phases["optimiser step"])]
    for r in rows[3:-2]:  # module rows: the forward FLOPs of each module
        r.gflop = flops.get(r.name)
    return rows


def format_profile(rows: list[ModuleRow], title: str) -> str:
    """A table: module (indented by depth), calls, ms, share of the total, GFLOP."""
    total = rows[0].seconds or 1.0
    width = max(len("  " * r.depth + r.name) for r in rows)
    lines = [title, f"{'module':{width}} {'calls':>6} {'ms':>9} {'share':>6} {'GFLOP':>8}", "-" * (width + 33)]
    for r in rows:
        gflop = "" if r.gflop is None else f"{r.gflop:.3f}"
        lines.append(f"{'  ' * r.depth + r.name:{width}} {r.calls:>6.0f} {1e3 * r.seconds:>9.2f} "
                     f"{100 * r.seconds / total:>5.1f}% {gflop:>8}")
    return "\n".join(lines)
