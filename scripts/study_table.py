"""Print a markdown table of trained runs for docs/learning.md: settings, offline metrics, success, CPU time.

    python scripts/study_table.py RUN_DIR [RUN_DIR ...] --task lift [--tilts 0 15 30] [--tag _binary_gripper-True]
                                  [--plot curves.png] [--labels A B ...]

Reads, per run: ``train_config.json`` (policy overrides, steps, batch, lr), ``train_summary.json`` (CPU seconds of
training), the last record of ``offline_metrics.json`` (validation split) and the evaluation records
``eval/{task}_tilt{T}{tag}.json`` written by ``sdp eval`` (``tag`` as ``sdp eval --set`` names them).
``--plot`` also draws the validation curves of all runs (position, rotation, gripper agreement against steps).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sdp.stats import format_rate


def _load(path: Path):
    return json.loads(path.read_text()) if path.is_file() else None


def row(run: Path, task: str, tilts: list[float], tag: str) -> list[str]:
    cfg = _load(run / "train_config.json") or {}
    summary = _load(run / "train_summary.json") or {}
    offline = (_load(run / "offline_metrics.json") or [None])[-1]
    settings = ", ".join(f"{k}={v}" for k, v in sorted(cfg.get("policy_overrides", {}).items())) or "preset"
    train = f"{cfg.get('steps')} x {cfg.get('batch_size')}, lr {cfg.get('lr')}"
    cells = [run.name, settings, train]
    if offline and offline["train_step"] != cfg.get("steps"):
        cells[2] += f" (stopped at {offline['train_step']})"
    if offline:
        cells += [f"{offline['position_cm']:.2f}", f"{offline['rotation_deg']:.1f}",
                  f"{100 * offline['gripper_agreement']:.0f}"]
    else:
        cells += ["-", "-", "-"]
    for t in tilts:
        rec = _load(run / "eval" / f"{task}_tilt{float(t):g}{tag}.json")
        cells.append(format_rate(rec["successes"], rec["episodes"]) + f" (n={rec['episodes']})" if rec else "-")
    cells.append(f"{summary['cpu_s'] / 60:.0f}" if "cpu_s" in summary else "-")
    return cells


def plot(runs: list[Path], labels: list[str], path: Path) -> None:
    from sdp._plot import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.4), dpi=110)
    keys = (("position_cm", "position error (cm)", 1.0), ("rotation_deg", "rotation error (deg)", 1.0),
            ("gripper_agreement", "gripper agreement (%)", 100.0))
    for run, label in zip(runs, labels):
        recs = _load(run / "offline_metrics.json") or []
        for ax, (k, _, scale) in zip(axes, keys):
            ax.plot([r["train_step"] for r in recs], [scale * r[k] for r in recs], marker=".", label=label)
    for ax, (_, title, _) in zip(axes, keys):
        ax.set_title(f"{title}, validation, executed steps", fontsize=9)
        ax.set_xlabel("training step")
        ax.grid(alpha=0.3)
    axes[0].set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--task", required=True)
    ap.add_argument("--tilts", type=float, nargs="+", default=[0.0, 30.0])
    ap.add_argument("--tag", default="", help="suffix of the evaluation records (sdp eval --set ...)")
    ap.add_argument("--plot", type=Path, help="PNG of the validation curves of all runs")
    ap.add_argument("--labels", nargs="+", help="legend labels of --plot (default: run folder names)")
    args = ap.parse_args()
    if args.plot:
        plot(args.runs, args.labels or [r.name for r in args.runs], args.plot)
    head = ["run", "settings", "steps x batch", "pos cm", "rot deg", "grip %",
            *[f"{args.task} {t:g} deg" for t in args.tilts], "train CPU min"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for run in args.runs:
        print("| " + " | ".join(row(run, args.task, args.tilts, args.tag)) + " |")


if __name__ == "__main__":
    main()
