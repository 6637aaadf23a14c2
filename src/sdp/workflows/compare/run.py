"""``sdp compare``: train and evaluate several policies on the same demos and seeds; a Markdown table and a plot.

``compare(CompareConfig(...))`` runs, in ``out/``::

    1. collect  out/demos/{task}_tilt{T}.hdf5          one demo file per task, shared by every policy
    2. plan     out/plan.json                          training steps and episodes that fit --budget (see plan_budget)
    3. train    out/runs/{task}/{label}/seed{s}/        sdp.training.train, the same loop, data, seed and steps for all
    4. eval     out/runs/.../eval/                     sdp.workflows.evaluation.evaluate_run: the same episode seeds
                                                       for all
    5. report   out/results.json, out/results.md, out/results.png

Policies are named by a variant (:data:`VARIANTS`: the baselines and the paper's ablations) or written
``LABEL=NAME[,key=value...]``. Finished stages are reused when a comparison is re-run in the same folder (a run with a
saved policy and its ``train_config.json`` of the planned steps; evaluation records of the same episodes and seed).
The Markdown table follows the paper's tables: success rate (%) per task and tilt level, averaged over training seeds,
with an average over tasks; the best value of each column is bold.
"""


from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sdp._atomic import atomic_write_bytes
from sdp.envs.seeds import EVAL_SEEDS, TUNING_SEEDS, seed_range
from sdp.envs.success import DEFAULT_RULE

from .plan import CompareConfig, Plan, PolicySpec, plan_comparison
from .report import plot_results, report_markdown, results_table, steps_text

__all__ = ["CompareResult", "compare"]

log = logging.getLogger(__name__)


@dataclasses.dataclass
class CompareResult:
    """Records (one per label, task, tilt, seed), the report files, the plan and the wall time (seconds)."""

    records: list[dict[str, Any]]
    table: str
    markdown: Path
    plot: Path
    json: Path
    plan: Plan
    seconds: float



def _collect(config: CompareConfig, task: str, n_points: int, path: Path) -> None:
    """Collect ``config.demos`` expert demos of ``task`` at ``config.demo_tilt`` into ``path`` unless already there."""
    from sdp.rollouts.collect import ensure_demos

    ensure_demos(task, config.demos, config.demo_tilt, path, seed=0, workers=config.workers, n_points=n_points,
                 progress=config.progress)


def _train_and_evaluate(config: CompareConfig, spec: PolicySpec, task: str, seed: int, data: Path, plan: Plan,
                        run_dir: Path, train_fn: Callable, evaluate_fn: Callable) -> list[dict[str, Any]]:
    """One run: train (unless its saved policy already has its planned steps), evaluate (unless recorded), return
    records."""
    from sdp.training import TrainConfig

    steps = plan.steps_for(spec.label)
    saved = run_dir / "train_config.json"
    done = (run_dir / "policy" / "config.json").is_file() and saved.is_file() and \
        json.loads(saved.read_text()).get("steps") == steps and (run_dir / "train_seconds.json").is_file()
    if done:
        train_s = json.loads((run_dir / "train_seconds.json").read_text())["seconds"]
    else:
        tcfg = TrainConfig(data=[str(data)], out=str(run_dir), policy=spec.policy, preset=config.preset,
                           policy_overrides=dict(spec.overrides), steps=steps, batch_size=config.batch_size,
                           lr=config.lr, seed=seed, max_demos=config.demos, checkpoint_every=max(1, steps // 4),
                           log_every=max(1, min(20, steps // 10)), progress=config.progress,
                           resume=(run_dir / "checkpoints" / "last.pt").is_file())
        t0 = time.perf_counter()
        train_fn(tcfg)
        train_s = time.perf_counter() - t0
        atomic_write_bytes(run_dir / "train_seconds.json", json.dumps({"seconds": train_s}).encode())
    cache = run_dir / "eval" / f"compare_{task}.json"  # what this comparison asked for and got
    want = {"episodes": plan.episodes, "seed": config.eval_seed, "tilts": list(config.tilts),
            "rule": DEFAULT_RULE.name}
    saved_eval = json.loads(cache.read_text()) if cache.is_file() else {}
    if done and {k: saved_eval.get(k) for k in want} == want:
        records = saved_eval["records"]
    else:
        records = evaluate_fn(run_dir, task, config.tilts, plan.episodes, seed=config.eval_seed,
                              n_envs=min(config.n_envs, plan.episodes), workers=config.workers,
                              progress=config.progress)
        atomic_write_bytes(cache, json.dumps({**want, "records": records}, indent=2).encode())
    return [{**r, "label": spec.label, "policy": spec.policy, "train_seed": seed, "train_steps": steps,
             "train_s": round(train_s, 1)} for r in records]


def compare(config: CompareConfig, train_fn: Callable | None = None, evaluate_fn: Callable | None = None,
            collect_fn: Callable | None = None, plan: Plan | None = None) -> CompareResult:
    """Collect, plan, train, evaluate and report (see the module docstring).

    ``train_fn(TrainConfig)``, ``evaluate_fn(run_dir, task, tilts, episodes, seed=..., **kw) -> records`` and
    ``collect_fn(config, task, n_points, path)`` default to :func:`sdp.training.train`,
    :func:`sdp.workflows.evaluation.evaluate_run` and the benchmark's expert collection; ``plan`` skips the measuring
    (tests and fixed-size runs).
    """
    t_start = time.perf_counter()
    if seed_range(config.eval_seed) not in ("evaluation", "tuning"):
        raise ValueError(f"eval_seed {config.eval_seed} is in the {seed_range(config.eval_seed)} range: evaluate on "
                         f"the evaluation seeds ({EVAL_SEEDS.start} on) or, for a choice, the tuning seeds "
                         f"({TUNING_SEEDS.start} on)")
    if config.threads is not None:
        import torch

        torch.set_num_threads(config.threads)
    if train_fn is None:
        from sdp.training import train as train_fn
    if evaluate_fn is None:
        from sdp.workflows.evaluation import evaluate_run as evaluate_fn
    collect_fn = collect_fn or _collect
    from sdp.policies import policy_class

    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    specs = config.specs
    n_points = 0
    for s in specs:  # validates every spec's overrides before anything long starts
        cls = policy_class(s.policy)
        cfg = cls.config_class.preset(config.preset) if config.preset else cls.config_class()
        n_points = max(n_points, cfg.with_overrides(s.overrides).n_points)
    data = {}
    for task in config.tasks:
        data[task] = out / "demos" / f"{task}_tilt{config.demo_tilt:g}.hdf5"
        data[task].parent.mkdir(parents=True, exist_ok=True)
        collect_fn(config, task, n_points, data[task])
    costs: dict[str, dict[str, float]] = {}
    if plan is None:
        left = None if config.budget_minutes is None else 60 * config.budget_minutes - (time.perf_counter() - t_start)
        plan, costs = plan_comparison(config, data, left, out)
    log.info("plan: %s, %d episodes per setting (%s)", steps_text(config, plan), plan.episodes, "; ".join(plan.notes))
    records = []
    for task in config.tasks:
        for spec in specs:
            for seed in config.seeds:
                run_dir = out / "runs" / task / spec.label / f"seed{seed}"
                records += _train_and_evaluate(config, spec, task, seed, data[task], plan, run_dir, train_fn,
                                               evaluate_fn)
                atomic_write_bytes(out / "results.json", json.dumps(records, indent=2).encode())
    seconds = time.perf_counter() - t_start
    table = results_table(records, [s.label for s in specs], config.tasks, config.tilts, intervals=True)
    title = (f"{config.demos} demos at tilt <= {config.demo_tilt:g}, {steps_text(config, plan)}, "
             f"{plan.episodes} episodes per setting")
    plot = plot_results(records, out / "results.png", title=title)
    md = out / "results.md"
    atomic_write_bytes(md, report_markdown(config, records, plan, costs, seconds, table).encode())
    return CompareResult(records, table, md, plot, out / "results.json", plan, seconds)
