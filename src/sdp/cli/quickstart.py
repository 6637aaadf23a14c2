"""``sdp quickstart``: collect demos at tilt 0-15, train the cpu-small SDP, evaluate at tilt 0 / 15 / 30, print a table
of success rates with 95 % intervals and the task's chance level.

Everything goes into ``--out`` (default ``quickstart/``); running it again reuses the finished stages.
"""

from __future__ import annotations

import argparse

from ._args import key_value

COMMAND = "quickstart"
HELP = "collect demos, train the cpu-small SDP and evaluate it under table tilts, in one command"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from sdp.workflows.quickstart import QuickstartConfig

    d = QuickstartConfig()
    a = parser.add_argument
    a("--task", default=d.task, help=f"benchmark task (default {d.task}; see sdp tasks)")
    a("--demos", type=int, default=d.demos, help=f"expert demos to collect (default {d.demos})")
    a("--collect-tilt", type=float, default=d.collect_tilt,
      help=f"tilt level of the demos (default {d.collect_tilt:g})")
    a("--steps", type=int, default=d.steps, help=f"training steps (default {d.steps})")
    a("--batch-size", type=int, default=d.batch_size, help="training batch (default: the preset's recipe)")
    a("--lr", type=float, default=d.lr, help="learning rate (default: the preset's recipe)")
    a("--policy", default=d.policy, help=f"policy (default {d.policy})")
    a("--preset", default=d.preset, help=f"policy preset (default {d.preset})")
    a("--set", dest="policy_set", type=key_value, action="append", metavar="KEY=VALUE",
      help="override a policy config field (repeatable)")
    a("--tilts", type=float, nargs="+", default=list(d.eval_tilts), help="evaluation tilt levels (default 0 15 30)")
    a("--episodes", type=int, default=d.eval_episodes,
      help=f"evaluation episodes per tilt level (default {d.eval_episodes})")
    a("--out", default=d.out, help=f"output folder (default {d.out}/)")
    a("--seed", type=int, default=d.seed, help="seed of collection and training (default 0)")
    a("--workers", type=int, default=d.workers, help=f"processes for collection and evaluation (default {d.workers})")
    a("--threads", type=int, default=d.threads, help=f"torch CPU threads (default {d.threads})")
    a("--no-progress", action="store_true", help="no progress bars")


def run(args) -> int:
    import logging

    from sdp.envs.success import DEFAULT_RULE
    from sdp.workflows.evaluation import chance_levels, format_table
    from sdp.workflows.quickstart import QuickstartConfig, quickstart

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    config = QuickstartConfig(task=args.task, demos=args.demos, collect_tilt=args.collect_tilt, steps=args.steps,
                              batch_size=args.batch_size, lr=args.lr, policy=args.policy, preset=args.preset,
                              policy_overrides=dict(args.policy_set or []), eval_tilts=tuple(args.tilts),
                              eval_episodes=args.episodes, out=args.out, seed=args.seed, workers=args.workers,
                              threads=args.threads, progress=not args.no_progress)
    res = quickstart(config)
    label = f"{config.policy} ({config.preset or 'default'})"
    print()
    t = res.train
    print(f"{config.task}: trained on {config.demos} demos at tilt <= {config.collect_tilt:g} deg, "
          f"{config.steps} steps of batch {t.get('batch_size')}, lr {t.get('lr')}; {config.eval_episodes} evaluation "
          f"episodes per tilt level (unseen placements), success rate [95 % interval]")
    print(format_table({label: res.records}, {config.task: chance_levels(config.task)}, rule=DEFAULT_RULE))
    s = res.seconds
    print(f"time: collect {s['collect']:.0f} s, train {s['train']:.0f} s, evaluate {s['evaluate']:.0f} s, "
          f"total {s['total'] / 60:.1f} min")
    print(f"plot: {res.plot}")
    print(f"run folder: {res.run_dir} (evaluate again: sdp eval --run {res.run_dir} --task {config.task})")
    return 0
