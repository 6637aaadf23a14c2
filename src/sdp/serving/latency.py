"""Latency of a served policy on this machine: round trip through :class:`PolicyClient` and a loopback server, the
server's own inference time, and local ``predict_action`` on the same policy and observation (``sdp serve --bench``).
"""

from __future__ import annotations

import math
import statistics
import threading
import time

from sdp_client.client import PolicyClient

from .server import Limits, PolicyServer, synthetic_observation

__all__ = ["synthetic_observation", "measure_latency", "format_latency"]


def _summary(values: list[float]) -> dict[str, float]:
    ordered = sorted(values)
    p90 = ordered[math.ceil(0.9 * len(ordered)) - 1]  # nearest rank: never below the median
    return {"median_ms": 1e3 * statistics.median(ordered), "p90_ms": 1e3 * p90}


def measure_latency(policy, requests: int = 20, batch: int = 1, warmup: int = 2) -> dict[str, dict[str, float]]:
    """Median and 90th percentile (ms) of: local ``predict_action`` (plain, and with a real-time-chunking guide of
    each method, :mod:`sdp.policies.guidance`), the server's inference, the client's round trip, and the round trip
    of an empty request (``ping``), over ``requests`` calls each after ``warmup`` calls."""
    import torch

    from sdp.policies.guidance import GUIDE_METHODS, PrefixGuide, prefix_weights

    obs = synthetic_observation(policy.config.to_dict(), batch)
    local_obs = {k: torch.from_numpy(v).to(policy.device) for k, v in obs.items()}
    policy.eval()
    with torch.no_grad():
        plan = policy.predict_action(local_obs)["action"]
    h = int(policy.config.horizon)
    weights = prefix_weights(h, min(h, int(policy.config.n_action_steps)), h, dtype=plan.dtype)
    guides = {"": None, **{f", guide={m}": PrefixGuide(plan, weights, m) for m in GUIDE_METHODS}}
    timings: dict[str, list[float]] = {}
    with torch.no_grad():
        for name, guide in guides.items():
            extra = {} if guide is None else {"guide": guide}
            local = timings.setdefault(f"local predict_action{name}", [])
            for i in range(warmup + requests):
                t0 = time.perf_counter()
                policy.predict_action(local_obs, **extra)
                if i >= warmup:
                    local.append(time.perf_counter() - t0)
    stop = threading.Event()
    with PolicyServer(policy, port=0, limits=Limits(max_batch=max(8, batch)), trace_batches=(batch,)) as server:
        thread = threading.Thread(target=server.serve, kwargs={"stop": stop}, daemon=True)
        thread.start()
        try:
            with PolicyClient(port=server.port, timeout_s=600) as client:
                pings, trips, infer = [], [], []
                for i in range(warmup + requests):
                    ping = client.ping()
                    client.predict_action(obs)
                    if i >= warmup:
                        pings.append(ping)
                        trips.append(client.last_timing["round_trip_s"])
                        infer.append(client.last_timing["infer_s"])
        finally:
            stop.set()
            thread.join()
    return {**{name: _summary(v) for name, v in timings.items()}, "server inference": _summary(infer),
            "round trip (predict)": _summary(trips), "round trip (ping)": _summary(pings)}


def format_latency(result: dict[str, dict[str, float]]) -> str:
    width = max(24, *(len(name) for name in result))
    lines = [f"{'':{width}} {'median ms':>10} {'p90 ms':>8}", "-" * (width + 20)]
    lines += [f"{name:{width}} {v['median_ms']:>10.2f} {v['p90_ms']:>8.2f}" for name, v in result.items()]
    return "\n".join(lines)
