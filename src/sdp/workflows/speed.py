"""Speed benchmark of policies: action-chunk latency, training-step time, peak memory, parameters and FLOPs.

Every number is measured in the same process and run, so ratios between policies are meaningful; nothing here is
asserted by tests (they only check that the harness runs and writes the documented JSON).

Wall times on a shared machine include other processes' work; every timing is therefore also taken as the process' CPU
time (``time.process_time``: all its threads), which with one thread (``--threads 1``) is the robust measure of cost.
The 1-minute load average is recorded before and after each policy.

JSON layout (``sdp bench --json FILE``)::

    {"device": str, "threads": int, "malloc_tuning": bool, "load_avg": [float, float],
     "results": [{"policy": str, "preset": str, "batch": int, "ddim_steps": int,
      "chunk_latency_s": float, "train_step_s": float | null, "peak_mem_mb": float, "params": int,
      "gflop_per_chunk": float | null, "chunk_cpu_s": float, "train_step_cpu_s": float | null,
      "overrides": {str: str}, "load_avg": float, "jit_inference": bool | null,
      "train_compile": str, "mixed_precision": str, "tf32": bool, "interleaved": bool}, ...]}
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import statistics
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from typing import Any

import torch

from sdp.training.compile import compile_loss
from sdp.training.precision import AUTOCAST_DTYPES, tf32
from sdp.training.schedule import make_optimizer

__all__ = ["BenchResult", "benchmark_policy", "interleaved_latency", "synthetic_batch", "format_results", "tune_malloc",
           "peak_memory", "count_parameters", "match_parameters", "load_average"]


@dataclass
class BenchResult:
    policy: str
    preset: str
    batch: int
    ddim_steps: int
    chunk_latency_s: float
    train_step_s: float | None
    peak_mem_mb: float
    params: int
    gflop_per_chunk: float | None
    chunk_cpu_s: float | None = None
    train_step_cpu_s: float | None = None
    overrides: dict[str, str] = field(default_factory=dict)
    load_avg: float | None = None
    jit_inference: bool | None = None  # the chunk ran through traces (None: the policy has no such setting)
    train_compile: str = "no"  # torch.compile backend of the training step's loss
    mixed_precision: str = "no"  # autocast dtype of the training step
    tf32: bool = False
    interleaved: bool = False  # chunk latency measured round-robin with the other rows (interleaved_latency)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def tune_malloc(mmap_threshold: int = 1 << 30, trim_threshold: int = 1 << 31) -> bool:
    """Raise glibc's mmap and trim thresholds (``mallopt``) so large tensors reuse heap memory instead of fresh pages.

    Large-batch CPU runs otherwise spend much time in page faults (docs/design.md section 9). Returns False off glibc.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3
    return bool(libc.mallopt(m_mmap_threshold, int(mmap_threshold))) and bool(libc.mallopt(m_trim_threshold,
                                                                                             int(trim_threshold)))


class peak_memory:
    """Context manager measuring the peak memory of a block in MB: CUDA allocator peak, or the process' peak RSS
    growth on Linux CPUs (``VmHWM`` after resetting it through ``/proc/self/clear_refs``)."""

    def __init__(self, device: torch.device):
        self.device = torch.device(device)
        self.mb = float("nan")

    @staticmethod
    def _status(key: str) -> float:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key):
                    return float(line.split()[1]) / 1024.0
        return float("nan")

    def __enter__(self):
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
            torch.cuda.reset_peak_memory_stats(self.device)
            self._base = torch.cuda.memory_allocated(self.device) / 2**20
        else:
            try:
                with open("/proc/self/clear_refs", "w") as f:
                    f.write("5")
                self._base = self._status("VmRSS")
            except OSError:
                self._base = float("nan")
        return self

    def __exit__(self, *exc):
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
            self.mb = torch.cuda.max_memory_allocated(self.device) / 2**20 - self._base
        else:
            self.mb = self._status("VmHWM") - self._base
        return False


def synthetic_batch(config, batch: int, device: torch.device, dtype: torch.dtype = torch.float32,
                    seed: int = 0) -> dict[str, torch.Tensor]:
    """A training batch of the right shapes (points in a 0.4 m box, actions drifting from the gripper)."""
    g = torch.Generator().manual_seed(seed)
    to, a, h, n = config.n_obs_steps, config.n_arms, config.horizon, config.n_points
    xyz = (torch.rand(batch, to, n, 3, generator=g) - 0.5) * 0.4
    pc = torch.cat([xyz, torch.rand(batch, to, n, 3, generator=g)], -1)
    ee_pos = 0.1 * torch.randn(batch, to, a, 3, generator=g)
    q, _ = torch.linalg.qr(torch.randn(batch, 1, a, 3, 3, generator=g))
    ee_rot = (q * torch.linalg.det(q)[..., None, None].sign()).expand(batch, to, a, 3, 3)
    grip = 0.08 * torch.rand(batch, to, a, 1, generator=g)
    pos = ee_pos[:, -1:] + (torch.linspace(0, 1, h)[None, :, None, None] * 0.05
                            * torch.randn(batch, 1, a, 3, generator=g))
    rot = ee_rot[:, -1:].expand(batch, h, a, 3, 3).transpose(-1, -2).flatten(-2)
    g_cmd = torch.ones(batch, h, a, 1)
    out = {"point_cloud": pc, "ee_pos": ee_pos, "ee_rot": ee_rot.contiguous(), "gripper": grip,
           "action": torch.cat([pos, rot, g_cmd], -1)}
    return {k: v.to(device=device, dtype=dtype) for k, v in out.items()}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def load_average() -> float:
    """The 1-minute load average (NaN where the OS has none)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def _median_time(fn, repeats: int, warmup: int, device: torch.device) -> tuple[float, float]:
    """Median wall time and median process CPU time (seconds) of ``fn`` over ``repeats`` calls after ``warmup``."""
    for _ in range(warmup):
        fn()
    _sync(device)
    walls, cpus = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        _sync(device)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus)


def count_parameters(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def match_parameters(make, target: int, widths: tuple[int, ...], multiple: int = 8,
                     limit: int = 4096) -> tuple[int, ...]:
    """Widths ``w * widths / widths[0]`` (``w`` a multiple of ``multiple``) whose model ``make(widths)`` has the
    parameter count closest to ``target``; used to compare a baseline with SDP at matched size. ``make`` builds the
    model."""
    ratios = [d / widths[0] for d in widths]
    best, best_err = tuple(widths), None
    for w in range(multiple, limit + 1, multiple):
        dims = tuple(int(round(w * r / multiple)) * multiple or multiple for r in ratios)
        n = count_parameters(make(dims))
        err = abs(n - target)
        if best_err is None or err < best_err:
            best, best_err = dims, err
        if n > target:
            break
    return best


def _flops(fn) -> float | None:
    try:
        from torch.utils.flop_counter import FlopCounterMode
    except ImportError:  # pragma: no cover - older torch
        return None
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops() / 1e9


@contextlib.contextmanager
def _inference(policy, **settings: Any) -> Iterator[None]:
    """Within the block ``policy`` samples with ``settings`` (keys of :data:`~sdp.policies.base.INFERENCE_FIELDS`;
    those its config lacks are skipped). Set, and restored after, by :meth:`~sdp.policies.base.Policy.set_inference`:
    the config is the policy's, never written from here."""
    settings = {k: v for k, v in settings.items() if hasattr(policy.config, k)}
    saved = {k: getattr(policy.config, k) for k in settings}
    if settings:
        policy.set_inference(settings)
    try:
        yield
    finally:
        if saved:
            policy.set_inference(saved)


def _ddim(policy, ddim_steps: int) -> contextlib.AbstractContextManager[None]:
    """Within the block ``policy`` samples with DDIM (Euler for a rectified-flow policy) and ``ddim_steps`` steps
    (settings restored after)."""
    sampler = "euler" if policy.config.prediction_type == "flow" else "ddim"
    return _inference(policy, num_inference_steps=ddim_steps, sampler=sampler)


def _observation(cfg, batch: int, device: torch.device) -> dict[str, torch.Tensor]:
    return {k: v for k, v in synthetic_batch(cfg, batch, device, seed=1).items() if k != "action"}


def interleaved_latency(runs: list[tuple[Any, int]], repeats: int = 5, latency_batch: int = 1, warmup: int = 2,
                        device: str | torch.device = "cpu") -> list[tuple[float, float]]:
    """Median chunk latency ``(wall s, CPU s)`` of every ``(policy, ddim_steps)`` in ``runs``, measured round-robin:
    each round times one chunk of every run in turn, so a slow phase of a shared machine slows all runs alike and the
    ratios between them stay fair (timed one after the other, the same chunk drifted with the machine's load within
    minutes; docs/performance.md).
    The policies must have fitted normalisers (as :func:`benchmark_policy` leaves them)."""
    device = torch.device(device)
    calls = []
    for policy, k in runs:
        obs = _observation(policy.config, latency_batch, device)

        def call(policy=policy, k=k, obs=obs):
            with _ddim(policy, k), torch.no_grad():
                policy.predict_action(obs)

        policy.eval()
        calls.append(call)
    for _ in range(warmup):
        for call in calls:
            call()
    walls: list[list[float]] = [[] for _ in calls]
    cpus: list[list[float]] = [[] for _ in calls]
    for _ in range(repeats):
        for i, call in enumerate(calls):
            _sync(device)
            c0, t0 = time.process_time(), time.perf_counter()
            call()
            _sync(device)
            walls[i].append(time.perf_counter() - t0)
            cpus[i].append(time.process_time() - c0)
    return [(statistics.median(w), statistics.median(c)) for w, c in zip(walls, cpus)]


def bench_optimizer(policy):
    """The optimiser of a timed training step: the one training uses (AdamW), with fixed settings."""
    return make_optimizer(policy.parameters(), lr=1e-4, betas=(0.9, 0.999), weight_decay=1e-2)


def _train_step_time(policy, batch, repeats: int, device: torch.device, train_compile: str, mixed_precision: str,
                     tf32_on: bool) -> tuple[float, float, float]:
    """Median wall and CPU seconds of one optimiser step on ``batch`` (the optimiser training uses), and the peak
    memory (MB) of one more step (:func:`benchmark_policy`)."""
    policy.train()
    opt = bench_optimizer(policy)
    loss_fn = policy.compute_loss if train_compile == "no" else compile_loss(policy.compute_loss, batch, train_compile)
    low = AUTOCAST_DTYPES[mixed_precision]

    def step():
        opt.zero_grad(set_to_none=True)
        with torch.autocast(device.type, dtype=low, enabled=low is not None):
            loss = loss_fn(batch)
        loss.backward()
        opt.step()

    with tf32(tf32_on):
        wall, cpu = _median_time(step, max(1, repeats // 2), 1, device)
        with peak_memory(device) as mem:
            step()
    return wall, cpu, mem.mb


def benchmark_policy(policy, preset: str, *, ddim_steps: int = 8, latency_batch: int = 1, train_batch: int | None = 32,
                     repeats: int = 5, warmup: int = 2, device: str | torch.device = "cpu",
                     count_flops: bool = True, train_compile: str = "no", mixed_precision: str = "no",
                     tf32_on: bool = False) -> BenchResult:
    """Measure one policy: median chunk latency at ``latency_batch``, one training step at ``train_batch``.

    The policy's normaliser is fitted on a synthetic batch; ``num_inference_steps`` is set to ``ddim_steps`` for the
    latency measurement (DDIM sampling), and restored afterwards, both by
    :meth:`~sdp.policies.base.Policy.set_inference`. The training step can run its loss through
    ``torch.compile`` (``train_compile``: a backend name; the compilation falls in the warm-up step), under autocast
    (``mixed_precision``: ``"bf16"`` or ``"fp16"``, without loss scaling: a timing, not a training run) and with TF32
    (``tf32_on``), as ``sdp train --compile / --mixed-precision / --tf32`` do.
    """
    if mixed_precision not in AUTOCAST_DTYPES:
        raise ValueError(f"mixed_precision must be one of {sorted(AUTOCAST_DTYPES)}, got {mixed_precision!r}")
    device = torch.device(device)
    policy = policy.to(device)
    cfg = policy.config  # for the shapes only: set_inference replaces the config object (with the same shapes)
    policy.fit_normalizer(synthetic_batch(cfg, 64, device))
    with _ddim(policy, ddim_steps):
        obs = _observation(cfg, latency_batch, device)
        policy.eval()

        def chunk():
            with torch.no_grad():
                policy.predict_action(obs)

        load = load_average()
        latency, latency_cpu = _median_time(chunk, repeats, warmup, device)
        gflop = None
        if count_flops:  # a FLOP counter sees eager operations only, not inside a TorchScript trace: count those
            with _inference(policy, jit_inference=False):
                gflop = _flops(chunk)
        with peak_memory(device) as mem:
            chunk()
        peak = mem.mb
        train_s = train_cpu = None
        if train_batch:
            train_s, train_cpu, train_mb = _train_step_time(policy, synthetic_batch(cfg, train_batch, device, seed=2),
                                                            repeats, device, train_compile, mixed_precision, tf32_on)
            peak = max(peak, train_mb)
    return BenchResult(policy.name, preset, latency_batch, ddim_steps, latency, train_s, peak, count_parameters(policy),
                       gflop, latency_cpu, train_cpu, load_avg=load,
                       jit_inference=getattr(policy.config, "jit_inference", None), train_compile=train_compile,
                       mixed_precision=mixed_precision, tf32=tf32_on)


def format_results(results: list[BenchResult], reference: str | None = "diffpo") -> str:
    """A table of results, plus the latency ratio of every policy to ``reference`` at the same DDIM steps (wall time;
    CPU time in brackets).

    Columns: ``chunk ms`` (wall) and ``cpu`` (process CPU time) per action chunk; ``train s`` and ``cpu`` per training
    step at the training batch; ``load`` the 1-minute load average when the policy's measurement started.
    """
    head = f"{'policy':<10} {'preset':<10} {'B':>3} {'K':>3} {'chunk ms':>9} {'cpu ms':>8} {'train s':>8} " \
           f"{'cpu s':>7} {'peak MB':>8} {'params':>11} {'GFLOP':>7} {'ratio':>13} {'load':>5}"
    lines = [head, "-" * len(head)]
    ref = {r.ddim_steps: r for r in results if r.policy == reference}

    def num(v: float | None, fmt: str, width: int, scale: float = 1.0) -> str:
        return f"{v * scale:{width}{fmt}}" if v is not None else f"{'-':>{width}}"

    for r in results:
        ratio = f"{'-':>13}"
        if r.ddim_steps in ref:
            q = ref[r.ddim_steps]
            cpu = f"({r.chunk_cpu_s / q.chunk_cpu_s:.2f})" if r.chunk_cpu_s and q.chunk_cpu_s else ""
            ratio = f"{r.chunk_latency_s / q.chunk_latency_s:6.2f} {cpu:>6}"
        lines.append(f"{r.policy:<10} {r.preset:<10} {r.batch:>3} {r.ddim_steps:>3} {r.chunk_latency_s * 1e3:9.1f} "
                     f"{num(r.chunk_cpu_s, '.1f', 8, 1e3)} {num(r.train_step_s, '.3f', 8)} "
                     f"{num(r.train_step_cpu_s, '.3f', 7)} {r.peak_mem_mb:8.1f} {r.params:>11,} "
                     f"{num(r.gflop_per_chunk, '.2f', 7)} {ratio} {num(r.load_avg, '.2f', 5)}")
    notes = {f"{r.policy} overrides: " + " ".join(f"{k}={v}" for k, v in r.overrides.items()): None
             for r in results if r.overrides}
    modes = {r.policy: "traced" if r.jit_inference else "eager" for r in results}
    notes["inference: " + ", ".join(f"{k} {v}" for k, v in modes.items()) + " (jit_inference)"] = None
    if any(r.interleaved for r in results):
        notes["chunk latencies measured round-robin over all rows (--interleave)"] = None
    for r in results:
        if r.train_step_s is not None and (r.train_compile != "no" or r.mixed_precision != "no" or r.tf32):
            notes[f"{r.policy} training step: compile {r.train_compile}, autocast {r.mixed_precision}, "
                  f"tf32 {'on' if r.tf32 else 'off'}"] = None
    return "\n".join(lines + list(notes))
