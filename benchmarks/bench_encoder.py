"""Benchmark the spherical point-cloud encoder: time, parameters, peak memory and equivariance error per preset.

Usage::

    python benchmarks/bench_encoder.py                          # both presets, batch 1 and 32, forward only
    python benchmarks/bench_encoder.py --backward               # also a forward + backward (training) step
    python benchmarks/bench_encoder.py --tune-malloc            # glibc keeps freed memory (fewer page faults)
    python benchmarks/bench_encoder.py --equivariance           # float64 equivariance error per activation and grid
    python benchmarks/bench_encoder.py --json out.json

Every (preset, batch) case runs in a fresh subprocess so its peak resident memory is its own. Reported: the best and the
median wall time over ``--repeats`` runs, the CPU time of the best run (user + system; close to wall time when the
machine is not shared), the machine's load average before the run (other work on the cores inflates wall time), and
the peak resident memory of the subprocess above its level before the first forward.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

from sdp.encoders import PRESET_N_POINTS

MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": str(1 << 34), "MALLOC_TRIM_THRESHOLD_": str(1 << 34)}


def _inputs(B: int, N: int, Q: int, dtype):
    import torch

    g = torch.Generator().manual_seed(0)
    xyz = torch.randn(B, N, 3, generator=g, dtype=dtype) * torch.tensor([0.3, 0.2, 0.1], dtype=dtype)
    rgb = torch.rand(B, N, 3, generator=g, dtype=dtype)
    query = torch.randn(B, Q, 3, generator=g, dtype=dtype) * 0.1
    return xyz, rgb, query


def run_case(preset: str, batch: int, queries: int, threads: int, repeats: int, backward: bool) -> dict:
    """One case, in this process: build, warm up, time; returns a dict of measurements."""
    import torch

    from sdp.encoders import SphericalEncoder, encoder_preset

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    enc = SphericalEncoder(**encoder_preset(preset))
    n_points = PRESET_N_POINTS[preset]
    xyz, rgb, query = _inputs(batch, n_points, queries, torch.float32)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    def step():
        if backward:
            enc.zero_grad(set_to_none=True)
            out = enc(xyz, rgb, query)
            out.square().mean().backward()
        else:
            with torch.no_grad():
                enc(xyz, rgb, query)

    step()  # warm-up (allocations, caches)
    walls, cpus = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        step()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    best = min(range(repeats), key=walls.__getitem__)
    return {
        "preset": preset, "batch": batch, "queries": queries, "points": n_points, "threads": threads,
        "mode": "forward+backward" if backward else "forward", "params": sum(p.numel() for p in enc.parameters()),
        "best_ms": 1000 * walls[best], "median_ms": 1000 * statistics.median(walls),
        "cpu_ms_of_best": 1000 * cpus[best],
        "peak_mem_mb": (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024,
        "load_avg_1min": os.getloadavg()[0], "malloc_tuned": all(k in os.environ for k in MALLOC_ENV),
    }


def equivariance(preset: str, grids: list[tuple[int, int]], trials: int) -> list[dict]:
    """Float64 relative equivariance error of the preset at random initialisation, batch 1, two queries."""
    import torch

    from sdp.encoders import SphericalEncoder, encoder_preset
    from sdp.so3.testing import equivariance_error

    rows = []
    args = _inputs(1, PRESET_N_POINTS[preset], 2, torch.float64)
    for activation, res in [("gate", None)] + [(a, r) for a in ("s2", "separable") for r in grids]:
        torch.manual_seed(0)
        kw = encoder_preset(preset)
        kw["activation"] = activation
        if res is not None:
            kw["s2_res"] = res
        enc = SphericalEncoder(**kw).double()
        err = equivariance_error(enc, args, ("point", "scalar", "point"), "sph", trials=trials)["output"]
        rows.append({"preset": preset, "activation": activation, "s2_res": res, "rel_error": err})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", nargs="+", default=["paper", "cpu-small"], choices=sorted(PRESET_N_POINTS))
    p.add_argument("--batches", nargs="+", type=int, default=[1, 32])
    p.add_argument("--queries", type=int, default=1, help="query nodes per sample (1 arm: 1, 2 arms: 2)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--backward", action="store_true", help="time forward + backward instead of forward only")
    p.add_argument("--tune-malloc", action="store_true",
                   help="run the cases with " + " ".join(f"{k}={v}" for k, v in MALLOC_ENV.items()))
    p.add_argument("--equivariance", action="store_true", help="measure float64 equivariance errors instead of timing")
    p.add_argument("--grids", nargs="+", default=["8x16", "10x20", "12x24", "16x16"],
                   help="S2 grids for --equivariance, BETAxALPHA")
    p.add_argument("--json", help="write the results to this file")
    p.add_argument("--case", help=argparse.SUPPRESS)  # internal: run one case and print its JSON
    a = p.parse_args(argv)

    if a.case:
        preset, batch = a.case.split(":")
        print(json.dumps(run_case(preset, int(batch), a.queries, a.threads, a.repeats, a.backward)))
        return 0

    results = []
    if a.equivariance:
        import torch

        torch.set_num_threads(a.threads)
        grids = [tuple(int(v) for v in g.split("x")) for g in a.grids]
        for preset in a.presets:
            for row in equivariance(preset, grids, trials=2):
                results.append(row)
                print(f"{row['preset']:10s} {row['activation']:10s} grid {str(row['s2_res']):10s} "
                      f"rel. error {row['rel_error']:.2e}")
    else:
        env = dict(os.environ, **(MALLOC_ENV if a.tune_malloc else {}))
        print(f"{'preset':10s} {'mode':17s} {'batch':>5s} {'best ms':>9s} {'median':>9s} {'cpu ms':>9s} {'params':>9s} "
              f"{'peak MB':>8s} {'load':>5s}")
        for preset in a.presets:
            for batch in a.batches:
                cmd = [sys.executable, __file__, "--case", f"{preset}:{batch}", "--queries", str(a.queries),
                       "--threads", str(a.threads),
                       "--repeats", str(a.repeats)] + (["--backward"] if a.backward else [])
                out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
                r = json.loads(out.strip().splitlines()[-1])
                results.append(r)
                print(f"{preset:10s} {r['mode']:17s} {batch:5d} {r['best_ms']:9.1f} {r['median_ms']:9.1f} "
                      f"{r['cpu_ms_of_best']:9.1f} {r['params']:9d} {r['peak_mem_mb']:8.0f} {r['load_avg_1min']:5.2f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
