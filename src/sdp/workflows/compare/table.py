"""The benchmark table as data: every cell (task, policy, settings, training seed) run resumably into a records file.

A table file (JSON) lists the cells; ``defaults`` fill what a cell leaves out::

    {"defaults": {"preset": "cpu-small", "demos": 50, "demo_tilt": 15, "demo_seed": 7000, ...},
     "cells": [{"task": "push", "policy": "sdp", "label": "SDP (cpu-small recipe)", "steps": 4800,
                "eval_every": 1200, "record": "push/sdp_seed0.json"}, ...]}

:func:`run_table` takes the cells in order and, for each whose records file is not yet under ``results/``:

1. collects the demos (``WORK/demos/{task}{demos}_t{tilt}_s{seed}.hdf5``, shared by every cell with the same ones;
   an interrupted collection resumes);
2. trains in ``WORK/runs/{task}_{record name}`` (an interrupted run resumes from its last checkpoint), with
   evaluations on the tuning seeds every ``eval_every`` steps that choose ``policy_best`` (``eval_every: 0``: the
   final policy);
3. evaluates that policy once on the evaluation seeds (``episodes`` per tilt level) and writes the records file
   (:mod:`sdp.workflows.results`), which ``sdp results`` turns into the docs' tables.

A cell whose records file exists is done and never run again; delete the file to redo it. Nothing here chooses a
setting: the settings are the table file's, chosen beforehand on the tuning seeds.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sdp.envs.seeds import EVAL_SEEDS

__all__ = ["TableCell", "cell_status", "load_table", "run_table", "select_cells"]

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class TableCell:
    """One cell of the table: a policy trained on a task's demos with one training seed, evaluated once.

    ``record``: the records file, relative to the results folder (``push/sdp_seed0.json``). Demos: ``demos``
    episodes at tilt level ``demo_tilt`` from collection seed ``demo_seed``. Training: ``steps`` of batch
    ``batch_size`` at ``lr``, ``overrides`` of the policy config; every ``eval_every`` steps ``tune_episodes``
    episodes per level of ``tune_tilts`` on the tuning seeds (0: none). Evaluation: ``episodes`` per level of
    ``tilts`` on the evaluation seeds.
    """

    task: str
    policy: str
    label: str
    steps: int
    record: str
    seed: int = 0
    overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    preset: str | None = "cpu-small"
    batch_size: int = 8
    lr: float = 1e-3
    eval_every: int = 0
    tune_episodes: int = 10
    tune_tilts: tuple[float, ...] = (0.0, 30.0)
    demos: int = 50
    demo_tilt: float = 15.0
    demo_seed: int = 7000
    episodes: int = 50
    tilts: tuple[float, ...] = (0.0, 15.0, 30.0)
    n_envs: int = 10

    @property
    def demo_file(self) -> str:
        """File name of the cell's demos: ``{task}{demos}_t{tilt}_s{seed}.hdf5``."""
        return f"{self.task}{self.demos}_t{self.demo_tilt:g}_s{self.demo_seed}.hdf5"

    @property
    def run_name(self) -> str:
        """Run folder name: ``{task}_{record file stem}``."""
        return f"{self.task}_{Path(self.record).stem}"


_FIELDS = {f.name: f for f in dataclasses.fields(TableCell)}
_REQUIRED = [n for n, f in _FIELDS.items()
             if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]


def _cell(entry: dict[str, Any], defaults: dict[str, Any], where: str) -> TableCell:
    """A :class:`TableCell` from a table entry over the defaults; errors name the entry and the key."""
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: a cell is an object of settings, got {type(entry).__name__}")
    values = {**defaults, **entry}
    unknown = sorted(set(values) - set(_FIELDS))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; a cell takes {sorted(_FIELDS)}")
    missing = [k for k in _REQUIRED if k not in values]
    if missing:
        raise ValueError(f"{where}: missing key(s) {missing}")
    for key in ("tune_tilts", "tilts"):
        if key in values:
            values[key] = tuple(float(v) for v in values[key])
    if not isinstance(values.get("overrides", {}), dict):
        raise ValueError(f"{where}: 'overrides' must be an object of policy config fields, "
                         f"got {type(values['overrides']).__name__}")
    for key in ("steps", "demos", "episodes", "tune_episodes", "n_envs"):
        if key in values and (not isinstance(values[key], int) or values[key] < 1):
            raise ValueError(f"{where}: '{key}' must be an integer >= 1, got {values[key]!r}")
    if not str(values["record"]).endswith(".json"):
        raise ValueError(f"{where}: 'record' must name a .json file under the results folder, got {values['record']!r}")
    return TableCell(**values)


def load_table(path: str | Path) -> list[TableCell]:
    """The cells of a table file (module docstring), validated; two cells may not share a records file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a readable JSON table file ({e})") from None
    if not isinstance(data, dict) or not isinstance(data.get("cells"), list):
        raise ValueError(f"{path}: a table file is an object with a 'cells' list (and optional 'defaults')")
    defaults = data.get("defaults", {})
    cells = [_cell(e, defaults, f"{path} cell {i}") for i, e in enumerate(data["cells"])]
    seen: dict[str, int] = {}
    for i, c in enumerate(cells):
        if c.record in seen:
            raise ValueError(f"{path}: cells {seen[c.record]} and {i} both write {c.record}")
        seen[c.record] = i
    return cells


def select_cells(cells: Sequence[TableCell], only: Sequence[str] | None) -> list[TableCell]:
    """The cells that ``only`` names (``task``, ``task:policy`` or a records path such as ``push/sdp_seed0.json``);
    all of them without ``only``. A selector that names no cell is an error."""
    if not only:
        return list(cells)
    picked = []
    for sel in only:
        hits = [c for c in cells if sel in (c.task, f"{c.task}:{c.policy}", c.record)]
        if not hits:
            raise ValueError(f"--only {sel!r} names no cell (use a task, task:policy or a records path)")
        picked += [c for c in hits if c not in picked]
    return [c for c in cells if c in picked]


def cell_status(cell: TableCell, results: Path, work: Path) -> str:
    """``done`` (records file written), ``trained`` (the policy of the cell's steps saved, not evaluated), ``started``
    (a checkpoint) or ``pending``."""
    run = work / "runs" / cell.run_name
    if (results / cell.record).is_file():
        return "done"
    summary = run / "train_summary.json"
    if summary.is_file() and json.loads(summary.read_text()).get("steps") == cell.steps:
        return "trained"
    if (run / "checkpoints" / "last.pt").is_file():
        return "started"
    return "pending"


def _collect(cell: TableCell, path: Path, progress: bool) -> None:
    """The cell's demos into ``path``: collected, or an interrupted collection resumed; a complete file is kept."""
    from sdp.rollouts.collect import ensure_demos

    ensure_demos(cell.task, cell.demos, cell.demo_tilt, path, seed=cell.demo_seed, progress=progress)


def _train_config(cell: TableCell, data: Path, run: Path, threads: int | None, progress: bool):
    """The cell's :class:`~sdp.training.TrainConfig` (resuming when the run folder has a checkpoint)."""
    from sdp.training import TrainConfig

    return TrainConfig(data=[str(data)], out=str(run), policy=cell.policy, preset=cell.preset,
                       policy_overrides=dict(cell.overrides), steps=cell.steps, batch_size=cell.batch_size,
                       lr=cell.lr, seed=cell.seed, eval_task=cell.task if cell.eval_every else None,
                       eval_every=cell.eval_every, eval_episodes=cell.tune_episodes,
                       eval_tilts=list(cell.tune_tilts), threads=threads, progress=progress,
                       resume=(run / "checkpoints" / "last.pt").is_file())


def run_table(cells: Sequence[TableCell], results: str | Path, work: str | Path, threads: int | None = 1,
              progress: bool = True, train_fn: Callable | None = None, evaluate_fn: Callable | None = None,
              collect_fn: Callable | None = None) -> list[tuple[TableCell, str]]:
    """Run every cell that is not done (module docstring); returns ``(cell, status before)`` for each cell.

    ``train_fn(TrainConfig)``, ``evaluate_fn(run_dirs, task, tilts, episodes, seed, **kw)`` and
    ``collect_fn(cell, path, progress)`` default to :func:`sdp.training.train`,
    :func:`sdp.workflows.evaluation.evaluate_runs` and the expert's collection.
    """
    results, work = Path(results), Path(work)
    if train_fn is None:
        from sdp.training import train as train_fn
    if evaluate_fn is None:
        from sdp.workflows.evaluation import evaluate_runs as evaluate_fn
    collect_fn = collect_fn or _collect
    if threads:
        import torch

        torch.set_num_threads(threads)
    out = []
    for cell in cells:
        status = cell_status(cell, results, work)
        out.append((cell, status))
        if status == "done":
            log.info("%s: done", cell.record)
            continue
        run = work / "runs" / cell.run_name
        if status != "trained":
            data = work / "demos" / cell.demo_file
            collect_fn(cell, data, progress)
            log.info("%s: training %s for %d steps in %s", cell.record, cell.policy, cell.steps, run)
            train_fn(_train_config(cell, data, run, threads, progress))
        subdir = "policy_best" if (run / "policy_best").is_dir() else "policy"
        (results / cell.record).parent.mkdir(parents=True, exist_ok=True)
        log.info("%s: evaluating %s/%s", cell.record, run, subdir)
        evaluate_fn([run], cell.task, cell.tilts, cell.episodes, EVAL_SEEDS.start, policy_subdir=subdir,
                    records_files=[results / cell.record], label=cell.label, n_envs=min(cell.n_envs, cell.episodes),
                    progress=progress)
    return out
