"""Time the observation pipeline of every benchmark task, per control step, and print a table.

    python benchmarks/bench_obs.py [--steps 150] [--tasks lift bi-lift] [--n-points 1024] [--width 256 --height 192]

Per task, the scripted expert runs ``--steps`` control steps (restarting episodes as needed, tilt level 30) and every
step records: the render of the two cameras (colour + depth), back-projection + table removal + crop ("points"),
farthest point sampling ("fps"), the whole observation ("obs", wall clock; "obs cpu", CPU time of the process, which
a loaded machine inflates less), and the whole ``env.step`` ("step": physics, control and observation). Columns are
median and 90th percentile in milliseconds; "raw" is the median number of points before FPS.
The numbers depend on the machine and its load: report them with the machine and whether it was shared.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from sdp.experts import make_expert


def bench_task(task: str, steps: int, n_points: int, width: int, height: int, tilt: float) -> dict[str, np.ndarray]:
    from sdp.envs import make_env

    env = make_env(task, tilt, n_points, image_size=(width, height))
    rec: dict[str, list[float]] = {k: [] for k in ("render", "points", "fps", "obs", "obs cpu", "step", "raw")}
    try:
        seed = 0
        env.reset(seed=seed)
        expert = make_expert(env)
        for _ in range(steps):
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(expert.act())
            dt = time.perf_counter() - t0
            t = env.observer.timings
            for k in ("render", "points", "fps"):
                rec[k].append(t[k] * 1e3)
            rec["obs"].append(t["total"] * 1e3)
            rec["obs cpu"].append(t["cpu"] * 1e3)
            rec["step"].append(dt * 1e3)
            rec["raw"].append(env.observer.n_raw)
            if terminated or truncated:
                seed += 1
                env.reset(seed=seed)
                expert = make_expert(env)
    finally:
        env.close()
    return {k: np.asarray(v) for k, v in rec.items()}


def main() -> None:
    import sdp  # noqa: F401  - sets MUJOCO_GL=egl
    from sdp.envs import TASKS

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--tasks", nargs="*", default=list(TASKS))
    ap.add_argument("--n-points", type=int, default=1024)
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--height", type=int, default=192)
    ap.add_argument("--tilt", type=float, default=30.0)
    args = ap.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average {load:.2f} at start; "
          f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}; 2 cameras {args.width}x{args.height}, N = {args.n_points}")
    cols = ("render", "points", "fps", "obs", "obs cpu", "step")
    print(f"{'task':<12} " + " ".join(f"{c + ' ms':>14}" for c in cols) + f" {'raw':>6}")
    print(f"{'':<12} " + " ".join(f"{'med / p90':>14}" for _ in cols))
    allobs = []
    for task in args.tasks:
        r = bench_task(task, args.steps, args.n_points, args.width, args.height, args.tilt)
        allobs.append(r["obs"])
        cells = [f"{np.median(r[c]):6.2f} /{np.percentile(r[c], 90):6.2f}" for c in cols]
        print(f"{task:<12} " + " ".join(f"{c:>14}" for c in cells) + f" {int(np.median(r['raw'])):>6}", flush=True)
    obs = np.concatenate(allobs)
    print(f"all tasks: observation median {np.median(obs):.2f} ms, p90 {np.percentile(obs, 90):.2f} ms, "
          f"max {obs.max():.2f} ms; load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
