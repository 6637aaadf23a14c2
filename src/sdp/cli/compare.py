"""``sdp compare``: train and evaluate several policies on the same demos and seeds (a thin layer over
:mod:`sdp.workflows.compare`).

Writes ``OUT/results.md`` (a success-rate table per task and tilt level, like the paper's), ``OUT/results.png`` and
``OUT/results.json``. Policies are variant names (``sdp``, ``sdp-abs``, ``sdp-l1``, ``sdp-l3``, ``diffpo``, ``dp3``,
``dp3-canonical``, ``equibot``, ``equibot-abs``; docs/baselines.md) or ``LABEL=NAME,key=value,...``.
``--budget MINUTES`` chooses the training steps (the same for every policy) and, if needed, fewer evaluation episodes
so that the whole comparison fits; ``--from-results`` only redraws the table and plot of an earlier comparison.

``--table FILE`` runs the benchmark table instead (:mod:`sdp.workflows.compare.table`): every cell of the table file
that has no records file under ``--results`` yet is collected, trained (resuming) and evaluated into one, with its
runs and demos under ``--out``; ``--only`` picks cells (a task, ``task:policy`` or a records path), ``--status``
only lists the cells and what is done. ``sdp results`` then regenerates the docs' tables from the records.
"""

from __future__ import annotations

import argparse
import shlex
import sys

COMMAND = "compare"
HELP = "train and evaluate several policies on the same demos and seeds: Markdown table and plot"
DESCRIPTION = __doc__


# CompareConfig fields without an option (the planner's bounds, the evaluation seeds, the recorded command line).
EXCLUDED = ("eval_fraction", "min_steps", "max_steps", "min_episodes", "eval_seed", "command")
RENAMED = {"budget_minutes": "--budget"}
_ARGPARSE = {"policies": {"metavar": "SPEC"}, "tilts": {"metavar": "DEG"}, "demo_tilt": {"metavar": "DEG"},
             "budget_minutes": {"metavar": "MINUTES"}, "train_minutes": {"metavar": "MINUTES"},
             "budget_safety": {"metavar": "X"}}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One option per :class:`~sdp.workflows.compare.CompareConfig` field but :data:`EXCLUDED`, and
    ``--from-results``."""
    from sdp.workflows.compare import CompareConfig

    from ._config_args import add_config_options

    options = add_config_options(parser, CompareConfig, exclude=EXCLUDED, flags=RENAMED, extra=_ARGPARSE)
    parser.add_argument("--from-results", metavar="JSON", help="only redraw the table and plot from a results.json")
    parser.add_argument("--table", metavar="FILE", help="run the cells of a benchmark table file into records files "
                        "(e.g. benchmarks/table.json; runs and demos under --out)")
    parser.add_argument("--results", metavar="DIR", default="results",
                        help="with --table: the records folder (default results)")
    parser.add_argument("--only", nargs="+", metavar="SEL", help="with --table: only these cells (task, task:policy "
                        "or a records path such as push/sdp_seed0.json)")
    parser.add_argument("--status", action="store_true", help="with --table: list the cells and their state, run none")
    parser.set_defaults(_config_options=options)


def config_from_args(args):
    """The :class:`~sdp.workflows.compare.CompareConfig` of the command line (the config's defaults for the rest;
    ``--preset none``: the policies' defaults)."""
    from sdp.workflows.compare import CompareConfig

    from ._config_args import given_values

    given = given_values(args, args._config_options)
    if str(given.get("preset", "")).lower() == "none":
        given["preset"] = None
    command = "sdp " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["compare"] else ""
    try:
        return CompareConfig(**given, command=command)
    except ValueError as e:
        raise SystemExit(f"sdp compare: {e}") from e


def run(args) -> int:
    import json
    import logging
    from pathlib import Path

    from sdp.workflows.compare import compare, plot_results, results_table

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    if args.table:
        return _run_table(args)
    if args.from_results:
        records = json.loads(Path(args.from_results).read_text())
        print(results_table(records))
        print(f"plot: {plot_results(records, Path(args.from_results).with_suffix('.png'))}")
        return 0
    config = config_from_args(args)
    result = compare(config)
    print(result.table)
    steps = result.plan.steps_per_policy or result.plan.steps
    print(f"steps per run: {steps}, {result.plan.episodes} episodes per setting; "
          f"wall time {result.seconds / 60:.1f} min")
    print(f"report: {result.markdown}\nplot: {result.plot}\nrecords: {result.json}")
    return 0


def _run_table(args) -> int:
    """``--table``: run (or with ``--status`` list) the table file's cells."""
    from pathlib import Path

    from sdp.workflows.compare.table import cell_status, load_table, run_table, select_cells

    try:
        cells = select_cells(load_table(args.table), args.only)
    except ValueError as e:
        raise SystemExit(f"sdp compare: {e}") from None
    results, work = Path(args.results), Path(args.out or "compare")
    if not args.status:
        run_table(cells, results, work, threads=args.threads or 1, progress=args.progress is not False)
    print("| records | task | policy | label | seed | steps | state | success per tilt level |\n"
          "|---|---|---|---|---|---|---|---|")
    for c in cells:
        state = cell_status(c, results, work)
        print(f"| {c.record} | {c.task} | {c.policy} | {c.label} | {c.seed} | {c.steps} | {state} | "
              f"{_rates(results / c.record) if state == 'done' else ''} |")
    return 0


def _rates(path) -> str:
    """``0: 42% [29-56] (50); 15: ...`` of a records file, or why there are none."""
    import json

    from sdp.stats import format_rate
    from sdp.workflows.results import level_counts

    try:
        levels = json.loads(path.read_text())["levels"]
        return "; ".join(f"{lv['tilt_level_deg']:g}: {format_rate(*level_counts(lv))} ({len(lv['episodes'])})"
                         for lv in levels)
    except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError) as e:
        return f"(unreadable: {type(e).__name__})"
