"""``sdp results``: the records under ``results/`` and the documents made from them.

``sdp results`` rewrites every ``<!-- results:NAME -->`` block of docs/results.md, docs/benchmark.md,
docs/performance.md and README.md from the records (tables with 95 % intervals, chance rows as interval upper
bounds) and draws ``docs/results_NAME.png`` for each folder of policy records; ``--check`` only says which documents
differ (exit 1), as the test does. ``sdp results chance --task T`` measures the scripted controls of a task
(100 episodes per tilt level by default, on the evaluation seeds) and writes one records file per control into
``results/chance/``.
"""

from __future__ import annotations

COMMAND = "results"
HELP = "regenerate (or --check) the docs' tables from results/ records; measure chance levels"
DESCRIPTION = __doc__

DOCS = ("docs/results.md", "docs/benchmark.md", "docs/performance.md", "docs/deployment.md", "README.md")


def add_arguments(parser) -> None:
    a = parser.add_argument
    a("action", nargs="?", default="docs", choices=("docs", "chance"),
      help="docs: regenerate the documents (default); chance: measure chance levels")
    a("--results", default="results", metavar="DIR", help="the records folder (default results)")
    a("--docs", nargs="+", default=list(DOCS), metavar="FILE", help=f"documents to rewrite (default {' '.join(DOCS)})")
    a("--check", action="store_true", help="only compare: exit 1 when a document differs from its records")
    a("--figures", default="docs", metavar="DIR", help="where the plots go: DIR/results_NAME.png (default docs)")
    a("--task", action="append", help="chance: task to measure (repeatable)")
    a("--controls", nargs="+", metavar="NAME", help="chance: controls to run (default all of sdp.rollouts.controls)")
    a("--episodes", type=int, default=100, help="chance: episodes per tilt level (default 100)")
    a("--tilt", type=float, nargs="+", default=[0.0, 15.0, 30.0], metavar="DEG", help="chance: tilt levels")
    a("--seed", type=int, help="chance: seed of episode 0 (default: the evaluation seeds, sdp.envs.seeds)")
    a("--no-progress", action="store_true", help="no progress bars")


def _chance(args) -> int:
    from pathlib import Path

    from sdp.envs.seeds import EVAL_SEED
    from sdp.rollouts.controls import CONTROLS, measure_chance
    from sdp.workflows.results import chance_record, write_record

    if not args.task:
        raise SystemExit("sdp results chance: name at least one --task")
    controls = args.controls or list(CONTROLS)
    unknown = [c for c in controls if c not in CONTROLS]
    if unknown:
        raise SystemExit(f"sdp results chance: unknown controls {unknown}; known: {', '.join(CONTROLS)}")
    from sdp._provenance import source_commit

    seed = EVAL_SEED if args.seed is None else args.seed
    commit = source_commit()
    for task in args.task:
        for control in controls:
            res = measure_chance(task, tilts=args.tilt, episodes=args.episodes, seed=seed, controls=[control],
                                 progress=not args.no_progress)[control]
            path = write_record(Path(args.results) / "chance" / f"{task}_{control}.json",
                                chance_record(task, control, res, seed, commit=commit))
            rates = " / ".join(f"{r['successes']}/{r['episodes']}" for r in res["results"])
            print(f"{task:<16} {control:<15} {rates}  -> {path}", flush=True)
    return 0


def run(args) -> int:
    if args.action == "chance":
        return _chance(args)
    from sdp._provenance import untracked_files
    from sdp.workflows.results import regenerate

    untracked = untracked_files(args.results)
    changed = regenerate(args.docs, args.results, check=args.check)
    for doc in changed:
        print(f"{'differs from its records' if args.check else 'rewrote'}: {doc}")
    if not args.check:
        from pathlib import Path

        from sdp.workflows.results import load_records, plot_table

        root = Path(args.results)
        # one plot per folder that holds records itself (results/lift, results/screens/lift, ...), named by its path
        for folder in sorted({p.parent for p in root.rglob("*.json")} - {root, root / "chance"}):
            if any(r["kind"] == "policy" for r in load_records(folder)):
                name = "_".join(folder.relative_to(root).parts)
                print(f"plot: {plot_table(folder, Path(args.figures) / f'results_{name}.png')}")
    if not changed:
        print("every results block matches its records")
    if untracked:  # blocks made from them differ on a clean clone, where CI's docs test then fails
        import sys

        print(f"warning: {len(untracked)} records file(s) under {args.results} not tracked by git; commit them "
              "with the documents regenerated from them:", file=sys.stderr)
        for path in untracked:
            print(f"  {path}", file=sys.stderr)
    return 1 if (args.check and changed) else 0
