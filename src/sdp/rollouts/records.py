"""A policy's success rates as records: one dict per task and tilt level, from seeded rollouts.

:func:`evaluate_policy` runs a policy through a runner (default :func:`~sdp.rollouts.runner.run_episodes`) with torch's
global generator seeded, so the same policy, seeds and settings give the same episodes in any process;
:func:`records_from_result` turns any runner's result into the records that evaluation files, tables and plots use::

    {"task": "lift", "tilt_deg": 15.0, "episodes": 50, "successes": 31, "success_rate": 0.62, "seed": 100000,
     "per_episode": [{"seed": ..., "success": ..., "steps": ..., "tilt_deg": ...}, ...], "wall_s": ...}
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .runner import run_episodes

__all__ = ["evaluate_policy", "records_from_result"]


def _rate_from(value: Any) -> tuple[float, int | None, int | None]:
    """``(success_rate, successes, episodes)`` from a float, a list of per-episode successes or a dict."""
    if isinstance(value, dict):
        if "successes" in value and isinstance(value["successes"], (list, tuple)):
            return _rate_from(list(value["successes"]))
        rate = value.get("success_rate")
        if rate is None:
            raise ValueError(f"runner result {value!r} has neither 'success_rate' nor a 'successes' list")
        n = value.get("episodes", value.get("n_episodes"))
        k = value.get("successes", value.get("n_success"))
        return float(rate), None if k is None else int(k), None if n is None else int(n)
    if isinstance(value, (list, tuple)):
        flags = [bool(v) for v in value]
        return (sum(flags) / len(flags) if flags else 0.0), sum(flags), len(flags)
    return float(value), None, None


def records_from_result(result: Any, task: str, tilts: Sequence[float], episodes: int,
                        seed: int) -> list[dict[str, Any]]:
    """Normalise a runner's result into one record per tilt level (in the order of ``tilts``).

    Accepted results: a list of dicts with ``tilt_deg`` (or ``tilt``) and ``success_rate`` or a ``successes`` list;
    a dict ``{tilt: rate | [successes] | {...}}``; or a dict with a ``"results"``/``"records"`` list of the former kind
    (the benchmark runner's form), whose ``"episodes"`` list (per-episode seed, success, steps, sampled tilt) is kept
    in each record as ``per_episode``. Extra scalar fields of a record (mean episode length, wall time, ...) are kept.
    """
    per_episode = []
    if isinstance(result, dict) and isinstance(result.get("results", result.get("records")), list):
        per_episode = [e for e in result.get("episodes", []) if isinstance(e, dict)]
        result = result.get("results", result.get("records"))
    by_tilt: dict[float, tuple[Any, dict]] = {}
    if isinstance(result, list):
        for r in result:
            if not isinstance(r, dict) or not ("tilt_deg" in r or "tilt" in r):
                raise ValueError(f"runner record {r!r} has no 'tilt_deg'")
            by_tilt[float(r.get("tilt_deg", r.get("tilt")))] = (r, r)
    elif isinstance(result, dict):
        for k, v in result.items():
            by_tilt[float(k)] = (v, v if isinstance(v, dict) else {})
    else:
        raise TypeError(f"unexpected runner result of type {type(result).__name__}: {result!r}")
    records = []
    for tilt in tilts:
        if float(tilt) not in by_tilt:
            raise ValueError(f"runner result has no entry for tilt {tilt}; it has {sorted(by_tilt)}")
        value, extra = by_tilt[float(tilt)]
        rate, k, n = _rate_from(value)
        n = episodes if n is None else n
        rec = {k2: v2 for k2, v2 in extra.items() if isinstance(v2, (int, float, str, bool)) and k2 != "tilt"}
        rec.update(task=task, tilt_deg=float(tilt), episodes=int(n), success_rate=float(rate), seed=int(seed))
        rec["successes"] = int(round(rate * n)) if k is None else int(k)
        eps = [e for e in per_episode if float(e.get("tilt_level_deg", e.get("tilt_deg", -1))) == float(tilt)]
        if eps:
            rec["per_episode"] = eps
        records.append(rec)
    return records


def evaluate_policy(policy, task: str, tilts: Sequence[float], episodes: int, seed: int, video: int = 0,
                  video_dir: str | Path | None = None, runner: Callable | None = None,
                  **runner_kwargs: Any) -> list[dict[str, Any]]:
    """Run ``policy`` (anything with ``reset()`` and ``predict_action(obs)``) on ``task`` at each tilt level.

    Args:
        tilts: tilt levels ``T`` in degrees (tables tilted uniformly within ``[-T, T]``).
        episodes: episodes per tilt level; seed: seed of episode 0 (episode ``e`` uses ``seed + e``).
        video: episodes per tilt level to record; video_dir: where to put them.
        runner: the runner to call (default :func:`~sdp.rollouts.runner.run_episodes`); runner_kwargs: passed to it.
    Returns one record per tilt level (see the module docstring), with ``wall_s`` the time of the whole call.

    Torch's global generator (the policy's sampling noise) is seeded with ``seed`` for the call and restored after it,
    so the same policy, seeds and settings give the same per-episode results in any process, at any point of it.
    """
    runner = runner or run_episodes
    if video:
        runner_kwargs = {**runner_kwargs, "video": int(video), "video_dir": str(video_dir) if video_dir else None}
    import torch

    t0 = time.perf_counter()
    was_training = getattr(policy, "training", False)
    if hasattr(policy, "eval"):
        policy.eval()
    # the policy's sampling noise comes from torch's global generator: seed it from `seed` (and restore the caller's
    # state afterwards), so an evaluation gives the same episodes whatever ran before it in the process
    devices = list(range(torch.cuda.device_count())) if torch.cuda.is_available() else []
    try:
        with torch.random.fork_rng(devices=devices):
            torch.manual_seed(seed)
            result = runner(policy, task=task, tilts=list(tilts), episodes=episodes, seed=seed, **runner_kwargs)
    finally:
        if was_training:
            policy.train()
    wall = time.perf_counter() - t0
    records = records_from_result(result, task, tilts, episodes, seed)
    for r in records:
        r.setdefault("wall_s", round(wall, 2))
    return records
