"""``sdp collect``: scripted-expert demonstrations of a benchmark task, written to robomimic-style hdf5."""

COMMAND = "collect"
HELP = "collect expert demonstrations of a benchmark task into an hdf5 file"
DESCRIPTION = ("Run the scripted expert of a tilted-table task and write the successful episodes to a robomimic-style "
               "hdf5 file, each demo flushed as it finishes (an interrupted collection keeps its finished demos; "
               "--resume continues it).")


def add_arguments(parser):
    parser.add_argument("--task", required=True, help="task name (see `sdp tasks`)")
    parser.add_argument("--episodes", type=int, default=100, help="successful demos to collect (default 100)")
    parser.add_argument("--tilt", type=float, default=0.0,
                        help="tilt level T in degrees: tables tilted uniformly in [-T, T] about a random axis "
                             "(default 0)")
    parser.add_argument("--out", required=True, help="output hdf5 file")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the first attempt; attempt j uses seed + j (default 0)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--n-points", type=int, default=1024, help="points per point cloud (default 1024)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    parser.add_argument("--resume", action="store_true", help="continue an interrupted collection in --out")
    parser.add_argument("--compression", choices=["gzip", "lzf"], default=None, help="compress the point clouds")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    import logging

    from sdp.envs import TASKS, unavailable_tasks
    from sdp.rollouts.collect import collect_demos

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    missing = unavailable_tasks()
    if args.task in missing:
        print(f"task {args.task!r} {missing[args.task]}")
        return 2
    if args.task not in TASKS:
        print(f"unknown task {args.task!r}; known tasks: {', '.join(TASKS)}")
        return 2
    if args.overwrite and args.resume:
        print("--overwrite and --resume exclude each other")
        return 2
    try:
        res = collect_demos(args.task, args.episodes, args.tilt, args.out, seed=args.seed, workers=args.workers,
                            n_points=args.n_points, overwrite=args.overwrite, resume=args.resume,
                            compression=args.compression, progress=not args.no_progress)
    except (FileExistsError, ValueError) as e:
        print(f"error: {e}")
        return 2
    print(f"{res.path}: {res.demos} demos; {res.attempts} attempts, {res.failures} failed "
          f"(expert success {100 * res.success_rate:.1f} %); {res.wall_s:.1f} s")
    return 0 if res.demos >= args.episodes else 1
