"""``sdp bench``: latency per action chunk, training-step time, memory, parameters and FLOPs of policies."""

COMMAND = "bench"
HELP = "benchmark policies (SDP vs baselines) in one run and print a table"


def add_arguments(parser):
    parser.add_argument("--policies", nargs="+", default=["sdp", "diffpo"], help="policy names (default: sdp diffpo)")
    parser.add_argument("--preset", default="cpu-small", help="config preset of every policy (default cpu-small)")
    parser.add_argument("--ddim-steps", nargs="+", type=int, default=[8, 16], help="DDIM steps K (default 8 16)")
    parser.add_argument("--batch", type=int, default=1, help="batch of the latency measurement (default 1)")
    parser.add_argument("--train-batch", type=int, default=32, help="batch of the training step (0 skips it)")
    parser.add_argument("--repeats", type=int, default=5, help="timed repetitions per measurement (median reported)")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("--malloc-tuning", action="store_true", help="raise glibc mmap/trim thresholds (mallopt) first")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides for every policy")
    parser.add_argument("--policy-set", nargs="*", default=[], metavar="POLICY:KEY=VALUE",
                        help="config overrides for one policy, e.g. diffpo:unet_dims=56,112,224")
    parser.add_argument("--match-params", action="store_true",
                        help="scale every other policy's unet_dims so its parameter count is closest to the first "
                             "policy's")
    parser.add_argument("--compile", default="no", metavar="BACKEND",
                        help="torch.compile backend of the training step's loss (inductor, aot_eager, ...; default no)")
    parser.add_argument("--mixed-precision", default="no", choices=("no", "bf16", "fp16"),
                        help="autocast dtype of the training step (default no)")
    parser.add_argument("--tf32", action="store_true", help="TF32 products and convolutions (NVIDIA GPUs)")
    parser.add_argument("--interleave", action="store_true",
                        help="measure the chunk latencies again round-robin over all rows (fair ratios on a busy "
                             "machine)")
    parser.add_argument("--profile", action="store_true",
                        help="instead of the table: where the time goes, per module, for one chunk (the first "
                             "--ddim-steps) and one training step (--train-batch), eager (sdp.workflows.profile)")
    parser.add_argument("--profile-depth", type=int, default=4, help="module levels of --profile (default 4)")
    parser.add_argument("--json", default=None, help="write results to this JSON file")


def _overrides(args) -> dict[str, dict[str, str]]:
    common = dict(kv.split("=", 1) for kv in args.set)
    out = {name: dict(common) for name in args.policies}
    for item in args.policy_set:
        name, _, kv = item.partition(":")
        if name not in out or "=" not in kv:
            raise SystemExit(f"--policy-set expects POLICY:KEY=VALUE with POLICY in {args.policies}, got {item!r}")
        key, value = kv.split("=", 1)
        out[name][key] = value
    return out


def _match_widths(args, overrides: dict[str, dict[str, str]]) -> None:
    """``--match-params``: set every later policy's ``unet_dims`` in ``overrides`` so that its parameter count
    matches the first policy's."""
    from sdp.policies import make_policy
    from sdp.workflows.speed import count_parameters, match_parameters

    first = args.policies[0]
    target = count_parameters(make_policy(first, preset=args.preset, **overrides[first]))
    for name in args.policies[1:]:
        base = make_policy(name, preset=args.preset, **overrides[name]).config
        if not hasattr(base, "unet_dims"):
            continue

        def build(dims, name=name):
            return make_policy(name, preset=args.preset, **{**overrides[name], "unet_dims": dims})

        dims = match_parameters(build, target, tuple(base.unet_dims), multiple=getattr(base, "n_groups", 1))
        overrides[name]["unet_dims"] = ",".join(map(str, dims))


def _profile(args, overrides: dict[str, dict[str, str]]) -> int:
    """``--profile``: the per-module tables of every policy (:mod:`sdp.workflows.profile`), and ``--json``."""
    import dataclasses
    import json
    from pathlib import Path

    import torch

    from sdp._atomic import atomic_write_bytes
    from sdp.policies import make_policy
    from sdp.workflows.profile import format_profile, profile_policy

    payload = {"threads": torch.get_num_threads(), "preset": args.preset, "profiles": {}}
    for name in args.policies:
        torch.manual_seed(0)
        policy = make_policy(name, preset=args.preset, **overrides[name])
        tables = profile_policy(policy, batch=args.batch, train_batch=args.train_batch, ddim_steps=args.ddim_steps[0],
                                depth=args.profile_depth, repeats=args.repeats, device=args.device)
        for kind, rows in tables.items():
            what = f"batch {args.batch}, DDIM {args.ddim_steps[0]}" if kind == "chunk" else f"batch {args.train_batch}"
            print(format_profile(rows, f"{name} ({args.preset}), {kind}, {what}, {torch.get_num_threads()} threads, "
                                       f"eager"))
            print()
        payload["profiles"][name] = {k: [dataclasses.asdict(r) for r in v] for k, v in tables.items()}
    if args.json:
        atomic_write_bytes(Path(args.json), json.dumps(payload, indent=2).encode())
        print(f"wrote {args.json}")
    return 0


def run(args) -> int:
    import json
    from pathlib import Path

    import torch

    from sdp._atomic import atomic_write_bytes
    from sdp.policies import make_policy
    from sdp.workflows.speed import benchmark_policy, format_results, interleaved_latency, load_average, tune_malloc

    if args.threads:
        torch.set_num_threads(args.threads)
    tuned = tune_malloc() if args.malloc_tuning else False
    overrides = _overrides(args)
    if args.match_params and len(args.policies) > 1:
        _match_widths(args, overrides)
    if args.profile:
        return _profile(args, overrides)
    load_start = load_average()
    results, runs = [], []
    for name in args.policies:
        for k in args.ddim_steps:
            torch.manual_seed(0)
            policy = make_policy(name, preset=args.preset, **overrides[name])
            r = benchmark_policy(policy, args.preset, ddim_steps=k, latency_batch=args.batch,
                                 train_batch=args.train_batch if k == args.ddim_steps[0] else 0,
                                 repeats=args.repeats, device=args.device, train_compile=args.compile,
                                 mixed_precision=args.mixed_precision, tf32_on=args.tf32)
            r.overrides = overrides[name]
            results.append(r)
            runs.append((policy, k))
    if args.interleave:
        for r, (wall, cpu) in zip(results, interleaved_latency(runs, args.repeats, args.batch, device=args.device)):
            r.chunk_latency_s, r.chunk_cpu_s, r.interleaved = wall, cpu, True
    load = (load_start, load_average())
    device = args.device if args.device != "cpu" else f"cpu ({torch.get_num_threads()} threads)"
    print(f"device: {device}; malloc tuning: {'on' if tuned else 'off'}; load average {load[0]:.2f} -> {load[1]:.2f}")
    print(format_results(results, reference="diffpo" if "diffpo" in args.policies else None))
    if args.json:
        payload = {"device": device, "threads": torch.get_num_threads(), "malloc_tuning": tuned, "load_avg": list(load),
                   "results": [r.to_dict() for r in results]}
        atomic_write_bytes(Path(args.json), json.dumps(payload, indent=2).encode())
        print(f"wrote {args.json}")
    return 0
