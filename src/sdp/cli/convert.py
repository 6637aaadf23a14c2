"""``sdp convert SRC DST``: demonstrations between this project's hdf5 and LeRobotDataset's v3.0 layout (a thin layer
over :func:`sdp.data.lerobot.to_lerobot` and :func:`sdp.data.lerobot.from_lerobot`).

The direction follows ``SRC``: an hdf5 file is written as a LeRobotDataset folder ``DST``; a LeRobotDataset folder
(one with ``meta/info.json``) as an hdf5 file ``DST``. Exit status: 0 done, 1 refused (the message says why), 2 bad
arguments.
"""

from __future__ import annotations

COMMAND = "convert"
HELP = "convert demonstrations between robomimic-style hdf5 and a LeRobotDataset (v3.0) folder"
DESCRIPTION = ("Write an hdf5 of demonstrations (sdp collect's files, robomimic point-cloud files) as a LeRobotDataset "
               "folder of the v3.0 layout (parquet data, meta/info.json, stats, tasks, episodes), or a LeRobotDataset "
               "folder with world-frame point clouds, end-effector states and absolute end-effector actions as an "
               "hdf5 that sdp train reads. Delta and joint-space actions are refused with the conversion they need.")


def add_arguments(parser) -> None:
    parser.add_argument("src", metavar="SRC", help="an hdf5 file, or a LeRobotDataset folder (with meta/info.json)")
    parser.add_argument("dst", metavar="DST", help="the LeRobotDataset folder, or the hdf5 file, to write")
    parser.add_argument("--fps", type=int, default=20, help="frames per second of the dataset (to LeRobot; default 20, "
                                                            "the benchmark's control rate)")
    parser.add_argument("--task", default=None, help="task string of every episode (to LeRobot; default the file's "
                                                     "env_args task)")
    parser.add_argument("--robot-type", default=None, help="info.json's robot_type (to LeRobot; default panda or "
                                                           "bimanual_panda)")
    parser.add_argument("--dtype", choices=["float32", "float64"], default="float32",
                        help="dtype of observation.state and action (to LeRobot; default float32, LeRobot's "
                             "convention; float64 keeps the hdf5's values exactly)")
    parser.add_argument("--overwrite", action="store_true", help="replace DST (once the new one is complete)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from pathlib import Path

    from sdp.data.lerobot import from_lerobot, is_lerobot_dataset, to_lerobot

    src = Path(args.src)
    if not src.exists():
        print(f"sdp convert: {src}: no such file or folder")
        return 2
    try:
        if is_lerobot_dataset(src):
            out = from_lerobot(src, args.dst, overwrite=args.overwrite, progress=not args.no_progress)
        elif src.is_file():
            out = to_lerobot(src, args.dst, fps=args.fps, task=args.task, robot_type=args.robot_type,
                             dtype=args.dtype, overwrite=args.overwrite, progress=not args.no_progress)
        else:
            print(f"sdp convert: {src} is a folder without meta/info.json (not a LeRobotDataset), nor an hdf5 file")
            return 2
    except (ValueError, FileExistsError, FileNotFoundError, KeyError) as e:
        print(f"sdp convert: {e}")
        return 1
    print(f"wrote {out}")
    return 0
