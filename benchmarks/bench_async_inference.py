"""Synchronous against asynchronous inference through ``sdp serve``, on the benchmark in wall-clock time.

    python benchmarks/bench_async_inference.py --run runs/lift --task lift --episodes 30 --steps 8 48 \
        --modes sync async rtc-guided

For each DDIM step count (``--steps``: more steps, slower inference, the same weights) a server is started in its own
process (``sdp serve --set num_inference_steps=K``, one torch thread), its latency measured, and the same episodes
(seeds ``--seed`` + e, the tuning range by default) run once per client mode (``--modes``) through
:func:`sdp.workflows.realtime.realtime_episodes`:

- ``sync``: the robot waits for every chunk;
- ``async``: the next chunk is requested while the current one executes, chunks sampled independently;
- ``rtc-guided`` / ``rtc-replace``: asynchronous with real-time chunking (:mod:`sdp.policies.guidance`), the next
  chunk sampled consistently with the actions already committed (guidance through the denoiser's Jacobian, or
  inpainting of the clean estimate);
- ``sync-rtc-guided``: synchronous with the same guidance (consistency without the asynchrony).

The table gives success with its 95 % interval, the rate of policy actions per second of episode time against the
20 Hz controller, and the share of ticks spent holding while waiting. Results go to ``--out`` as JSON and Markdown.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

MODES = {  # client mode -> PolicyClient arguments
    "sync": {},
    "async": {"asynchronous": True},
    "rtc-guided": {"asynchronous": True, "guide": "guided"},
    "rtc-replace": {"asynchronous": True, "guide": "replace"},
    "sync-rtc-guided": {"guide": "guided"},
}


def start_server(run: str, steps: int) -> tuple[subprocess.Popen, int]:
    cmd = [sys.executable, "-m", "sdp", "serve", "--run", run, "--port", "0", "--threads", "1",
           "--set", f"num_inference_steps={steps}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    line = proc.stdout.readline()
    while line and not line.startswith("serving"):  # the server's log lines (stderr) may come first
        line = proc.stdout.readline()
    if not line.startswith("serving"):
        proc.kill()
        raise RuntimeError(f"sdp serve did not start: {line!r}")
    return proc, int(line.strip().rsplit(":", 1)[1])


def _write_records(args, rows: list[dict], commit: str) -> None:
    """The results records file of the rows so far (``--records``; kind ``realtime``, :mod:`sdp.workflows.results`)."""
    from sdp.workflows.results import realtime_record, write_record

    record_rows = [{"mode": r["mode"], "ddim_steps": r["ddim_steps"], "round_trip_ms": r["round_trip_ms"],
                    "same_noise": r["same_noise"], "episodes": r["per_episode"]} for r in rows]
    write_record(args.records, realtime_record(args.run, args.task, args.tilt, args.seed, record_rows, args.label,
                                               commit=commit))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True)
    ap.add_argument("--task", default="lift")
    ap.add_argument("--tilt", type=float, default=0.0)
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--steps", type=int, nargs="+", default=[8, 48], help="DDIM steps of the served policy")
    ap.add_argument("--threshold", type=int, help="asynchronous client's threshold (default: the client's)")
    ap.add_argument("--same-noise", action="store_true", help="every chunk of an episode from the same initial noise")
    ap.add_argument("--modes", nargs="+", default=["sync", "async", "rtc-guided"], choices=sorted(MODES),
                    help="client modes, each run on the same episodes")
    ap.add_argument("--seed", type=int, default=100_000, help="seed of episode 0 (default: the tuning seeds)")
    ap.add_argument("--out", default="async_inference")
    ap.add_argument("--records", help="also write a results records file here (results/...json: kind realtime)")
    ap.add_argument("--label", default="SDP", help="the policy's name in the records' table")
    args = ap.parse_args()

    from sdp._provenance import source_commit
    from sdp.client import PolicyClient
    from sdp.workflows.realtime import realtime_episodes

    commit = source_commit()  # of the code that runs the episodes, taken before they start
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for steps in args.steps:
        proc, port = start_server(args.run, steps)
        try:
            with PolicyClient(port=port, timeout_s=600) as probe:
                from sdp.serving.latency import synthetic_observation

                obs = synthetic_observation(probe.config)
                probe.predict_action(obs)
                infer = []
                for _ in range(5):
                    probe.predict_action(obs)
                    infer.append(probe.last_timing["round_trip_s"])
                latency_ms = 1e3 * sorted(infer)[len(infer) // 2]
            for mode in args.modes:
                t0 = time.perf_counter()
                with PolicyClient(port=port, timeout_s=600, threshold=args.threshold, **MODES[mode]) as client:
                    res = realtime_episodes(client, args.task, args.tilt, args.episodes, seed=args.seed,
                                            same_noise=args.same_noise)
                row = {"ddim_steps": steps, "mode": mode, "same_noise": args.same_noise, "round_trip_ms": latency_ms,
                       **{k: v for k, v in res.items() if k != "episodes"}, "wall_s": time.perf_counter() - t0,
                       "per_episode": res["episodes"]}
                rows.append(row)
                lo, hi = res["interval"]
                print(f"DDIM {steps:3d} ({latency_ms:6.0f} ms) {mode:15s}: {res['successes']}/{res['n']} "
                      f"[{100 * lo:.0f}-{100 * hi:.0f}], {res['policy_action_rate_hz']:.1f} actions/s, "
                      f"held {100 * res['held_fraction']:.0f} %", flush=True)
                (out / "results.json").write_text(json.dumps(rows, indent=2))
                if args.records:  # after every row, so that a stopped run keeps what it measured
                    _write_records(args, rows, commit)
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    lines = ["| DDIM steps | round trip (ms) | inference | success | policy actions / s | ticks held |",
             "|---:|---:|---|---|---:|---:|"]
    for r in rows:
        lo, hi = r["interval"]
        lines.append(f"| {r['ddim_steps']} | {r['round_trip_ms']:.0f} | {r['mode']} | {r['successes']}/{r['n']} = "
                     f"{100 * r['success_rate']:.0f} % [{100 * lo:.0f}-{100 * hi:.0f}] | "
                     f"{r['policy_action_rate_hz']:.1f} | {100 * r['held_fraction']:.0f} % |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    if args.records:
        print(f"records: {args.records}")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
