"""Diagnostics that separate an under-trained policy from a wrong pipeline.

Three checks, each on the seeds a demonstration file was collected with (``sdp collect`` stores every demo's episode
seed; the seed fixes the object placement in the table frame at any tilt level, docs/benchmark.md):

- :func:`oracle_check`: :class:`DemoOracle` returns, at every step of a demo's episode, the demonstration's own chunk,
  turned into the policy's layout and back (:meth:`~sdp.policies.base.Policy.roundtrip_actions`: gripper-relative
  frame, normaliser, feature layout, rotation projection, gripper execution) and executed through
  ``select_action``'s queues and ``n_action_steps`` (the runner's ``step_api``), at the file's own tilt level. It must
  succeed as often as the expert did (every stored demo succeeded); if it does not, the execution path is wrong,
  whatever the network does.
- :func:`replay_check`: the trained policy itself on the training demos' seeds at tilt 0 and (same placements in the
  table frame) at tilt 30: can it replay what it was trained on, and does a tilt change that (for an equivariant
  policy it must not, within sampling noise)?
- the offline metrics of the run's validation split (``RUN_DIR/offline_metrics.json``, :mod:`sdp.training.offline`).

:func:`diagnose_run` runs all three for a finished run (``sdp diagnose --run RUN_DIR``) and writes
``RUN_DIR/diagnose.json``.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sdp._atomic import atomic_write_bytes
from sdp.policies.base import Policy
from sdp.stats import format_rate

__all__ = ["DemoOracle", "training_demos", "oracle_check", "replay_check", "diagnose_run", "format_report"]

log = logging.getLogger(__name__)


class DemoOracle(Policy):
    """A policy that plays back demonstrations through another policy's action path.

    Args:
        policy: the (trained) policy whose ``config`` and ``roundtrip_actions`` are used; the oracle's own
            ``select_action`` is every policy's (:meth:`sdp.policies.base.Policy.select_action`: queues,
            ``n_action_steps``).
        actions: ``{episode seed: world-frame actions (T, A, 13)}`` of the demonstrations.

    At control step ``t`` of the episode started with seed ``s`` (read from the environments the runner attaches),
    :meth:`predict_action` returns the demo's actions ``t - (To - 1) .. t - (To - 1) + H - 1`` (clamped to the demo, as
    the dataset's windows pad), so that index ``To - 1`` is the action the demo issued at step ``t``.
    """

    name = "oracle"

    def __init__(self, policy: Policy, actions: dict[int, np.ndarray]):
        super().__init__(policy.config)
        self.policy = policy
        self.actions = {int(k): np.asarray(v, dtype=np.float64) for k, v in actions.items()}
        self._envs: list = []

    def attach_envs(self, envs) -> None:
        self._envs = list(envs)

    def _chunks(self) -> np.ndarray:
        c = self.config
        out = []
        for env in self._envs:
            seed = env.episode["seed"]
            if seed not in self.actions:
                raise KeyError(f"DemoOracle: no demonstration for episode seed {seed}")
            a = self.actions[seed]
            idx = np.clip(np.arange(c.horizon) + env.steps - (c.n_obs_steps - 1), 0, len(a) - 1)
            out.append(a[idx])
        return np.stack(out)  # (B, H, A, 13)

    @torch.no_grad()
    def predict_action(self, obs: dict[str, torch.Tensor], initial_noise=None,
                       generator=None) -> dict[str, torch.Tensor]:
        if not self._envs:
            raise RuntimeError("DemoOracle needs the runner's environments (attach_envs) before predict_action")
        ref = obs["ee_pos"]
        chunk = torch.as_tensor(self._chunks(), dtype=ref.dtype, device=ref.device)
        if chunk.shape[0] != ref.shape[0]:
            raise ValueError(f"DemoOracle: {ref.shape[0]} observations for {chunk.shape[0]} environments")
        return {"action": self.policy.roundtrip_actions(obs, chunk)}


def training_demos(data: str | Path, val_demos: int = 0, max_demos: int | None = None) -> list[tuple[int, Any]]:
    """``[(seed, Episode), ...]`` of the demos a run trained on (the first ones; the last ``val_demos`` held out)."""
    from sdp.data.demos import demo_seeds
    from sdp.data.episodes import load_episodes

    seeds = demo_seeds(data)
    episodes = load_episodes(data, with_point_cloud=False, max_demos=max_demos)
    if val_demos:
        episodes = episodes[: len(episodes) - val_demos]
    out = []
    for e in episodes:
        seed = seeds.get(e.name.rsplit("/", 1)[-1])
        if seed is None:
            raise ValueError(f"{e.name} has no 'seed' attribute: the replay and oracle checks need demos written by "
                             f"sdp collect")
        out.append((seed, e))
    return out


def _task_and_tilt(data: str | Path) -> tuple[str, float]:
    from sdp.data.demos import read_env_args

    args = read_env_args(data)
    return args["task"], float(args.get("tilt_deg", args.get("env_kwargs", {}).get("tilt_deg", 0.0)))


def oracle_check(policy, data: str | Path, episodes: int | None = None, val_demos: int = 0,
                 progress: bool = False, max_demos: int | None = None) -> dict[str, Any]:
    """Success of :class:`DemoOracle` around ``policy`` on the demos of ``data`` (first ``episodes`` training demos),
    at the file's tilt level, through ``select_action``. Returns the runner's record plus ``task``, ``tilt_deg``."""
    from sdp.rollouts.runner import run_episodes

    task, tilt = _task_and_tilt(data)
    demos = training_demos(data, val_demos, max_demos)[:episodes]
    oracle = DemoOracle(policy, {s: e.action for s, e in demos})
    result = run_episodes(oracle, task, tilts=[tilt], episodes=len(demos), seeds=[s for s, _ in demos], step_api=True,
                      progress=progress)
    return {"check": "oracle", "task": task, **result["results"][0]}


def replay_check(policy, data: str | Path, tilts: Sequence[float] = (0.0, 30.0), episodes: int | None = None,
                 val_demos: int = 0, progress: bool = False, max_demos: int | None = None,
                 **runner_kwargs: Any) -> list[dict[str, Any]]:
    """Success of ``policy`` itself on the training demos' seeds (their placements) at each tilt level."""
    from sdp.rollouts.records import evaluate_policy

    task, _ = _task_and_tilt(data)
    seeds = [s for s, _ in training_demos(data, val_demos, max_demos)[:episodes]]
    records = evaluate_policy(policy, task, tilts, len(seeds), seeds[0], seeds=seeds, progress=progress,
                              **runner_kwargs)
    return [{"check": "replay", **r} for r in records]


def diagnose_run(run_dir: str | Path, data: str | Path | None = None, episodes: int | None = None,
                 tilts: Sequence[float] = (0.0, 30.0), policy_subdir: str = "policy", oracle: bool = True,
                 replay: bool = True, progress: bool = True) -> dict[str, Any]:
    """All three checks for a trained run; writes and returns ``RUN_DIR/diagnose.json``.

    ``data`` defaults to the run's first training file; ``episodes`` limits how many training demos are replayed."""
    from sdp.policies import load_policy
    from sdp.training.curves import load_curves

    run = Path(run_dir)
    cfg = json.loads((run / "train_config.json").read_text())
    data = Path(data or cfg["data"][0])
    own = str(data) == str(cfg["data"][0])  # the run's own file: its split (--max-demos, then --val-demos held out)
    val_demos = int(cfg.get("val_demos", 0)) if own else 0
    max_demos = cfg.get("max_demos") if own else None
    policy = load_policy(run / policy_subdir)
    report: dict[str, Any] = {"run": str(run), "data": str(data), "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
    offline, closed = load_curves(run)
    if offline:
        report["offline"] = {k: v for k, v in offline[-1].items() if k != "per_step"}
    if closed:
        report["during_training"] = closed[-len({r["tilt_deg"] for r in closed}):]
    if oracle:
        report["oracle"] = oracle_check(policy, data, episodes, val_demos, progress=progress, max_demos=max_demos)
    if replay:
        report["replay"] = replay_check(policy, data, tilts, episodes, val_demos, progress=progress,
                                        max_demos=max_demos)
    atomic_write_bytes(run / "diagnose.json", json.dumps(report, indent=2).encode())
    return report


def format_report(report: dict[str, Any]) -> str:
    """The report of :func:`diagnose_run` as text."""
    lines = [f"run {report['run']}  (data {report['data']})"]
    if "offline" in report:
        o = report["offline"]
        lines.append(f"offline, validation split at step {o['train_step']} ({o['windows']} windows): position "
                     f"{o['position_cm']:.2f} cm, rotation {o['rotation_deg']:.2f} deg, gripper agreement "
                     f"{100 * o['gripper_agreement']:.1f} %, loss {o.get('loss', float('nan')):.4f}")
    else:
        lines.append("offline: no validation split (train with --val-demos N)")
    if "oracle" in report:
        r = report["oracle"]
        lines.append(f"oracle (demo chunks through the policy's action path), tilt level {r['tilt_deg']:g}: "
                     f"{format_rate(r['successes'], r['episodes'])} of {r['episodes']} (the expert: 100 %)")
    for r in report.get("replay", []):
        lines.append(f"replay on the training seeds, tilt level {r['tilt_deg']:g}: "
                     f"{format_rate(r['successes'], r['episodes'])} of {r['episodes']}")
    return "\n".join(lines)
