"""``sdp diagnose``: tell an under-trained policy from a wrong pipeline (a thin layer over
:mod:`sdp.workflows.diagnose`).

For a finished run: the offline action metrics of its validation split (``--val-demos`` at training), the oracle
check (the demonstrations' own chunks through the policy's action path must succeed like the expert) and the replay
check (the policy on the training demos' seeds at tilt 0 and 30). Prints a report and writes ``RUN_DIR/diagnose.json``.
"""

from __future__ import annotations

import argparse

COMMAND = "diagnose"
HELP = "offline metrics, oracle and replay checks of a trained run"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    a("--run", required=True, metavar="RUN_DIR", help="a run folder of sdp train (with policy/ and train_config.json)")
    a("--data", metavar="FILE", help="demo file whose seeds are replayed (default: the run's first training file)")
    a("--episodes", type=int, help="replay only the first N training demos (default: all of them)")
    a("--tilt", type=float, nargs="+", default=[0.0, 30.0], metavar="DEG",
      help="tilt levels of the replay check (default 0 30)")
    a("--policy-dir", default="policy", help="sub-folder of the run with the policy (policy or policy_best)")
    a("--no-oracle", dest="oracle", action="store_false", help="skip the oracle check")
    a("--no-replay", dest="replay", action="store_false", help="skip the replay check")
    a("--no-progress", action="store_true", help="no progress bars")
    a("--threads", type=int, default=1, help="torch CPU threads (default 1)")


def run(args) -> int:
    import logging

    import torch

    from sdp.workflows.diagnose import diagnose_run, format_report

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    torch.set_num_threads(args.threads)
    report = diagnose_run(args.run, data=args.data, episodes=args.episodes, tilts=args.tilt,
                          policy_subdir=args.policy_dir, oracle=args.oracle, replay=args.replay,
                          progress=not args.no_progress)
    print(format_report(report))
    return 0
