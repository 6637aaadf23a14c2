"""A run's learning curves: offline action metrics on the validation split and closed-loop success, against steps.

Reads ``RUN_DIR/offline_metrics.json`` (written by the training loop with ``val_demos > 0``) and
``RUN_DIR/eval/during_training.json`` (with ``eval_task`` and ``eval_every``) and draws one PNG,
``RUN_DIR/learning_curves.png``: training and validation loss, position and rotation error, gripper agreement and
success rate per tilt level (with 95 % Wilson intervals), each against the training step.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sdp._plot import interval_error_bars, pyplot, save_figure
from sdp.stats import wilson_interval

__all__ = ["OFFLINE_METRICS_FILE", "CURVES_FILE", "load_curves", "plot_learning_curves"]

OFFLINE_METRICS_FILE = "offline_metrics.json"
CURVES_FILE = "learning_curves.png"


def _read(path: Path) -> list[dict[str, Any]]:
    return json.loads(path.read_text()) if path.is_file() else []


def load_curves(run_dir: str | Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """``(offline records, closed-loop records)`` of a run folder (empty lists where a file is missing)."""
    run = Path(run_dir)
    return _read(run / OFFLINE_METRICS_FILE), _read(run / "eval" / "during_training.json")


def plot_learning_curves(run_dir: str | Path, path: str | Path | None = None) -> Path | None:
    """Draw the run's curves into ``path`` (default ``RUN_DIR/learning_curves.png``); ``None`` if there is nothing."""
    offline, closed = load_curves(run_dir)
    if not offline and not closed:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, 5, figsize=(17, 3.2), dpi=110)
    steps = [r["train_step"] for r in offline]
    ax = axes[0]
    ax.plot(steps, [r.get("loss") for r in offline], marker=".", label="validation")
    train = [(r["train_step"], r["train_loss"]) for r in offline if r.get("train_loss") is not None]
    if train:
        ax.plot(*zip(*train), marker=".", label="training (last log window)")
    ax.set_yscale("log")
    ax.set_title("denoising loss")
    ax.legend(fontsize=7)
    for ax, key, title in ((axes[1], "position_cm", "position error (cm)"),
                           (axes[2], "rotation_deg", "rotation error (deg)"),
                           (axes[3], "gripper_agreement", "gripper agreement (%)")):
        scale = 100.0 if key == "gripper_agreement" else 1.0
        ax.plot(steps, [scale * r[key] for r in offline], marker=".")
        ax.set_title(f"{title}, executed steps")
    ax = axes[4]
    for tilt in sorted({r["tilt_deg"] for r in closed}):
        rows = sorted((r["train_step"], r["successes"], r["episodes"]) for r in closed if r["tilt_deg"] == tilt)
        x = [s for s, _, _ in rows]
        y = [100.0 * k / n for _, k, n in rows]
        ci = [wilson_interval(k, n) for _, k, n in rows]
        ax.errorbar(x, y, yerr=interval_error_bars(y, ci), marker="o", capsize=3, label=f"tilt {tilt:g}")
    ax.set_ylim(-2, 102)
    ax.set_title("closed-loop success (%)")
    if closed:
        ax.legend(fontsize=7)
    for ax in axes:
        ax.set_xlabel("training step")
        ax.grid(alpha=0.3)
    fig.suptitle(Path(run_dir).name, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path or Path(run_dir) / CURVES_FILE)
