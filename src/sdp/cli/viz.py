"""``sdp viz``: a demonstration or rollouts of a trained policy in 3-D (a thin layer over :mod:`sdp.workflows.viz`).

``--data FILE --demo K``: the demo's point clouds, gripper frames and demonstrated action trajectory.
``--run RUN_DIR --task T``: rollouts of the run's policy in the benchmark, every prediction drawn ``--samples`` times
on the same observation (the executed chunk highlighted), the executed gripper path and each episode's outcome.

Both write into ``--out DIR`` a rerun recording (``.rrd``; open it with ``rerun FILE.rrd``; needs rerun-sdk, the
``viz`` extra) and a PNG snapshot of one step (matplotlib; written without rerun-sdk too, and the command then says
which package to install for the recording).
"""

from __future__ import annotations

import argparse

COMMAND = "viz"
HELP = "visualise a demonstration or policy rollouts: a rerun recording (.rrd) and a PNG snapshot"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", metavar="FILE", help="demonstration file (hdf5) to show a demo of")
    src.add_argument("--run", metavar="RUN_DIR", help="run folder whose policy to roll out")
    a("--out", required=True, metavar="DIR", help="folder for the recording and the snapshot")
    a("--demo", default="0", metavar="K", help="--data: the demo data/demo_K to show (default 0)")
    a("--task", help="--run: benchmark task (see sdp tasks)")
    a("--tilt", type=float, default=30.0, metavar="DEG", help="--run: tilt level in degrees (default 30)")
    a("--episodes", type=int, default=1, help="--run: episodes (default 1)")
    a("--samples", type=int, default=4, help="--run: noise draws per prediction (default 4; draw 0 is executed)")
    a("--seed", type=int, help="--run: seed of episode 0 (default: sdp eval's, 100000)")
    a("--step", type=int, help="the step the snapshot shows (default: the middle; for runs the step of the prediction "
      "that moves the gripper farthest)")
    a("--policy-dir", default="policy", help="--run: sub-folder of the run with the policy (policy or policy_best)")
    a("--device", default="cpu", help="--run: torch device for the policy (default cpu)")
    a("--threads", type=int, help="--run: torch CPU threads (default: torch's choice)")
    a("--no-recording", action="store_true", help="write only the PNG snapshot")
    a("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from sdp.workflows.viz import visualise_demo, visualise_run

    if args.run is not None:
        if not args.task:
            raise SystemExit("sdp viz: --run needs --task")
        if args.episodes < 1 or args.samples < 1:
            raise SystemExit("sdp viz: --episodes and --samples must be >= 1")
        if args.threads:
            import torch

            torch.set_num_threads(args.threads)
        res = visualise_run(args.run, args.task, args.tilt, args.episodes, args.out, samples=args.samples,
                            seed=args.seed, step=args.step, policy_subdir=args.policy_dir, device=args.device,
                            progress=not args.no_progress, recording=not args.no_recording)
        for tr in res["traces"]:
            print(f"{tr.label}: {tr.outcome()} after {len(tr)} steps, {len(tr.predictions)} predictions")
    else:
        try:
            res = visualise_demo(args.data, args.demo, args.out, step=args.step, recording=not args.no_recording)
        except (FileNotFoundError, KeyError) as e:
            raise SystemExit(f"sdp viz: {e.args[0] if e.args else e}") from None
        for tr in res["traces"]:
            print(f"{tr.label}: {len(tr)} steps, {tr.point_cloud.shape[1]} points per cloud, {tr.n_arms} arm(s)")
    print(f"snapshot: {res['snapshot']}")
    if res["recording"]:
        print(f"recording: {res['recording']}  (open it with: rerun {res['recording']})")
    elif res["recording_missing"]:
        print(f"recording: not written: {res['recording_missing']}")
    return 0
