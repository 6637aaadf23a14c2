"""``sdp eval``: success rate of trained runs per tilt level in the benchmark (a thin layer over
:mod:`sdp.workflows.evaluation`).

Writes ``RUN_DIR/eval/{task}_tilt{deg}.json`` for every run and tilt level, the run's records file
``RUN_DIR/eval/records_{task}.json`` (per episode, with the run's facts: :mod:`sdp.workflows.results`; ``--records``
writes a copy, e.g. under ``results/``) and ``RUN_DIR/eval/{task}_success_vs_tilt.png`` (one line per run), and prints
a table. Every run meets the same episode seeds: by default the evaluation range (:mod:`sdp.envs.seeds`); choices
(settings, training length) belong on ``--seeds tuning``. Success is the rule of :mod:`sdp.envs.success` (held for
half a second, objects not in free flight); every record also keeps the instantaneous test (hold-1).
"""

from __future__ import annotations

import argparse

COMMAND = "eval"
HELP = "evaluate trained runs in the tilted-table benchmark: JSON records, table, plot"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    a("--run", nargs="+", required=True, metavar="RUN_DIR", help="run folders (each with policy/)")
    a("--task", required=True, help="benchmark task (see sdp tasks)")
    a("--tilt", type=float, nargs="+", default=[0.0, 15.0, 30.0], metavar="DEG",
      help="tilt levels in degrees (default 0 15 30)")
    a("--episodes", type=int, default=50, help="episodes per tilt level (default 50)")
    a("--seeds", choices=("evaluation", "tuning"), default="evaluation",
      help="seed range of the episodes (default evaluation: 200000 on; tuning: 100000 on, for any choice)")
    a("--seed", type=int, help="seed of episode 0 instead (episode e uses seed + e; the records name its range, "
      "which the episodes must not leave)")
    a("--hold-s", type=float, default=0.5, help="seconds the task's check must hold (default 0.5; 0: one step)")
    a("--no-support", action="store_true", help="do not require the objects to touch something (not the default)")
    a("--records", metavar="PATH", help="also write the records file here (a .json file for one run, else a folder "
      "that gets RUN_NAME.json per run)")
    a("--label", help="row label of the records (default: policy and preset)")
    a("--video", type=int, default=0, metavar="N", help="record N episodes per tilt level into RUN_DIR/eval/videos")
    a("--device", default="cpu", help="torch device for the policy (default cpu)")
    a("--policy-dir", default="policy", help="sub-folder of the run with the policy (policy or policy_best)")
    a("--plot", metavar="PNG", help="also save the plot here")
    a("--n-envs", type=int, help="environments stepped in lockstep, the policy's batch (default: the runner's, 10)")
    a("--workers", type=int, default=0, help="worker processes stepping the environments (default 0: in this process)")
    a("--set", action="append", default=[], metavar="KEY=VALUE",
      help="change an inference setting of the trained policy before evaluating (repeatable): num_inference_steps, "
           "sampler (ddim or ddpm), clip_sample, n_action_steps; records get a tag, e.g. push_tilt0_sampler-ddpm.json")
    a("--no-progress", action="store_true", help="no progress bars")
    a("--threads", type=int, help="torch CPU threads per process (default: torch's choice; 1 is often fastest on a "
      "shared CPU)")


def run(args) -> int:
    import logging
    from pathlib import Path

    from sdp.envs.seeds import SEED_RANGES, check_seeds
    from sdp.envs.success import SuccessRule
    from sdp.workflows.evaluation import evaluate_runs, format_table

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    if args.episodes < 1:
        raise SystemExit(f"sdp eval: --episodes must be >= 1, got {args.episodes}")
    inference = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"sdp eval: --set expects KEY=VALUE, got {item!r}")
        inference[key.strip()] = value.strip()
    seed = SEED_RANGES[args.seeds].start if args.seed is None else args.seed
    try:
        check_seeds(seed, args.episodes, args.seeds if args.seed is None else None)
        rule = SuccessRule.from_seconds(args.hold_s, supported=not args.no_support)
    except ValueError as e:
        raise SystemExit(f"sdp eval: {e}") from None
    if args.records:
        out = Path(args.records)
        if out.suffix == ".json" and len(args.run) > 1:
            raise SystemExit("sdp eval: --records FILE.json takes one --run; give a folder for several")
        records_files = [out] if out.suffix == ".json" else [out / f"{Path(r).name}.json" for r in args.run]
    else:
        records_files = None
    runner_kwargs = {"workers": args.workers, "progress": not args.no_progress}
    if args.n_envs:
        runner_kwargs["n_envs"] = args.n_envs
    results, plots = evaluate_runs(args.run, args.task, args.tilt, args.episodes, seed, video=args.video,
                                   device=args.device, plot_path=args.plot, policy_subdir=args.policy_dir,
                                   inference=inference or None, rule=rule, records_files=records_files,
                                   label=args.label, **runner_kwargs)
    print(format_table(results, rule=rule))
    for p in plots:
        print(f"plot: {p}")
    return 0
