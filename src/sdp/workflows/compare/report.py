"""Reporting a comparison: the paper-style Markdown table, the success-vs-tilt plot and the results page."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sdp._plot import pyplot, save_figure

from .plan import CompareConfig, Plan

__all__ = ["aggregate", "results_table", "plot_results", "steps_text", "report_markdown"]


def aggregate(records: Sequence[dict[str, Any]]) -> dict[tuple[str, str, float], float]:
    """Mean success rate over seeds per ``(label, task, tilt_deg)``."""
    acc: dict[tuple[str, str, float], list[float]] = {}
    for r in records:
        acc.setdefault((r["label"], r["task"], float(r["tilt_deg"])), []).append(float(r["success_rate"]))
    return {k: sum(v) / len(v) for k, v in acc.items()}


def _ordered(values: Sequence[Any]) -> list[Any]:
    return list(dict.fromkeys(values))


def results_table(records: Sequence[dict[str, Any]], labels: Sequence[str] | None = None,
                  tasks: Sequence[str] | None = None, tilts: Sequence[float] | None = None,
                  intervals: bool = False) -> str:
    """Markdown table like the paper's: one row per label, success rate (%) per task and tilt, then the task average.

    Cells without a record read ``-``; the best value of each column is bold (ties: all of them; none where every
    value is the same). ``intervals``: each task cell also gives the 95 % Wilson interval of the successes over all
    episodes of its records (``"63 [49-75]"``).
    """
    from sdp.envs.seeds import seed_range
    from sdp.stats import wilson_interval

    ranges = sorted({seed_range(r["seed"]) for r in records if "seed" in r})
    if len(ranges) > 1:
        raise ValueError(f"the records mix the {' and '.join(ranges)} seed ranges: a table compares one range")
    mean = aggregate(records)
    counts: dict[tuple[str, str, float], list[int]] = {}
    for r in records:
        if "successes" in r and "episodes" in r:
            c = counts.setdefault((r["label"], r["task"], float(r["tilt_deg"])), [0, 0])
            c[0] += int(r["successes"])
            c[1] += int(r["episodes"])
    labels = list(labels or _ordered([r["label"] for r in records]))
    tasks = list(tasks or _ordered([r["task"] for r in records]))
    tilts = [float(t) for t in (tilts or sorted({float(r["tilt_deg"]) for r in records}))]
    groups = [(task, [mean.get((lab, task, t)) for lab in labels for t in tilts]) for task in tasks]
    if len(tasks) > 1:
        avg = []
        for lab in labels:
            for t in tilts:
                vals = [mean.get((lab, task, t)) for task in tasks]
                avg.append(None if any(v is None for v in vals) else sum(vals) / len(vals))
        groups.append(("average", avg))
    n = len(tilts)
    columns: list[list[float | None]] = []  # per (group, tilt): the labels' values
    keys: list[tuple[str, float]] = []
    for g, flat in groups:
        for j in range(n):
            columns.append([flat[i * n + j] for i in range(len(labels))])
            keys.append((g, tilts[j]))
    head = "| policy | " + " | ".join(f"{g} {t:g}°" for g, _ in groups for t in tilts) + " |"
    rule = "|---|" + "---:|" * len(columns)
    rows = [head, rule]
    for i, lab in enumerate(labels):
        cells = []
        for col, (g, t) in zip(columns, keys):
            v = col[i]
            if v is None:
                cells.append("-")
                continue
            shown = [round(100 * x) for x in col if x is not None]
            text = f"{100 * v:.0f}"
            k, m = counts.get((lab, g, t), (0, 0))
            if intervals and m:
                lo, hi = wilson_interval(k, m)
                text += f" [{100 * lo:.0f}-{100 * hi:.0f}]"
            bold = len(set(shown)) > 1 and round(100 * v) == max(shown)  # no bold where every value ties
            cells.append(f"**{text}**" if bold else text)
        rows.append(f"| {lab} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def plot_results(records: Sequence[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """PNG: success rate (%) against tilt level, one panel per task (and the average), one line per label."""
    plt = pyplot()

    mean = aggregate(records)
    labels = _ordered([r["label"] for r in records])
    tasks = _ordered([r["task"] for r in records])
    tilts = sorted({float(r["tilt_deg"]) for r in records})
    panels = tasks + (["average"] if len(tasks) > 1 else [])
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.4), dpi=120, squeeze=False)
    for ax, panel in zip(axes[0], panels):
        for lab in labels:
            pts = []
            for t in tilts:
                vals = [mean.get((lab, task, t)) for task in (tasks if panel == "average" else [panel])]
                if all(v is not None for v in vals):
                    pts.append((t, 100 * sum(vals) / len(vals)))
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=lab)
        ax.set_title(panel)
        ax.set_xlabel("tilt level (degrees)")
        ax.set_xticks(tilts)
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success rate (%)")
    axes[0][-1].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def steps_text(config: CompareConfig, plan: Plan) -> str:
    if not plan.steps_per_policy:
        return f"{plan.steps} steps"
    each = ", ".join(f"{s.label} {plan.steps_for(s.label)}" for s in config.specs)
    return f"about {config.train_minutes:g} min per run (steps: {each})"


def report_markdown(config: CompareConfig, records: list[dict[str, Any]], plan: Plan,
                    costs: dict[str, dict[str, float]], seconds: float, table: str) -> str:
    lines = ["# Policy comparison", ""]
    if config.command:
        lines += ["Command:", "", "```", config.command, "```", ""]
    lines += [f"Wall time: {seconds / 60:.1f} min (collection, measuring, training and evaluation). "
              f"Demos: {config.demos} per task at tilt level {config.demo_tilt:g} (tables tilted within "
              f"±{config.demo_tilt:g}°), the same files for every policy. Training: {steps_text(config, plan)}, batch "
              f"{config.batch_size}, lr {config.lr:g}, seeds {list(config.seeds)}, "
              f"preset {config.preset or 'defaults'}. Evaluation: {plan.episodes} episodes per task and tilt level "
              f"from seed {config.eval_seed} (the same scenes for every policy). Torch threads: "
              f"{config.threads or 'default'}.", "",
              "Success rate (%), mean over training seeds; best of each column in bold:", "", table, ""]
    info = ["| policy | parameters | train step (ms) | chunk, batch 1 (ms) | steps | train time per run (min) |",
            "|---|---:|---:|---:|---:|---:|"]
    for spec in config.specs:
        c = costs.get(spec.label, {})
        runs = [r["train_s"] for r in records if r["label"] == spec.label and r["tilt_deg"] == config.tilts[0]]
        t_run = sum(runs) / len(runs) / 60 if runs else 0.0
        cells = [f"{c['params'] / 1e6:.2f} M" if "params" in c else "-",
                 *(f"{1e3 * c[k]:.0f}" if k in c else "-" for k in ("step_s", "chunk1_s")),
                 str(plan.steps_for(spec.label)), f"{t_run:.1f}" if runs else "-"]
        info.append(f"| {spec.label} | " + " | ".join(cells) + " |")
    lines += ["Cost per policy on this machine (measured before training):", "", *info, ""]
    if plan.notes:
        lines += ["Plan notes: " + "; ".join(plan.notes), ""]
    return "\n".join(lines)


