"""Before / after: ``sdp bench`` of an earlier commit and of this checkout, alternating, in one run on one machine.

    python benchmarks/bench_speedup.py                      # baseline: the commit before the speed work (issue 7)
    python benchmarks/bench_speedup.py --baseline HEAD~3 --rounds 3 -- --threads 2 --ddim-steps 8 16

The baseline's ``src`` is exported with ``git archive`` into a temporary folder and imported from there (no install,
the same virtual environment); every round runs the baseline and then the current code in separate processes, and the
table reports each measurement's median over the rounds and the speed-up ``before / after``. Arguments after ``--``
go to both ``sdp bench`` runs unchanged (both versions must accept them).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEFORE_ISSUE_7 = "7ec8d47"  # the last commit before the speed work (docs/performance.md)
FIELDS = ("chunk_latency_s", "train_step_s", "peak_mem_mb")


def export_src(rev: str, dest: Path) -> Path:
    """Write ``rev``'s ``src`` folder under ``dest`` and return the import path."""
    archive = dest / "src.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", "-o", str(archive), rev, "src"], check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(dest, filter="data")
    return dest / "src"


def run_bench(src: Path, bench_args: list[str], out: Path) -> list[dict]:
    env = {**os.environ, "PYTHONPATH": str(src)}
    code = "import sys; from sdp.cli import main; sys.exit(main(sys.argv[1:]))"
    subprocess.run([sys.executable, "-c", code, "bench", *bench_args, "--json", str(out)], env=env, check=True,
                   stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())["results"]


def key(r: dict) -> tuple:
    return r["policy"], r["preset"], r["batch"], r["ddim_steps"]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default=BEFORE_ISSUE_7,
                    help=f"git revision of the 'before' code (default {BEFORE_ISSUE_7})")
    ap.add_argument("--rounds", type=int, default=2, help="baseline/current alternations (median over rounds)")
    ap.add_argument("--json", default=None, help="write both result sets and the speed-ups here")
    args = ap.parse_args(argv)
    bench_args = extra or ["--policies", "sdp", "diffpo", "--ddim-steps", "8", "16"]

    runs: dict[str, list[list[dict]]] = {"before": [], "after": []}
    with tempfile.TemporaryDirectory(prefix="sdp_speedup_") as tmp:
        base_src = export_src(args.baseline, Path(tmp))
        for r in range(args.rounds):
            for label, src in (("before", base_src), ("after", ROOT / "src")):
                print(f"round {r + 1}/{args.rounds}: {label} "
                      f"({args.baseline if label == 'before' else 'this checkout'})", file=sys.stderr, flush=True)
                runs[label].append(run_bench(src, bench_args, Path(tmp) / f"{label}{r}.json"))

    def medians(label: str) -> dict[tuple, dict]:
        out: dict[tuple, dict] = {}
        for res in runs[label]:
            for row in res:
                d = out.setdefault(key(row), {f: [] for f in FIELDS} | {"params": row["params"]})
                for f in FIELDS:
                    if row.get(f) is not None:
                        d[f].append(row[f])
        return {k: {f: (statistics.median(v[f]) if v[f] else None) for f in FIELDS} | {"params": v["params"]}
                for k, v in out.items()}

    before, after = medians("before"), medians("after")
    rows = []
    print(f"\nbaseline {args.baseline} vs this checkout; sdp bench {' '.join(bench_args)}; "
          f"median of {args.rounds} rounds")
    print(f"{'policy':8} {'preset':10} {'B':>3} {'K':>3} | {'chunk before':>12} {'after':>9} {'x':>5} | "
          f"{'train before':>12} {'after':>9} {'x':>5} | {'mem MB before':>13} {'after':>7}")
    for k in after:
        b, a = before.get(k), after[k]
        if b is None:
            continue

        def ratio(f, b=b, a=a):
            return b[f] / a[f] if b[f] and a[f] else None

        def ms(v):
            return f"{1e3 * v:9.1f}" if v is not None else f"{'-':>9}"

        def x(v):
            return f"{v:5.2f}" if v is not None else f"{'-':>5}"

        print(f"{k[0]:8} {k[1]:10} {k[2]:>3} {k[3]:>3} | {ms(b['chunk_latency_s']):>12} {ms(a['chunk_latency_s'])} "
              f"{x(ratio('chunk_latency_s'))} | {ms(b['train_step_s']):>12} {ms(a['train_step_s'])} "
              f"{x(ratio('train_step_s'))} | {b['peak_mem_mb']:13.0f} {a['peak_mem_mb']:7.0f}")
        rows.append({"policy": k[0], "preset": k[1], "batch": k[2], "ddim_steps": k[3], "before": b, "after": a,
                     "chunk_speedup": ratio("chunk_latency_s"), "train_speedup": ratio("train_step_s")})
    print("times in ms; x = before / after (above 1: faster now)")
    if args.json:
        from sdp._atomic import atomic_write_bytes

        atomic_write_bytes(args.json, json.dumps({"baseline": args.baseline, "bench_args": bench_args,
                                                  "rounds": args.rounds, "rows": rows}, indent=2).encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
