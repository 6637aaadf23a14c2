"""Speed benchmark of policies: action-chunk latency, training-step time, peak memory, parameters and FLOPs.

Every number is measured in the same process and run, so ratios between policies are meaningful; nothing here is
asserted by tests (they only check that the harness runs and writes the documented JSON).

JSON layout (``sdp bench --json FILE``)::

    {"device": str, "threads": int, "results": [{"policy": str, "preset": str, "batch": int, "ddim_steps": int,
      "chunk_latency_s": float, "train_step_s": float | null, "peak_mem_mb": float, "params": int,
      "gflop_per_chunk": float | null}, ...]}
"""

from __future__ import annotations

import ctypes
import statistics
import time
from dataclasses import asdict, dataclass
from typing import Any

import torch

__all__ = ["BenchResult", "benchmark_policy", "synthetic_batch", "format_results", "tune_malloc", "peak_memory"]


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

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def tune_malloc(mmap_threshold: int = 1 << 30, trim_threshold: int = 1 << 31) -> bool:
    """Raise glibc's mmap and trim thresholds (``mallopt``) so large tensors reuse heap memory instead of fresh pages.

    Large-batch CPU runs otherwise spend much time in page faults (DESIGN.md section 9). Returns False off glibc.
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
    pos = ee_pos[:, -1:] + torch.linspace(0, 1, h)[None, :, None, None] * 0.05 * torch.randn(batch, 1, a, 3, generator=g)
    rot = ee_rot[:, -1:].expand(batch, h, a, 3, 3).transpose(-1, -2).flatten(-2)
    g_cmd = torch.ones(batch, h, a, 1)
    out = {"point_cloud": pc, "ee_pos": ee_pos, "ee_rot": ee_rot.contiguous(), "gripper": grip,
           "action": torch.cat([pos, rot, g_cmd], -1)}
    return {k: v.to(device=device, dtype=dtype) for k, v in out.items()}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _median_time(fn, repeats: int, warmup: int, device: torch.device) -> float:
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _flops(fn) -> float | None:
    try:
        from torch.utils.flop_counter import FlopCounterMode
    except ImportError:  # pragma: no cover - older torch
        return None
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops() / 1e9


def benchmark_policy(policy, preset: str, *, ddim_steps: int = 8, latency_batch: int = 1, train_batch: int | None = 32,
                     repeats: int = 5, warmup: int = 2, device: str | torch.device = "cpu",
                     count_flops: bool = True) -> BenchResult:
    """Measure one policy: median chunk latency at ``latency_batch``, one training step at ``train_batch``.

    The policy's normaliser is fitted on a synthetic batch; ``num_inference_steps`` is set to ``ddim_steps`` for the
    latency measurement (DDIM sampling), and restored afterwards.
    """
    device = torch.device(device)
    policy = policy.to(device)
    cfg = policy.config
    policy.fit_normalizer(synthetic_batch(cfg, 64, device))
    saved = (getattr(cfg, "num_inference_steps", None), getattr(cfg, "sampler", None))
    if saved[0] is not None:
        cfg.num_inference_steps = ddim_steps
    if saved[1] is not None:
        cfg.sampler = "ddim"
    try:
        obs = {k: v for k, v in synthetic_batch(cfg, latency_batch, device, seed=1).items() if k != "action"}
        policy.eval()

        def chunk():
            with torch.no_grad():
                policy.predict_action(obs)

        latency = _median_time(chunk, repeats, warmup, device)
        gflop = _flops(chunk) if count_flops else None
        with peak_memory(device) as mem:
            chunk()
        peak = mem.mb
        train_s = None
        if train_batch:
            batch = synthetic_batch(cfg, train_batch, device, seed=2)
            policy.train()
            opt = torch.optim.AdamW(policy.parameters(), lr=1e-4)

            def step():
                opt.zero_grad(set_to_none=True)
                policy.compute_loss(batch).backward()
                opt.step()

            train_s = _median_time(step, max(1, repeats // 2), 1, device)
            with peak_memory(device) as mem:
                step()
            peak = max(peak, mem.mb)
    finally:
        if saved[0] is not None:
            cfg.num_inference_steps = saved[0]
        if saved[1] is not None:
            cfg.sampler = saved[1]
    params = sum(p.numel() for p in policy.parameters())
    return BenchResult(policy.name, preset, latency_batch, ddim_steps, latency, train_s, peak, params, gflop)


def format_results(results: list[BenchResult], reference: str | None = "diffpo") -> str:
    """A table of results, plus the latency ratio of every policy to ``reference`` at the same DDIM steps."""
    head = f"{'policy':<10} {'preset':<10} {'B':>3} {'K':>3} {'chunk ms':>9} {'train B s':>10} {'peak MB':>8} " \
           f"{'params':>11} {'GFLOP':>7} {'ratio':>6}"
    lines = [head, "-" * len(head)]
    ref = {r.ddim_steps: r.chunk_latency_s for r in results if r.policy == reference}
    for r in results:
        ratio = f"{r.chunk_latency_s / ref[r.ddim_steps]:6.2f}" if r.ddim_steps in ref else f"{'-':>6}"
        train = f"{r.train_step_s:10.3f}" if r.train_step_s is not None else f"{'-':>10}"
        gflop = f"{r.gflop_per_chunk:7.2f}" if r.gflop_per_chunk is not None else f"{'-':>7}"
        lines.append(f"{r.policy:<10} {r.preset:<10} {r.batch:>3} {r.ddim_steps:>3} {r.chunk_latency_s * 1e3:9.1f} "
                     f"{train} {r.peak_mem_mb:8.1f} {r.params:>11,} {gflop} {ratio}")
    return "\n".join(lines)
