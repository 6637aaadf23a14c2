"""The ``sdp`` command line: a thin layer that parses arguments and calls library functions.

Every module in this package that defines ``COMMAND``, ``HELP``, ``add_arguments(parser)`` and ``run(args)`` becomes a
subcommand; heavy imports belong inside ``run`` so that ``sdp --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

__all__ = ["main", "build_parser"]


def _command_modules():
    pkg = sys.modules[__name__]
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(mod, "COMMAND") and hasattr(mod, "run"):
            yield mod


def build_parser() -> argparse.ArgumentParser:
    from sdp import __version__

    parser = argparse.ArgumentParser(
        prog="sdp",
        description="Spherical Diffusion Policy: collect demonstrations, train, evaluate and benchmark "
                    "SE(3)-equivariant policies.",
    )
    parser.add_argument("--version", action="version", version=f"sdp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _command_modules():
        p = sub.add_parser(mod.COMMAND, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 0
    code = args._run(args)
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
