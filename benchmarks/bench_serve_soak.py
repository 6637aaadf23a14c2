"""The server's memory and latency under attack, for docs/deployment.md ("Limits").

    python benchmarks/bench_serve_soak.py [--run RUN_DIR] [--rounds 2] [--out serve_soak]

Two measurements, one table:

1. Traces: resident memory of this process after a ``cpu-small`` SDP policy meets ``--shapes`` new point counts, with
   its trace cache as it is in a library process (every new shape traced; the cache keeps 4) and frozen as
   ``sdp serve`` freezes it after its warm-up. The same observations, the same policy.
2. Soak: ``sdp serve`` (its own process, one thread, a token, 4 MiB messages) answers a good client alone and then
   while three hostile clients send every attack of :func:`sdp.serving.soak.hostile_requests` and a stream of new
   point counts below the policy's ``--rounds`` times each: the server's resident memory before and after, its peak,
   and the good client's round trip (median and 90th percentile) in both phases. Twice: as ``sdp serve`` runs by
   default (those point counts refused before any work) and with ``--fewer-points`` (each answered, eagerly).

Without ``--run`` the policy is an untrained ``cpu-small`` SDP with a normaliser fitted on random data (the cost of a
request does not depend on the weights). Writes ``--out``/serve_soak.json and prints the table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def _policy(run: str | None):
    import torch

    from sdp.policies import load_policy, make_policy

    if run:
        return load_policy(Path(run) / "policy").eval()
    torch.manual_seed(0)
    policy = make_policy("sdp", "cpu-small")
    c = policy.config
    b, h = 16, c.horizon
    rot = torch.linalg.qr(torch.randn(b, h, c.n_arms, 3, 3))[0]
    rot = rot * torch.linalg.det(rot)[..., None, None].sign()
    action = torch.cat([torch.randn(b, h, c.n_arms, 3) * 0.1, rot.transpose(-1, -2).flatten(-2),
                        torch.rand(b, h, c.n_arms, 1)], -1)
    policy.fit_normalizer({"point_cloud": torch.randn(b, c.n_obs_steps, c.n_points, 6),
                           "ee_pos": torch.randn(b, c.n_obs_steps, c.n_arms, 3) * 0.1,
                           "ee_rot": rot[:, :c.n_obs_steps], "gripper": torch.rand(b, c.n_obs_steps, c.n_arms, 1),
                           "action": action})
    return policy.eval()


def _rss_mib() -> float:
    import os

    from sdp.serving.soak import rss_mib

    return rss_mib(os.getpid())[0]


def trace_memory(run: str | None, shapes: int) -> dict[str, float]:
    """Resident MiB gained over ``shapes`` new point counts, traces unfrozen and frozen (a fresh policy each)."""
    import gc

    import torch

    from sdp.serving.server import synthetic_observation

    out = {}
    for frozen in (False, True):
        policy = _policy(run)
        config = policy.config.to_dict()
        with torch.no_grad():
            policy.predict_action({k: torch.from_numpy(v) for k, v in synthetic_observation(config).items()})
        if frozen:
            policy.freeze_traces()
        gc.collect()
        before = _rss_mib()
        n = policy.config.n_points
        for i in range(shapes):
            obs = synthetic_observation({**config, "n_points": n - 8 * (i + 1)}, seed=i)
            with torch.no_grad():
                policy.predict_action({k: torch.from_numpy(v) for k, v in obs.items()})
        gc.collect()
        out["frozen" if frozen else "unfrozen"] = _rss_mib() - before
        del policy
        gc.collect()
    return out


def soak_run(run: str | None, rounds: int, fewer_points: bool) -> dict:
    import torch

    from sdp.serving.server import synthetic_observation
    from sdp.serving.soak import hostile_requests, new_point_counts, soak

    policy = _policy(run)
    with tempfile.TemporaryDirectory() as tmp:
        if run is None:
            policy.save_pretrained(Path(tmp) / "policy")
            run = tmp
        token, mb, batch, points = "bench-token", 4, 8, 8192
        proc = subprocess.Popen([sys.executable, "-m", "sdp", "serve", "--run", run, "--port", "0", "--threads", "1",
                                 "--token", token, "--max-message-mb", str(mb), "--log-level", "ERROR",
                                 *(["--fewer-points"] if fewer_points else [])],
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            line = proc.stdout.readline()
            if not line.startswith("serving"):
                raise RuntimeError(f"sdp serve did not start: {line!r}")
            port = int(line.strip().rsplit(":", 1)[1])
            config = policy.config.to_dict()
            seeds = iter(range(10**6))

            def obs(b, n):
                return synthetic_observation({**config, "n_points": n}, b, seed=next(seeds))

            policy.set_inference({"jit_inference": False})

            def expected(o, noise):
                with torch.no_grad():
                    return policy.predict_action({k: torch.from_numpy(v) for k, v in o.items()},
                                                 initial_noise=torch.from_numpy(noise))["action"].numpy()

            n = policy.config.n_points
            attacks = hostile_requests(obs, token, batch, points, mb * 2**20, n)
            attacks += new_point_counts(obs, token, n, 12, served=fewer_points)
            noise = np.random.default_rng(0).standard_normal((1, policy.config.horizon, policy.config.n_arms, 13))
            r = soak(port, proc.pid, obs, expected, noise.astype(np.float32), attacks, token=token,
                     hostile_clients=3, rounds=rounds, good_requests=10, n_points=n, timeout_s=600)
        finally:
            proc.terminate()
            proc.wait(timeout=60)

    def ms(values, q):
        return 1e3 * (statistics.median(values) if q == 50 else sorted(values)[int(0.9 * (len(values) - 1))])

    refused = sum(1 for v in r.replies.values() for t in v if t != "ok")
    return {"rss_before_mib": r.rss_before_mib, "rss_after_mib": r.rss_after_mib, "peak_mib": r.peak_mib,
            "quiet_ms": [ms(r.quiet_round_trips_s, 50), ms(r.quiet_round_trips_s, 90)],
            "attacked_ms": [ms(r.attacked_round_trips_s, 50), ms(r.attacked_round_trips_s, 90)],
            "wrong_answers": r.wrong_answers, "hostile_requests": sum(len(v) for v in r.replies.values()),
            "refused": refused, "good_requests": len(r.quiet_round_trips_s) + len(r.attacked_round_trips_s)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", help="run folder with policy/ (default: an untrained cpu-small SDP)")
    ap.add_argument("--shapes", type=int, default=8, help="new point counts of the trace measurement")
    ap.add_argument("--rounds", type=int, default=2, help="times each hostile client sends every attack")
    ap.add_argument("--out", default="serve_soak")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    traces = trace_memory(args.run, args.shapes)
    soaks = {"default": soak_run(args.run, args.rounds, False), "--fewer-points": soak_run(args.run, args.rounds, True)}
    rows = [
        (f"resident memory gained over {args.shapes} new shapes, traces as in a library process (MiB)",
         f"{traces['unfrozen']:.0f}"),
        ("... with the trace cache frozen, as sdp serve runs (MiB)", f"{traces['frozen']:.0f}"),
    ]
    for name, s in soaks.items():
        rows += _soak_rows(name, s)
    width = max(len(a) for a, _ in rows)
    text = "\n".join(f"| {a:<{width}} | {b} |" for a, b in rows)
    print(f"| {'measure':<{width}} | value |\n|{'-' * (width + 2)}|-------|\n{text}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "serve_soak.json").write_text(json.dumps({"traces_mib": traces, "soak": soaks, "args": vars(args)},
                                                    indent=1))


def _soak_rows(name: str, s: dict) -> list[tuple[str, str]]:
    """The table rows of one soak run (server started with ``name``'s options)."""
    return [
        (f"{name} server: resident memory before the attack (MiB)", f"{s['rss_before_mib']:.0f}"),
        ("... after it (MiB)", f"{s['rss_after_mib']:.0f} ({s['rss_after_mib'] / s['rss_before_mib']:.2f}x)"),
        ("... peak over the server's life (MiB)", f"{s['peak_mib']:.0f} ({s['peak_mib'] / s['rss_before_mib']:.2f}x)"),
        ("good round trip alone, median / p90 (ms)", "{:.0f} / {:.0f}".format(*s["quiet_ms"])),
        ("good round trip under attack, median / p90 (ms)",
         "{:.0f} / {:.0f} ({:.2f}x median)".format(*s["attacked_ms"], s["attacked_ms"][0] / s["quiet_ms"][0])),
        ("hostile requests sent / refused", f"{s['hostile_requests']} / {s['refused']}"),
        ("good requests / wrong answers", f"{s['good_requests']} / {s['wrong_answers']}"),
    ]


if __name__ == "__main__":
    main()
