"""``sdp compare``: train and evaluate several policies on the same demos and seeds (a thin layer over
:mod:`sdp.workflows.compare`).

Writes ``OUT/results.md`` (a success-rate table per task and tilt level, like the paper's), ``OUT/results.png`` and
``OUT/results.json``. Policies are variant names (``sdp``, ``sdp-abs``, ``sdp-l1``, ``sdp-l3``, ``diffpo``, ``dp3``,
``dp3-canonical``, ``equibot``, ``equibot-abs``; docs/baselines.md) or ``LABEL=NAME,key=value,...``.
``--budget MINUTES`` chooses the training steps (the same for every policy) and, if needed, fewer evaluation episodes
so that the whole comparison fits; ``--from-results`` only redraws the table and plot of an earlier comparison.
"""

from __future__ import annotations

import argparse
import shlex
import sys

COMMAND = "compare"
HELP = "train and evaluate several policies on the same demos and seeds: Markdown table and plot"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    a("--policies", nargs="+", default=["sdp", "diffpo", "dp3", "equibot"], metavar="SPEC",
      help="variant names or LABEL=NAME,key=value specs (default: sdp diffpo dp3 equibot)")
    a("--tasks", nargs="+", default=["lift", "push"], help="benchmark tasks (default: lift push)")
    a("--tilts", type=float, nargs="+", default=[0.0, 15.0, 30.0], metavar="DEG", help="evaluation tilt levels")
    a("--demo-tilt", type=float, default=15.0, metavar="DEG", help="tilt level of the demos (default 15: within ±15°)")
    a("--demos", type=int, default=40, help="demos per task (default 40)")
    a("--preset", default="cpu-small", help="config preset of every policy (default cpu-small; 'none' for defaults)")
    a("--budget", type=float, metavar="MINUTES", help="wall-clock budget of the whole comparison")
    a("--budget-safety", type=float, default=1.5, metavar="X",
      help="multiply the measured costs by X when planning for --budget (default 1.5, room for a busy machine)")
    a("--steps", type=int, help="training steps of every run (default: from --budget, else 300)")
    a("--train-minutes", type=float, metavar="MINUTES",
      help="train every policy for about this long per run instead of the same steps (equal CPU budget)")
    a("--episodes", type=int, default=10, help="evaluation episodes per task and tilt level (at most; default 10)")
    a("--batch-size", type=int, default=8, help="training batch (default 8)")
    a("--lr", type=float, default=1e-3, help="learning rate (default 1e-3)")
    a("--seeds", type=int, nargs="+", default=[0], help="training seeds (default 0)")
    a("--n-envs", type=int, default=10, help="environments stepped in lockstep during evaluation (default 10)")
    a("--workers", type=int, default=1, help="processes for collection and evaluation (default 1)")
    a("--threads", type=int, default=1,
      help="torch CPU threads (default 1: on a shared CPU more threads can be slower)")
    a("--out", default="compare", help="output folder (default ./compare)")
    a("--from-results", metavar="JSON", help="only redraw the table and plot from a results.json")
    a("--no-progress", action="store_true", help="no progress bars")


def run(args) -> int:
    import json
    import logging
    from pathlib import Path

    from sdp.workflows.compare import CompareConfig, compare, plot_results, results_table

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    if args.from_results:
        records = json.loads(Path(args.from_results).read_text())
        print(results_table(records))
        print(f"plot: {plot_results(records, Path(args.from_results).with_suffix('.png'))}")
        return 0
    try:
        config = CompareConfig(
            policies=args.policies, tasks=args.tasks, tilts=args.tilts, demo_tilt=args.demo_tilt, demos=args.demos,
            preset=None if args.preset.lower() == "none" else args.preset, steps=args.steps,
            train_minutes=args.train_minutes, episodes=args.episodes,
            budget_minutes=args.budget, budget_safety=args.budget_safety, batch_size=args.batch_size, lr=args.lr,
            seeds=args.seeds, n_envs=args.n_envs,
            workers=args.workers, threads=args.threads, out=args.out, progress=not args.no_progress,
            command="sdp " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["compare"] else "")
    except ValueError as e:
        raise SystemExit(f"sdp compare: {e}") from e
    result = compare(config)
    print(result.table)
    steps = result.plan.steps_per_policy or result.plan.steps
    print(f"steps per run: {steps}, {result.plan.episodes} episodes per setting; "
          f"wall time {result.seconds / 60:.1f} min")
    print(f"report: {result.markdown}\nplot: {result.plot}\nrecords: {result.json}")
    return 0
