"""``sdp tasks``: list the benchmark tasks (arms, step limit, success check), optionally render a picture of each."""

COMMAND = "tasks"
HELP = "list the tilted-table benchmark tasks"
DESCRIPTION = ("List the tilted-table benchmark tasks with their arms, step limits and success checks. "
               "With --pictures DIR, render a PNG of each task (initial scene and a mid-episode expert frame).")


def add_arguments(parser):
    parser.add_argument("--pictures", metavar="DIR", help="write DIR/<task>.png for every task")
    parser.add_argument("--tilt", type=float, default=30.0, help="tilt level of the pictures in degrees (default 30)")
    parser.add_argument("--seed", type=int, default=1, help="episode seed of the pictures (default 1)")
    parser.add_argument("--json", action="store_true", help="print the task list as JSON")
    parser.add_argument("--check-experts", type=int, metavar="E", default=0,
                        help="run the scripted experts for E episodes per task and tilt level (0, 15, 30; seeds "
                             "0..E-1) through the evaluation runner and print their success rates")
    parser.add_argument("--records", metavar="DIR",
                        help="with --check-experts: write a records file per task, DIR/<task>.json (results/experts "
                             "is the one docs/benchmark.md reads)")
    parser.add_argument("--task", action="append", help="restrict --check-experts/--pictures to this task (repeatable)")


def run(args) -> int:
    import json

    from sdp.envs import TASKS, task_info, unavailable_tasks

    infos = [task_info(t) for t in TASKS]
    missing = unavailable_tasks()
    if args.json:
        print(json.dumps(infos, indent=2))
    else:
        w = max(len(t) for t in (*TASKS, *missing))
        print(f"{'task':<{w}}  arms  steps  success check")
        for i in infos:
            print(f"{i['name']:<{w}}  {i['n_arms']:>4}  {i['max_episode_steps']:>5}  {i['success']}")
        for name, why in missing.items():
            print(f"{name:<{w}}  unavailable: {why}")
        print(f"\n{len(infos)} tasks; control at 20 Hz; gymnasium ids SDP/<Name>-v0; tilt levels 0, 15, 30 degrees")
    for name in args.task or ():
        if name in missing:
            print(f"task {name!r} {missing[name]}")
            return 2
    selected = args.task or list(TASKS)
    if args.check_experts:
        from sdp._provenance import source_commit
        from sdp.experts.policy import ExpertPolicy
        from sdp.rollouts.runner import run_episodes

        commit = source_commit()
        rows = []
        for t in selected:
            res = run_episodes(ExpertPolicy(task_info(t)["n_arms"]), t, tilts=(0.0, 15.0, 30.0),
                               episodes=args.check_experts, seed=0, env_kwargs={"point_cloud": False}, progress=False)
            if args.records:
                from pathlib import Path

                from sdp.workflows.results import chance_record, write_record

                write_record(Path(args.records) / f"{t}.json", chance_record(t, "expert", res, 0, commit=commit,
                                                                             kind="expert"))
            rates = [r["success_rate"] for r in res["results"]]
            steps = [r["mean_steps"] for r in res["results"]]
            rows.append((t, rates, steps))
            print(f"{t:<12} expert success " + " / ".join(f"{100 * r:5.1f} %" for r in rates)
                  + "  at tilt 0 / 15 / 30;  mean steps " + " / ".join(f"{s:.0f}" for s in steps), flush=True)
    if args.pictures:
        from sdp.rollouts.recording import task_picture

        for t in selected:
            path = task_picture(t, args.pictures, tilt_deg=args.tilt, seed=args.seed)
            print(f"wrote {path}")
    return 0
