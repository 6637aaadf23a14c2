"""``sdp selfcheck``: print the equivariance error of every spherical layer (float64, random rotations)."""

COMMAND = "selfcheck"
HELP = "check the equivariance of every spherical layer and print a table"


def add_arguments(parser):
    parser.add_argument("--lmax", type=int, default=2, help="maximum degree L (default 2)")
    parser.add_argument("--channels", type=int, default=16, help="channels per layer (default 16)")
    parser.add_argument("--seed", type=int, default=0)


def run(args) -> int:
    from sdp.workflows.selfcheck import format_table, so3_layer_checks

    rows = so3_layer_checks(lmax=args.lmax, channels=args.channels, seed=args.seed)
    print(format_table(rows))
    failed = [r.name for r in rows if r.exact and not r.ok]
    if failed:
        print(f"FAILED: {', '.join(failed)}")
        return 1
    print("all exact layers equivariant to float64 precision; S2 activation error shrinks with the grid")
    return 0
