"""Training-step memory and time of SDP with and without activation checkpointing, measured in the same run.

Each setting runs in a fresh process (so one's allocations do not hide the other's peak): SDP at ``--preset``, the
normaliser fitted on a synthetic batch, one forward pass without gradients (caches, lazily built buffers), then the
peak memory of the first forward and backward pass with gradients (growth of the process' resident set on a CPU, the
allocator's peak on CUDA: ``sdp.workflows.speed.peak_memory``): the activations kept for the backward pass and the
gradients, before any allocator cache could hide them. Then the median wall and CPU time of ``--repeats`` full steps
(forward, backward, AdamW) after one warm-up step. The table compares every setting with the first.

    python benchmarks/bench_train_memory.py [--preset cpu-small] [--batch 32] [--repeats 3] [--threads 1]
        [--device cpu]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

SETTINGS = {"off": False, "on": True}


def measure(preset: str, batch: int, repeats: int, threads: int, device: str, checkpointing: bool) -> dict:
    """One setting in this process: peak MB of the first forward and backward pass, median wall and CPU seconds per
    step."""
    import torch

    from sdp.policies import make_policy
    from sdp.workflows.speed import bench_optimizer, peak_memory, synthetic_batch

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    dev = torch.device(device)
    policy = make_policy("sdp", preset, activation_checkpointing=checkpointing).to(dev)
    policy.fit_normalizer(synthetic_batch(policy.config, 64, dev))
    data = synthetic_batch(policy.config, batch, dev, seed=1)
    policy.train()
    opt = bench_optimizer(policy)

    def step():
        opt.zero_grad(set_to_none=True)
        policy.compute_loss(data).backward()
        opt.step()
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    with torch.no_grad():
        policy.compute_loss(data)
    with peak_memory(dev) as mem:
        policy.compute_loss(data).backward()
    step()
    walls, cpus = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        step()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return {"peak_mb": mem.mb, "wall_s": statistics.median(walls), "cpu_s": statistics.median(cpus),
            "params": sum(p.numel() for p in policy.parameters())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="cpu-small")
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument("--one", choices=list(SETTINGS), help=argparse.SUPPRESS)  # a child process: one setting
    a = p.parse_args()
    if a.one:
        print(json.dumps(measure(a.preset, a.batch, a.repeats, a.threads, a.device, SETTINGS[a.one])))
        return
    rows = {}
    for name in SETTINGS:
        out = subprocess.run([sys.executable, __file__, "--one", name, "--preset", a.preset, "--batch", str(a.batch),
                              "--repeats", str(a.repeats), "--threads", str(a.threads), "--device", a.device],
                             capture_output=True, text=True, check=True)
        rows[name] = json.loads(out.stdout.strip().splitlines()[-1])
    base = rows["off"]
    print(f"SDP {a.preset}, training step at batch {a.batch}, {a.threads} thread(s), {a.device}, "
          f"{base['params'] / 1e6:.2f} M parameters")
    print(f"{'checkpointing':<14} {'peak MB':>9} {'x off':>6} {'wall s':>8} {'cpu s':>8} {'x off':>6}")
    for name, r in rows.items():
        print(f"{name:<14} {r['peak_mb']:9.1f} {r['peak_mb'] / base['peak_mb']:6.2f} {r['wall_s']:8.3f} "
              f"{r['cpu_s']:8.3f} {r['cpu_s'] / base['cpu_s']:6.2f}")


if __name__ == "__main__":
    main()
