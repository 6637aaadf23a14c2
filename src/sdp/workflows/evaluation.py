"""Evaluate trained policies in the tilted-table benchmark: success rate per task and tilt level, JSON records, a plot.

``evaluate_run(run_dir, task, tilts, episodes, seed)`` loads ``RUN_DIR/policy`` with :func:`sdp.policies.load_policy`,
runs it on the benchmark (:func:`sdp.rollouts.records.evaluate_policy`) and writes one JSON record per task and tilt
level to ``RUN_DIR/eval/{task}_tilt{deg}.json``::

    {"task": "lift", "tilt_deg": 15.0, "episodes": 50, "successes": 31, "success_rate": 0.62, "seed": 0,
     "policy": "sdp", "run": "runs/lift", "checkpoint_step": 5000, "time": "2025-...", ...}

``evaluate_runs`` does that for several runs and draws success rate against tilt, one line per run
(``RUN_DIR/eval/{task}_success_vs_tilt.png``). Episode ``e`` of every tilt level starts from seed ``seed + e``, so
different policies meet the same scenes; the default ``seed`` (:data:`sdp.rollouts.runner.EVAL_SEED`) keeps them away
from the seeds demonstrations are collected with.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sdp._atomic import atomic_write_bytes
from sdp._provenance import source_commit
from sdp.envs.success import DEFAULT_RULE, SuccessRule
from sdp.rollouts.records import evaluate_policy
from sdp.rollouts.runner import EVAL_SEED
from sdp.stats import format_rate

from .results import chance_upper_bounds, plot_success_vs_tilt, policy_record, write_record

__all__ = ["evaluate_run", "evaluate_runs", "plot_success_vs_tilt",
           "format_table", "record_path", "records_path", "inference_tag", "chance_levels"]

log = logging.getLogger(__name__)


def inference_tag(inference: dict[str, Any] | None) -> str:
    """File-name suffix of an evaluation with changed inference settings: ``""`` or ``"_sampler-ddpm_..."``."""
    return "".join(f"_{k}-{v}" for k, v in sorted((inference or {}).items()))


def record_path(run_dir: str | Path, task: str, tilt_deg: float, tag: str = "") -> Path:
    """``RUN_DIR/eval/{task}_tilt{deg}{tag}.json`` (``tag``: :func:`inference_tag`)."""
    return Path(run_dir) / "eval" / f"{task}_tilt{float(tilt_deg):g}{tag}.json"


def records_path(run_dir: str | Path, task: str, tag: str = "") -> Path:
    """``RUN_DIR/eval/records_{task}{tag}.json``: the run's records file (:mod:`sdp.workflows.results`)."""
    return Path(run_dir) / "eval" / f"records_{task}{tag}.json"


def _checkpoint_step(run_dir: Path) -> int | None:
    info = run_dir / "checkpoints" / "last.json"
    try:
        return int(json.loads(info.read_text())["step"])
    except (OSError, ValueError, KeyError):
        return None


def evaluate_run(run_dir: str | Path, task: str, tilts: Sequence[float] = (0.0, 15.0, 30.0), episodes: int = 50,
                 seed: int = EVAL_SEED, video: int = 0, device: str = "cpu", runner: Callable | None = None,
                 policy_subdir: str = "policy", inference: dict[str, Any] | None = None,
                 rule: SuccessRule = DEFAULT_RULE, records_file: str | Path | None = None, label: str | None = None,
                 **runner_kwargs: Any) -> list[dict[str, Any]]:
    """Load ``RUN_DIR/policy``, evaluate it, write the records into ``RUN_DIR/eval/`` and return them.

    ``inference``: sampling settings to change first (:meth:`sdp.policies.base.Policy.set_inference`, e.g.
    ``{"sampler": "ddpm", "num_inference_steps": "100"}``); the records then carry them and their file names a tag,
    so the default evaluation's records are kept. ``rule``: the success rule (default: held 10 control steps,
    supported).
    The run's records file (per episode, with the run's facts; :mod:`sdp.workflows.results`) goes to
    :func:`records_path` and, if given, to ``records_file`` too (e.g. under ``results/``); ``label`` names its row."""
    from sdp.policies import load_policy

    run_dir = Path(run_dir)
    policy_dir = run_dir / policy_subdir
    if not (policy_dir / "config.json").is_file():
        raise FileNotFoundError(f"{policy_dir} holds no saved policy: train first (sdp train --out {run_dir})")
    policy = load_policy(policy_dir, map_location=device)
    if inference:
        policy.set_inference(inference)
    commit = source_commit()  # the code this evaluation runs, before it runs
    if runner is None:  # the benchmark's runner: its environments apply the rule
        runner_kwargs["env_kwargs"] = {**(runner_kwargs.get("env_kwargs") or {}), "success_rule": rule}
    records = evaluate_policy(policy, task, tilts, episodes, seed, video=video,
                             video_dir=run_dir / "eval" / "videos", runner=runner, **runner_kwargs)
    stamp = time.strftime("%Y-%m-%dT%H:%M:%S")
    if all(r.get("per_episode") for r in records):
        n_params = sum(p.numel() for p in policy.parameters()) if hasattr(policy, "parameters") else None
        full = policy_record(run_dir, task, records, label=label, rule=rule, inference=inference, parameters=n_params,
                             commit=commit, policy_subdir=policy_subdir)
        for path in [records_path(run_dir, task, inference_tag(inference))] + ([records_file] if records_file else []):
            write_record(path, full)
    for r in records:
        r.update(policy=policy.name, run=str(run_dir), checkpoint_step=_checkpoint_step(run_dir), time=stamp,
                 rule=rule.name)
        if inference:
            r["inference"] = {k: getattr(policy.config, k) for k in sorted(inference)}
        atomic_write_bytes(record_path(run_dir, task, r["tilt_deg"], inference_tag(inference)),
                           json.dumps(r, indent=2).encode())
    return records


def _labels(run_dirs: Sequence[Path], names: Sequence[str]) -> list[str]:
    labels = [f"{n} ({d.name})" for d, n in zip(run_dirs, names)]
    if len(set(labels)) < len(labels):
        labels = [f"{n} ({d})" for d, n in zip(run_dirs, names)]
    return labels


def evaluate_runs(run_dirs: Sequence[str | Path], task: str, tilts: Sequence[float] = (0.0, 15.0, 30.0),
                  episodes: int = 50, seed: int = EVAL_SEED, video: int = 0, device: str = "cpu",
                  runner: Callable | None = None, plot_path: str | Path | None = None, policy_subdir: str = "policy",
                  inference: dict[str, Any] | None = None, rule: SuccessRule = DEFAULT_RULE,
                  records_files: Sequence[str | Path] | None = None, label: str | None = None,
                  **runner_kwargs: Any) -> tuple[dict[str, list[dict[str, Any]]], list[Path]]:
    """Evaluate every run on the same seeds; returns ``({label: records}, [plot paths])``.

    ``records_files``: one extra path per run for its records file (see :func:`evaluate_run`).

    The plot (one line per run) goes to each ``RUN_DIR/eval/{task}_success_vs_tilt.png`` and to ``plot_path`` if given.
    """
    dirs = [Path(d) for d in run_dirs]
    files = list(records_files) if records_files else [None] * len(dirs)
    if len(files) != len(dirs):
        raise ValueError(f"records_files: {len(files)} paths for {len(dirs)} runs")
    per_run = [evaluate_run(d, task, tilts, episodes, seed, video=video, device=device, runner=runner,
                            policy_subdir=policy_subdir, inference=inference, rule=rule, records_file=f, label=label,
                            **runner_kwargs) for d, f in zip(dirs, files)]
    results = dict(zip(_labels(dirs, [r[0]["policy"] for r in per_run]), per_run))
    tag = inference_tag(inference)
    targets = [d / "eval" / f"{task}_success_vs_tilt{tag}.png" for d in dirs] + ([Path(plot_path)] if plot_path else [])
    title = f"{task}: {episodes} episodes per tilt level" + (f" ({tag[1:].replace('_', ' ')})" if tag else "")
    return results, [plot_success_vs_tilt(results, p, title=title) for p in targets]


def _cell(r: dict[str, Any]) -> str:
    """``"77% [59-88]"``: the rate and its 95 % Wilson interval (the rate alone when the counts are unknown)."""
    if "successes" in r and r.get("episodes"):
        return format_rate(int(r["successes"]), int(r["episodes"]))
    return f"{100 * r['success_rate']:.0f}%"


def format_table(results: dict[str, list[dict[str, Any]]], chance: dict[str, dict[float, float]] | None = None,
                 rule: SuccessRule | None = None) -> str:
    """Plain-text table: one row per label and task, one column per tilt level: success rate and its 95 % Wilson
    interval in percent; ``chance`` (``{task: {tilt: upper bound}}``, e.g. :func:`chance_levels`) adds a row per task
    with the chance level's upper bound where it is known; ``rule`` adds a last line naming the success rule."""
    tilts = sorted({r["tilt_deg"] for recs in results.values() for r in recs})
    tasks = sorted({r["task"] for recs in results.values() for r in recs})
    width = max([len("policy (run)"), len("chance (scripted controls)")] + [len(k) for k in results])
    head = f"{'policy (run)':<{width}}  {'task':<10}" + "".join(f"  {'tilt ' + format(t, 'g'):>13}" for t in tilts)
    lines = [head, "-" * len(head)]
    for label, recs in results.items():
        for task in tasks:
            by = {r["tilt_deg"]: r for r in recs if r["task"] == task}
            cells = "".join(f"  {_cell(by[t]) if t in by else '-':>13}" for t in tilts)
            lines.append(f"{label:<{width}}  {task:<10}{cells}")
    for task in tasks:
        known = (chance or {}).get(task, {})
        if task in (chance or {}) and not known:
            lines.append(f"{'chance (scripted controls)':<{width}}  {task:<10}  not measured "
                         f"(sdp results chance --task {task})")
        if known:
            cells = "".join(f"  {f'<= {100 * known[t]:.0f}%' if t in known else '-':>13}" for t in tilts)
            lines.append(f"{'chance (scripted controls)':<{width}}  {task:<10}{cells}")
    if rule is not None:
        lines.append(f"rule: {rule.describe()}")
    return "\n".join(lines)


def chance_levels(task: str) -> dict[float, float]:
    """The task's chance level per tilt level: the highest upper end of the 95 % interval over the scripted controls
    measured in the chance records (:func:`sdp.workflows.results.chance_upper_bounds`), ``{}`` if it has none."""
    return chance_upper_bounds(task)
