"""Results as data: one JSON records file per evaluated run or measured control, and the tables made from them.

A records file (``kind`` ``"policy"`` or ``"chance"``, ``schema`` 1)::

    {"schema": 1, "kind": "policy", "label": "sdp (cpu-small)", "task": "lift", "rule": {...SuccessRule...},
     "run": {"policy", "preset", "policy_config": {...every field...}, "train_config": {...}, "train_seed", "steps",
             "cpu_minutes", "wall_minutes", "parameters", "train_commit", "demos": [{"path", "sha256", "demos"}],
             "remake": "sdp train ..."},
     "eval": {"commit", "time", "seed", "seed_range", "inference": {...}},
     "levels": [{"tilt_level_deg": 0.0, "episodes": [{"seed", "success", "success_hold1", "success_step",
                 "first_check_step", "steps", "tilt_deg", "tilt_axis_deg", "phases"}, ...]}, ...]}

A chance file has ``"control"`` instead of ``"run"``. Counts, rates and intervals are never stored: every table
computes them from the episodes. Weights and videos stay out of git; ``run.remake`` says how to remake them.

:func:`render_table` turns a folder of records (``results/NAME/``) into a Markdown table, :func:`regenerate` rewrites
every ``<!-- results:NAME -->`` ... ``<!-- /results:NAME -->`` block of the given documents from the records
(``sdp results``; ``--check`` only compares, for the test that keeps docs and records equal).
"""

from __future__ import annotations

import json
import os
import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sdp._atomic import atomic_write_bytes
from sdp._plot import interval_error_bars, pyplot, save_figure
from sdp._provenance import file_sha256, source_commit
from sdp.envs.seeds import check_seeds
from sdp.envs.success import DEFAULT_RULE, SuccessRule
from sdp.stats import format_rate, wilson_interval

__all__ = ["SCHEMA", "results_dir", "run_facts", "policy_record", "chance_record", "write_record", "load_records",
           "level_counts", "chance_upper_bounds", "render_table", "render_chance", "render_failures", "render_block",
           "plot_table", "plot_success_vs_tilt", "realtime_record", "render_realtime", "KINDS",
           "regenerate", "EPISODE_FIELDS", "training_curve", "evaluated_step", "render_curves"]

SCHEMA = 1
EPISODE_FIELDS = ("seed", "success", "success_hold1", "success_step", "first_check_step", "steps", "tilt_deg",
                  "tilt_axis_deg", "phases")
_BLOCK = re.compile(r"(<!-- results:(?P<name>[\w./:-]+) -->\n)(?P<body>.*?)(<!-- /results:(?P=name) -->)", re.S)


def results_dir() -> Path | None:
    """The records folder: ``$SDP_RESULTS``, else ``results/`` of the source checkout this package runs from (``None``
    when neither exists, as in an installed wheel)."""
    env = os.environ.get("SDP_RESULTS")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[3] / "results"
    return here if here.is_dir() else None


# ---- writing ---------------------------------------------------------------------------------------------------------
def _json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def run_facts(run_dir: str | Path) -> dict[str, Any]:
    """What a policy record says of its training run: configs, seed, steps, CPU minutes, commit, demos and hashes."""
    run_dir = Path(run_dir)
    train = _json(run_dir / "train_config.json")
    policy_cfg = _json(run_dir / "policy" / "config.json")
    summary = _json(run_dir / "train_summary.json")
    demos = []
    for p in train.get("data", []):
        path = Path(p) if Path(p).is_absolute() else (Path.cwd() / p)
        if not path.is_file():
            path = run_dir.parent / p
        entry = {"path": str(p)}
        if path.is_file():
            import h5py

            entry["sha256"] = file_sha256(path)
            with h5py.File(path, "r") as f:
                entry["demos"] = sum(1 for k in f["data"] if k.startswith("demo_"))
                entry["env_args"] = json.loads(f["data"].attrs.get("env_args", "{}"))
        demos.append(entry)
    overrides = " ".join(f"--set {k}={v}" for k, v in sorted(train.get("policy_overrides", {}).items()))
    remake = (f"sdp train --data {' '.join(train.get('data', []))} --policy {train.get('policy')}"
              + (f" --preset {train['preset']}" if train.get("preset") else "")
              + f" --steps {train.get('steps')} --batch-size {train.get('batch_size')} --lr {train.get('lr')}"
              + f" --seed {train.get('seed')} --threads {train.get('threads') or 1}"
              + (f" {overrides}" if overrides else ""))
    return {"policy": train.get("policy", policy_cfg.get("name")), "preset": train.get("preset"),
            "policy_config": policy_cfg, "train_config": train, "train_seed": train.get("seed"),
            "steps": summary.get("steps", train.get("steps")),
            "cpu_minutes": round(summary["cpu_s"] / 60.0, 2) if "cpu_s" in summary else None,
            "wall_minutes": round(summary["wall_s"] / 60.0, 2) if "wall_s" in summary else None,
            "train_commit": summary.get("commit", "not recorded"), "demos": demos, "remake": remake}


def _levels(records: Sequence[dict]) -> list[dict]:
    levels = []
    for r in records:
        eps = r.get("per_episode")
        if not eps:
            raise ValueError(f"record of {r.get('task')} at tilt {r.get('tilt_deg')} has no per-episode results")
        levels.append({"tilt_level_deg": float(r["tilt_deg"]),
                       "episodes": [{k: e.get(k) for k in EPISODE_FIELDS} for e in eps]})
    return levels


def _eval_facts(seed: int, n: int, inference: dict | None, commit: str | None) -> dict:
    return {"commit": commit or source_commit(), "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "seed": int(seed),
            "seed_range": check_seeds(seed, n), "inference": dict(inference or {})}


def best_step(run_dir: str | Path) -> int | None:
    """The training step whose evaluation during training (``eval/during_training.json``, tuning seeds) had the
    highest mean success over its tilt levels, the first of equals: the step ``policy_best/`` was saved at."""
    evals = _json(Path(run_dir) / "eval" / "during_training.json")
    by_step: dict[int, list[float]] = {}
    for r in evals if isinstance(evals, list) else []:
        by_step.setdefault(int(r["train_step"]), []).append(float(r["success_rate"]))
    if not by_step:
        return None
    return max(sorted(by_step), key=lambda k: (sum(by_step[k]) / len(by_step[k]), -k))


def training_curve(run_dir: str | Path) -> list[dict] | None:
    """The run's closed-loop evaluations during training (``eval/during_training.json``, tuning seeds): per training
    step and tilt level, ``successes`` of ``episodes`` from episode seed ``seed``; ``None`` when it had none."""
    evals = _json(Path(run_dir) / "eval" / "during_training.json")
    points = [{"train_step": int(r["train_step"]), "tilt_deg": float(r["tilt_deg"]), "successes": int(r["successes"]),
               "episodes": int(r["episodes"]), "seed": r.get("seed")}
              for r in (evals if isinstance(evals, list) else []) if "successes" in r and "episodes" in r]
    return points or None


def policy_record(run_dir: str | Path, task: str, records: Sequence[dict], label: str | None = None,
                  rule: SuccessRule = DEFAULT_RULE, inference: dict | None = None,
                  parameters: int | None = None, commit: str | None = None,
                  policy_subdir: str = "policy") -> dict[str, Any]:
    """The records file of one evaluated run (``records``: :func:`sdp.rollouts.records.evaluate_policy`'s output;
    ``commit``: of the code that ran the evaluation, taken before it started; default: now). ``policy_subdir``: the
    saved policy evaluated; another than ``policy`` (the end of training) is named in the run facts, with the training
    step of ``policy_best`` (:func:`best_step`)."""
    run = run_facts(run_dir)
    run["parameters"] = parameters
    if policy_subdir != "policy":
        run["policy_dir"] = policy_subdir
        if policy_subdir == "policy_best":
            run["selected_step"] = best_step(run_dir)
    n = max(len(r.get("per_episode", [])) for r in records)
    out = {"schema": SCHEMA, "kind": "policy", "label": label or f"{run['policy']} ({run['preset'] or 'default'})",
           "task": task, "rule": rule.to_dict(), "run": run,
           "eval": _eval_facts(int(records[0]["seed"]), n, inference, commit), "levels": _levels(records)}
    curve = training_curve(run_dir)
    if curve:
        out["curve"] = curve
    return out


def chance_record(task: str, control: str, result: dict, seed: int, rule: SuccessRule = DEFAULT_RULE,
                  commit: str | None = None, kind: str = "chance") -> dict:
    """The records file of one scripted control (``result``: :func:`sdp.rollouts.runner.run_episodes`'s output);
    ``kind="expert"`` for the task's own expert (``sdp tasks --check-experts N --records DIR``), which is no chance
    level."""
    from sdp.rollouts.records import records_from_result

    tilts = [r["tilt_deg"] for r in result["results"]]
    n = max(r["episodes"] for r in result["results"])
    recs = records_from_result(result, task, tilts, n, seed)
    return {"schema": SCHEMA, "kind": kind, "label": f"{kind}: {control}", "task": task, "control": control,
            "rule": rule.to_dict(), "eval": _eval_facts(seed, n, None, commit), "levels": _levels(recs)}


def realtime_record(run_dir: str | Path, task: str, tilt_deg: float, seed: int, rows: Sequence[dict],
                    label: str, rule: SuccessRule = DEFAULT_RULE, commit: str | None = None) -> dict:
    """The records file of a wall-clock comparison of client modes (``benchmarks/bench_async_inference.py``): per
    row its ``mode``, ``ddim_steps``, ``round_trip_ms`` and the per-episode results of
    :func:`sdp.workflows.realtime.realtime_episodes` (``episodes``: seed, success, ticks, policy actions, held
    ticks, seconds)."""
    n = max(len(r["episodes"]) for r in rows)
    return {"schema": SCHEMA, "kind": "realtime", "label": label, "task": task, "tilt_level_deg": float(tilt_deg),
            "rule": rule.to_dict(), "run": run_facts(run_dir), "eval": _eval_facts(seed, n, None, commit),
            "rows": [dict(r) for r in rows]}


def write_record(path: str | Path, record: dict) -> Path:
    """Write a records file atomically (a crash leaves the old file or the new one, never half of one)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(record, indent=1, sort_keys=False) + "\n").encode())
    os.chmod(path, 0o644)  # a records file is for everyone to read (the temporary file it came from was private)
    return path


# ---- reading ---------------------------------------------------------------------------------------------------------
KINDS = ("policy", "chance", "realtime", "expert")


def load_records(folder: str | Path) -> list[dict]:
    """Every records file (``*.json`` of ``schema`` 1, kind one of :data:`KINDS`) under ``folder``, sorted by path;
    raises on anything else."""
    out = []
    for p in sorted(Path(folder).rglob("*.json")):
        rec = json.loads(p.read_text())
        if rec.get("schema") != SCHEMA or rec.get("kind") not in KINDS:
            raise ValueError(f"{p}: not a records file of schema {SCHEMA} (kind {', '.join(KINDS)})")
        rec["_path"] = str(p)
        out.append(rec)
    return out


def level_counts(level: dict, hold1: bool = False) -> tuple[int, int]:
    """``(successes, episodes)`` of one tilt level of a record, under its rule or (``hold1``) the instantaneous test."""
    eps = level["episodes"]
    key = "success_hold1" if hold1 else "success"
    return sum(bool(e[key]) for e in eps), len(eps)


def _cell(level: dict | None, hold1: bool = False) -> str:
    """``"62% [48-74] (50)"``: the level's rate, its 95 % interval and its episodes (``"-"`` for no level)."""
    if level is None:
        return "-"
    k, n = level_counts(level, hold1)
    return f"{format_rate(k, n)} ({n})"


def chance_upper_bounds(task: str, folder: str | Path | None = None) -> dict[float, float]:
    """``{tilt level: upper bound}`` of the chance level of ``task``: over the controls measured in the chance records
    (``folder``, default ``results_dir()/chance``), the highest upper end of the 95 % Wilson interval. ``{}`` when the
    task has no chance records."""
    if folder is None:
        base = results_dir()
        if base is None:
            return {}
        folder = base / "chance"
    if not Path(folder).is_dir():
        return {}
    out: dict[float, float] = {}
    for rec in load_records(folder):
        if rec["kind"] != "chance" or rec["task"] != task:
            continue
        for lv in rec["levels"]:
            hi = wilson_interval(*level_counts(lv))[1]
            t = float(lv["tilt_level_deg"])
            out[t] = max(out.get(t, 0.0), hi)
    return dict(sorted(out.items()))


def _rule_of(record: dict) -> SuccessRule:
    """The success rule a record was measured under."""
    return SuccessRule(**{k: record["rule"][k] for k in ("hold_steps", "supported")})


def _check_mix(records: Sequence[dict]) -> None:
    """A table's records must share the seed range, the episode seeds and the rule of each task (else: refuse)."""
    ranges = {r["eval"]["seed_range"] for r in records if r["kind"] in ("policy", "realtime")}
    if len(ranges) > 1:
        raise ValueError(f"the records mix seed ranges {sorted(ranges)}: "
                         + ", ".join(f"{r['_path']}: {r['eval']['seed_range']}" for r in records))
    rules = {json.dumps(r["rule"], sort_keys=True) for r in records}
    if len(rules) > 1:
        raise ValueError(f"the records mix success rules: {sorted(rules)}")


def _fmt_minutes(v) -> str:
    return "-" if v is None else f"{v:.1f}"


def render_table(folder: str | Path, chance_folder: str | Path | None = None, hold1: bool = False,
                 shown_as: str | None = None) -> str:
    """Markdown table of the policy records under ``folder``: one row per record (sorted by task, label and training
    seed), one column per tilt level of the record's task: successes under the rule (or ``hold1``), the rate and its
    95 % interval; then a chance row per task (the highest interval upper bound over the controls). ``shown_as``: the
    folder's name in the note under the table (default: ``folder`` as given)."""
    recs = [r for r in load_records(folder) if r["kind"] == "policy"]
    if not recs:
        raise ValueError(f"{folder}: no policy records")
    _check_mix(recs)
    tilts = sorted({float(lv["tilt_level_deg"]) for r in recs for lv in r["levels"]})
    head = ("| task | policy | parameters | train seed | steps | CPU min | " + " | ".join(f"tilt {t:g}" for t in tilts)
            + " |")
    lines = [head, "|" + "---|" * 6 + "---|" * len(tilts)]
    recs.sort(key=lambda r: (r["task"], r["label"], r["run"].get("train_seed") or 0))
    for r in recs:
        by = {float(lv["tilt_level_deg"]): lv for lv in r["levels"]}
        cells = [_cell(by.get(t), hold1) for t in tilts]
        run = r["run"]
        params = run.get("parameters")
        steps = (f"{run['selected_step']} of {run.get('steps')} (best)" if run.get("selected_step") is not None
                 else run.get("steps"))
        lines.append(f"| {r['task']} | {r['label']} | {'-' if params is None else f'{params / 1e6:.2f} M'} | "
                     f"{run.get('train_seed')} | {steps} | {_fmt_minutes(run.get('cpu_minutes'))} | "
                     + " | ".join(cells) + " |")
    if not hold1:
        for task in sorted({r["task"] for r in recs}):
            bounds = chance_upper_bounds(task, chance_folder)
            if bounds:
                cells = [f"<= {100 * bounds[t]:.0f}%" if t in bounds else "-" for t in tilts]
                lines.append(f"| {task} | chance (best control, 95 % upper bound) | | | | | " + " | ".join(cells)
                             + " |")
    rule = _rule_of(recs[0])
    first = recs[0]["eval"]
    note = (f"\nRule: {'the instantaneous check at any step (hold-1)' if hold1 else rule.describe()}. Cells: success "
            f"rate [95 % Wilson interval] (episodes). Episode seeds from {first['seed']} ({first['seed_range']} "
            f"range). Records: `{shown_as or Path(folder).as_posix()}/`.\n")
    return "\n".join(lines) + "\n" + note


def render_chance(folder: str | Path, shown_as: str | None = None, kind: str = "chance") -> str:
    """Markdown table of the chance records (or ``kind="expert"``: the experts' records) under ``folder``: one row per
    task and control, successes per tilt level under the rule, with the 95 % interval."""
    recs = [r for r in load_records(folder) if r["kind"] == kind]
    if not recs:
        raise ValueError(f"{folder}: no {kind} records")
    tilts = sorted({float(lv["tilt_level_deg"]) for r in recs for lv in r["levels"]})
    lines = ["| task | control | " + " | ".join(f"tilt {t:g}" for t in tilts) + " | hold-1 (any level) |",
             "|---|---|" + "---|" * (len(tilts) + 1)]
    for r in sorted(recs, key=lambda r: (r["task"], r["control"])):
        by = {float(lv["tilt_level_deg"]): lv for lv in r["levels"]}
        cells = [_cell(by.get(t)) for t in tilts]
        counts = [level_counts(lv, hold1=True) for lv in r["levels"]]
        k1, n1 = sum(k for k, _ in counts), sum(n for _, n in counts)
        lines.append(f"| {r['task']} | {r['control']} | " + " | ".join(cells) + f" | {format_rate(k1, n1)} |")
    rule = _rule_of(recs[0])
    return ("\n".join(lines) + f"\n\nRule: {rule.describe()}. Episode seeds from {recs[0]['eval']['seed']}. "
            f"Records: `{shown_as or Path(folder).as_posix()}/`.\n")


def _policy_records(folder: str | Path, need: str | None = None) -> list[dict]:
    """The policy records under ``folder`` (those with the key ``need``, if given), sorted by task, label and
    training seed; raises when there are none."""
    recs = sorted((r for r in load_records(folder) if r["kind"] == "policy" and (need is None or r.get(need))),
                  key=lambda r: (r["task"], r["label"], r["run"].get("train_seed") or 0))
    if not recs:
        raise ValueError(f"{folder}: no policy records" + (f" with a {need!r}" if need else ""))
    return recs


def render_failures(folder: str | Path, shown_as: str | None = None) -> str:
    """Markdown table of the failed episodes of every policy record under ``folder``, per tilt level, grouped by the
    task's phases they reached (``grasped, lifted: 2`` = two failures that grasped and lifted but never held the rule's
    success; ``none`` = no phase reached), and how many failures passed the instantaneous check (hold-1)."""
    recs = _policy_records(folder)
    lines = ["| task | policy | train seed | tilt | failures | by phases reached | of them hold-1 |",
             "|---|---|---|---|---|---|---|"]
    for r in recs:
        for lv in r["levels"]:
            fails = [e for e in lv["episodes"] if not e["success"]]
            groups: dict[str, int] = {}
            for e in fails:
                key = ", ".join(e.get("phases") or []) or "none"
                groups[key] = groups.get(key, 0) + 1
            by = "; ".join(f"{k}: {v}" for k, v in sorted(groups.items(), key=lambda kv: (-kv[1], kv[0]))) or "-"
            lines.append(f"| {r['task']} | {r['label']} | {r['run'].get('train_seed')} | {lv['tilt_level_deg']:g} | "
                         f"{len(fails)} of {len(lv['episodes'])} | {by} | "
                         f"{sum(bool(e['success_hold1']) for e in fails)} |")
    return "\n".join(lines) + f"\n\nRecords: `{shown_as or Path(folder).as_posix()}/`.\n"


def evaluated_step(record: dict) -> int | None:
    """The training step of the saved policy a policy record evaluated: ``policy_best``'s selected step, else the
    last step."""
    run = record["run"]
    return run.get("selected_step") if run.get("policy_dir") == "policy_best" else run.get("steps")


def render_curves(folder: str | Path, shown_as: str | None = None) -> str:
    """Markdown table of the training curves of the policy records under ``folder`` that have one (``curve``: the
    closed-loop evaluations during training, on tuning seeds): per record and tilt level, successes of episodes at
    each evaluated step, the step of the policy the record evaluated on the evaluation seeds in bold."""
    recs = _policy_records(folder, need="curve")
    lines = ["| task | policy | train seed | tilt | successes by training step (tuning seeds) |",
             "|---|---|---|---|---|"]
    for r in recs:
        chosen = evaluated_step(r)
        for tilt in sorted({c["tilt_deg"] for c in r["curve"]}):
            points = sorted((c for c in r["curve"] if c["tilt_deg"] == tilt), key=lambda c: c["train_step"])
            cells = [(f"**{c['train_step']}: {c['successes']}/{c['episodes']}**" if c["train_step"] == chosen
                      else f"{c['train_step']}: {c['successes']}/{c['episodes']}") for c in points]
            lines.append(f"| {r['task']} | {r['label']} | {r['run'].get('train_seed')} | {tilt:g} | "
                         f"{', '.join(cells)} |")
    seeds = sorted({c.get("seed") for r in recs for c in r["curve"] if c.get("seed") is not None})
    return ("\n".join(lines) + f"\n\nIn bold: the step of the policy evaluated on the evaluation seeds. Episode seeds "
            f"from {seeds[0] if seeds else '?'} (tuning range). Records: `{shown_as or Path(folder).as_posix()}/`.\n")


def render_realtime(folder: str | Path, shown_as: str | None = None) -> str:
    """Markdown table of the realtime records under ``folder``: one row per client mode and DDIM step count, success
    under the rule with its 95 % interval, policy actions per second of episode time, the share of ticks held."""
    recs = [r for r in load_records(folder) if r["kind"] == "realtime"]
    if not recs:
        raise ValueError(f"{folder}: no realtime records")
    _check_mix(recs)
    lines = ["| task | policy | DDIM steps | round trip (ms) | client | success | policy actions / s | ticks held |",
             "|---|---|---|---|---|---|---|---|"]
    for r in sorted(recs, key=lambda r: (r["task"], r["label"])):
        for row in sorted(r["rows"], key=lambda w: w["ddim_steps"]):
            eps = row["episodes"]
            k, n = sum(bool(e["success"]) for e in eps), len(eps)
            seconds = sum(e["seconds"] for e in eps)
            rate = sum(e["policy_actions"] for e in eps) / seconds if seconds else 0.0
            held = sum(e["held"] for e in eps) / max(1, sum(e["ticks"] for e in eps))
            lines.append(f"| {r['task']} | {r['label']} | {row['ddim_steps']} | {row['round_trip_ms']:.0f} | "
                         f"{row['mode']} | {k}/{n} = {format_rate(k, n)} | {rate:.1f} | {100 * held:.0f} % |")
    rule = _rule_of(recs[0]).describe()
    seeds = ", ".join(sorted({f"{r['eval']['seed_range']} range from {r['eval']['seed']}" for r in recs}))
    lines += ["", f"Rule: {rule}. Episode seeds: {seeds}. Records: `{shown_as or Path(folder).as_posix()}/`."]
    return "\n".join(lines) + "\n"


def render_block(name: str, root: str | Path) -> str:
    """The generated text of block ``name``: ``chance`` (the chance table), ``experts`` (the experts' success),
    ``NAME`` (the table of ``results/NAME``),
    ``NAME:hold1`` (the same under the instantaneous test), ``NAME:failures`` (the failed episodes by phase),
    ``NAME:curves`` (success on tuning seeds during training) or ``NAME:realtime`` (the wall-clock comparison of
    client modes)."""
    root = Path(root)
    folder, _, variant = name.partition(":")
    if folder == "chance":
        return render_chance(root / "chance", shown_as="results/chance")
    if folder == "experts":
        return render_chance(root / "experts", shown_as="results/experts", kind="expert")
    if variant == "failures":
        return render_failures(root / folder, shown_as=f"results/{folder}")
    if variant == "realtime":
        return render_realtime(root / folder, shown_as=f"results/{folder}")
    if variant == "curves":
        return render_curves(root / folder, shown_as=f"results/{folder}")
    if variant not in ("", "hold1"):
        raise ValueError(f"unknown block variant {variant!r} in results:{name}")
    return render_table(root / folder, root / "chance", hold1=variant == "hold1", shown_as=f"results/{folder}")


def plot_success_vs_tilt(results: dict[str, list[dict[str, Any]]], path: str | Path, title: str = "") -> Path:
    """PNG of success rate (%) against tilt level (degrees), one line per entry of ``results`` (label -> records),
    with 95 % Wilson intervals where the records have counts, and the task's chance level (dashed) where known."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.6), dpi=120)
    for label, records in results.items():
        recs = sorted(records, key=lambda r: r["tilt_deg"])
        x = [r["tilt_deg"] for r in recs]
        y = [100.0 * r["success_rate"] for r in recs]
        if all("successes" in r and r.get("episodes") for r in recs):  # 95 % Wilson intervals as error bars
            ci = [wilson_interval(int(r["successes"]), int(r["episodes"])) for r in recs]
            ax.errorbar(x, y, yerr=interval_error_bars(y, ci), marker="o", capsize=3, label=label)
        else:
            ax.plot(x, y, marker="o", label=label)
    for task in sorted({r["task"] for recs in results.values() for r in recs if "task" in r}):
        known = chance_upper_bounds(task)
        if known:
            pts = sorted(known.items())
            ax.plot([p[0] for p in pts], [100 * p[1] for p in pts], ls="--", color="gray", label=f"chance ({task})")
    ax.set_xlabel("table tilt level T (degrees)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_table(folder: str | Path, path: str | Path) -> Path:
    """PNG of success rate against tilt level for the policy records under ``folder`` (one line per record, with 95 %
    intervals, and the chance level's upper bound dashed where it has records)."""
    recs = [r for r in load_records(folder) if r["kind"] == "policy"]
    lines = {}
    for r in recs:
        label = f"{r['label']}, seed {r['run'].get('train_seed')}"
        lines[label] = [{"task": r["task"], "tilt_deg": float(lv["tilt_level_deg"]), "successes": k, "episodes": n,
                         "success_rate": k / n} for lv in r["levels"] for k, n in [level_counts(lv)]]
    tasks = sorted({r["task"] for r in recs})
    return plot_success_vs_tilt(lines, path, title=f"{', '.join(tasks)}: {recs[0]['rule']['name']}, 95 % intervals")


def regenerate(docs: Sequence[str | Path], root: str | Path, check: bool = False) -> list[Path]:
    """Rewrite every results block of ``docs`` from the records under ``root``; returns the documents that changed
    (with ``check``: that would change, and nothing is written)."""
    changed = []
    for doc in map(Path, docs):
        text = doc.read_text()
        new = _BLOCK.sub(lambda m: m.group(1) + render_block(m.group("name"), root) + m.group(4), text)
        if new != text:
            changed.append(doc)
            if not check:
                atomic_write_bytes(doc, new.encode())
    return changed
