"""Memory and start-up time of data-parallel training-like processes: the in-memory loader against the data cache.

    python benchmarks/bench_data_cache.py --out /tmp/cache_bench --demos 1000 --frames 100 --processes 2

Writes a synthetic file (``--demos`` demos of ``--frames`` frames, 1024 points, with the project's ``DemoWriter``)
unless ``--data`` names one, times the SHA-256 of it (without and with the remembered digest), then for each mode
(``off``: today's in-memory loader; ``cold``: the cache built while the processes start, one builds and the others
wait; ``warm``: the cache present) starts ``--processes`` processes at once. Each builds ``DemoDataset(FILE,
cache=...)``, draws one batch of 32 (time to the first batch), then a full pass over all windows in random order in
batches of 32, and once all processes are there reports its resident memory: RSS and PSS (``/proc/self/smaps_rollup``,
which splits shared pages between the processes that map them), and the peak anonymous memory while the dataset was
built. Results go to ``--out/results.json``; a table is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path


def _write(path: Path, n_demos: int, T: int, n_points: int = 1024) -> None:
    import numpy as np

    from sdp.data.demos import DemoWriter

    rng = np.random.default_rng(0)
    w = DemoWriter(path, {"env_name": "synthetic", "task": "synthetic"}, overwrite=True)
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))  # gripper upright, (x, y, z, w)
    for d in range(n_demos):
        pos = np.c_[np.linspace(0, 0.2, T), np.full(T, 0.001 * d), np.full(T, 0.3)]
        pc = np.empty((T, n_points, 6), np.float32)
        pc[..., :3] = rng.uniform(-0.5, 0.5, (T, n_points, 3))
        pc[..., 3:] = rng.uniform(0, 1, (T, n_points, 3))
        acts = np.c_[pos + 0.005, np.tile([np.pi, 0, 0], (T, 1)), np.where(np.arange(T) < T // 2, -1.0, 1.0)]
        w.add({"point_cloud": pc, "robot0_eef_pos": pos, "robot0_eef_quat": quat,
               "robot0_gripper_qpos": np.tile([0.02, -0.02], (T, 1))}, acts)
    w.finish()


def _status(key: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key):
                return int(line.split()[1]) * 1024
    return 0


def _rollup() -> dict[str, int]:
    with open("/proc/self/smaps_rollup") as f:
        return {p[0][:-1]: int(p[1]) * 1024 for p in (line.split() for line in f)
                if p[0] in ("Rss:", "Pss:", "Pss_Anon:", "Pss_File:")}


def _child(path: str, cache: str, group: Path, rank: int, n: int) -> None:
    """One training-like process (see the module docstring)."""
    import numpy as np
    import torch

    from sdp.data.dataset import DemoDataset

    torch.set_num_threads(1)
    peak, stop = [0], threading.Event()

    def sample() -> None:
        while not stop.is_set():
            peak[0] = max(peak[0], _status("RssAnon:"))
            time.sleep(0.02)

    threading.Thread(target=sample, daemon=True).start()
    t0 = time.perf_counter()
    ds = DemoDataset(path, n_obs_steps=2, horizon=16, n_action_steps=8, cache=cache)
    ds.get_batch(np.arange(32))
    first = time.perf_counter() - t0
    stop.set()
    peak_anon = max(peak[0], _status("RssAnon:"))
    perm = np.random.default_rng(rank).permutation(len(ds))
    t1 = time.perf_counter()
    n_batches = 0
    for i in range(0, len(perm) - 31, 32):
        ds.get_batch(perm[i: i + 32])
        n_batches += 1
    per_batch = (time.perf_counter() - t1) / n_batches
    (group / f"ready{rank}").write_text("")
    while len(list(group.glob("ready*"))) < n:
        time.sleep(0.05)
    time.sleep(0.5)
    rec = {"rank": rank, "first_batch_s": first, "ms_per_batch": 1e3 * per_batch, "batches": n_batches,
           "peak_anon_while_building": peak_anon, "RssAnon": _status("RssAnon:"), "RssFile": _status("RssFile:"),
           **_rollup(), "dataset": ds.describe()}
    (group / f"result{rank}.json").write_text(json.dumps(rec))
    while len(list(group.glob("result*.json"))) < n:  # stay alive until every process has measured
        time.sleep(0.05)


def _hash_times(path: Path, folder: Path) -> dict[str, float]:
    from sdp.data.cache import file_digest

    shutil.rmtree(folder, ignore_errors=True)
    t = time.perf_counter()
    file_digest(path, folder)
    cold = time.perf_counter() - t
    t = time.perf_counter()
    file_digest(path, folder)
    return {"sha256_s": cold, "remembered_ms": 1e3 * (time.perf_counter() - t)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--data", type=Path, help="an existing file instead of the synthetic one")
    ap.add_argument("--demos", type=int, default=1000)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--modes", default="off,cold,warm")
    ap.add_argument("--child", nargs=5, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        path, cache, group, rank, n = args.child
        _child(path, cache, Path(group), int(rank), int(n))
        return
    args.out.mkdir(parents=True, exist_ok=True)
    data = args.data
    if data is None:
        data = args.out / f"synthetic_{args.demos}x{args.frames}.hdf5"
        if not data.exists():
            t = time.perf_counter()
            _write(data, args.demos, args.frames)
            print(f"wrote {data} ({data.stat().st_size / 1e9:.2f} GB) in {time.perf_counter() - t:.1f} s")
    results = {"file": str(data), "bytes": data.stat().st_size, "hash": _hash_times(data, args.out / "hash_only")}
    h = results["hash"]
    print(f"SHA-256 of the file: {h['sha256_s']:.2f} s; remembered: {h['remembered_ms']:.2f} ms")
    cache_dir = args.out / "cache"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    for mode in args.modes.split(","):
        group = args.out / f"group_{mode}"
        shutil.rmtree(group, ignore_errors=True)
        group.mkdir()
        if mode == "cold":
            shutil.rmtree(cache_dir, ignore_errors=True)
        cache = "off" if mode == "off" else str(cache_dir)
        procs = [subprocess.Popen([sys.executable, __file__, "--out", str(args.out), "--child", str(data), cache,
                                   str(group), str(r), str(args.processes)], env=env) for r in range(args.processes)]
        if any(p.wait() for p in procs):
            raise SystemExit(f"a {mode} process failed")
        recs = [json.loads((group / f"result{r}.json").read_text()) for r in range(args.processes)]
        results[mode] = recs
        mib = 2.0**20
        print(f"== {mode}: {recs[0]['dataset']}")
        for r in recs:
            print(f"  rank {r['rank']}: first batch {r['first_batch_s']:.2f} s; {r['ms_per_batch']:.3f} ms per batch "
                  f"of 32; RSS {r['Rss'] / mib:.0f} MiB (anonymous {r['RssAnon'] / mib:.0f}, file "
                  f"{r['RssFile'] / mib:.0f}), PSS {r['Pss'] / mib:.0f} MiB; peak anonymous while building "
                  f"{r['peak_anon_while_building'] / mib:.0f} MiB")
        print(f"  all processes: PSS {sum(r['Pss'] for r in recs) / mib:.0f} MiB, RSS "
              f"{sum(r['Rss'] for r in recs) / mib:.0f} MiB")
    (args.out / "results.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
