"""A training run as a Hub model repository: the saved policy, a model card that says what it was trained on, how,
and how well it did, and the evaluation records behind those numbers.

The folder :func:`export_run` writes (the layout ``load_policy("owner/name")`` reads, :mod:`sdp.policies.hub`)::

    config.json, model.safetensors     the saved policy (``policy/`` of the run, or ``--policy-dir``)
    README.md                          the model card: Hub metadata, use, policy, data, recipe, success per tilt level
    train_config.json                  the run's training settings (local paths cut to file names)
    train_summary.json                 steps, CPU and wall seconds, commit
    results/records_TASK.json          the run's evaluation records (``sdp eval``), from which the card's table is made

:func:`push_run` exports to a temporary folder and uploads it (:func:`sdp.policies.hub.push_folder`).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from sdp._atomic import atomic_folder
from sdp.stats import wilson_interval

__all__ = ["model_card", "export_run", "push_run"]


def _json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _records(run: Path) -> list[dict]:
    """The run's evaluation records (``eval/records_*.json``), each a records file of :mod:`sdp.workflows.results`."""
    out = []
    for p in sorted((run / "eval").glob("records_*.json")):
        r = _json(p)
        if isinstance(r, dict) and r.get("levels"):
            out.append({**r, "_file": p.name})
    return out


def _success_rows(records: list[dict]) -> list[str]:
    """The card's success table: per record and tilt level, the rate with its interval, and which saved policy of
    the run was evaluated (``policy_dir`` of the record's run facts; ``policy`` when it names none)."""
    rows = ["| task | tilt level | success [95 % Wilson interval] | episodes | episode seeds | rule "
            "| policy evaluated |",
            "|---|---|---|---|---|---|---|"]
    for r in records:
        ev, rule, evaluated = r.get("eval", {}), r.get("rule", {}), (r.get("run") or {}).get("policy_dir", "policy")
        for level in r["levels"]:
            eps = level["episodes"]
            k, n = sum(bool(e.get("success")) for e in eps), len(eps)
            lo, hi = wilson_interval(k, n)
            rows.append(f"| {r.get('task')} | {level['tilt_level_deg']:g} | {100 * k / n:.0f} % "
                        f"[{100 * lo:.0f}-{100 * hi:.0f}] | {n} | from {ev.get('seed')} ({ev.get('seed_range')}) | "
                        f"{rule.get('name', '')} | `{evaluated}` |")
    return rows


def _cut_paths(train: dict) -> dict:
    """``train_config.json`` without the local folders: data files by name, the output folder by its last part."""
    out = dict(train)
    if isinstance(out.get("data"), list):
        out["data"] = [Path(p).name for p in out["data"]]
    if out.get("out"):
        out["out"] = Path(out["out"]).name
    return out


def _policy_rows(policy_config: dict, parameters: int | None) -> list[str]:
    cfg = policy_config.get("config", {})
    keys = ("n_arms", "n_points", "n_obs_steps", "horizon", "n_action_steps", "lmax", "prediction_type", "sampler",
            "num_inference_steps")
    rows = ["| policy | parameters | " + " | ".join(k for k in keys if k in cfg) + " |",
            "|---|---|" + "---|" * sum(k in cfg for k in keys)]
    params = f"{parameters / 1e6:.2f} M" if parameters else "-"
    rows.append(f"| {policy_config.get('policy')} | {params} | " + " | ".join(str(cfg[k]) for k in keys if k in cfg)
                + " |")
    return rows


def model_card(run_dir: str | os.PathLike, policy_dir: str = "policy", repo_id: str | None = None,
               parameters: int | None = None) -> str:
    """The model card (``README.md`` with Hub metadata) of a training run's saved policy ``policy_dir``."""
    run = Path(run_dir)
    train = _cut_paths(_json(run / "train_config.json") or {})
    summary = _json(run / "train_summary.json") or {}
    policy_config = _json(run / policy_dir / "config.json") or {}
    records = _records(run)
    tasks = sorted({r.get("task") for r in records if r.get("task")} | ({train["eval_task"]} if train.get(
        "eval_task") else set()))
    name = policy_config.get("policy", "policy")
    tags = ["robotics", "diffusion-policy", "equivariant", "point-cloud", "spherical-diffusion-policy", name, *tasks]
    cpu = f"{summary['cpu_s'] / 60:.1f} CPU minutes" if "cpu_s" in summary else "CPU time not recorded"
    overrides = ", ".join(f"{k}={v}" for k, v in sorted((train.get("policy_overrides") or {}).items())) or "none"
    lines = ["---", "library_name: spherical-diffusion-policy", "license: mit", "pipeline_tag: robotics", "tags:",
             *[f"- {t}" for t in dict.fromkeys(tags)], "---", "",
             f"# {name} on {', '.join(tasks) or 'its demonstrations'}", "",
             "A policy of the `spherical-diffusion-policy` package (SE(3)-equivariant diffusion on point clouds, "
             "world-frame actions relative to the gripper). Load it with:", "", "```python",
             "from sdp.policies import load_policy", f"policy = load_policy({(repo_id or 'FOLDER')!r})",
             "actions = policy.predict_action(obs)[\"action\"]   # (B, H, A, 13), docs/interfaces.md", "```", "",
             "## Policy", "", *_policy_rows(policy_config, parameters), "",
             "## Training", "",
             f"- data: {', '.join(train.get('data') or []) or 'not recorded'}",
             f"- recipe: preset `{train.get('preset')}`, {train.get('steps')} steps of batch {train.get('batch_size')},"
             f" lr {train.get('lr')}, training seed {train.get('seed')}, overrides: {overrides}",
             f"- cost: {cpu} ({summary.get('threads', '?')} thread(s)); code commit `{summary.get('commit', '?')}`",
             f"- saved policy: `{policy_dir}` of the run", "", "## Success", ""]
    if records:
        lines += [*_success_rows(records), "", "Records: `results/` of this repository (per episode: seed, success, "
                  "step of success, tilt). The seed range says which of the benchmark's ranges (demonstrations, "
                  "tuning, evaluation) the episodes were drawn from."]
    else:
        lines += ["Not evaluated (no `sdp eval` records in the run folder)."]
    return "\n".join(lines) + "\n"


def _parameters(folder: Path) -> int | None:
    from sdp.policies import load_policy

    try:
        return sum(p.numel() for p in load_policy(folder).parameters())
    except (OSError, ValueError, KeyError, RuntimeError):
        return None


def export_run(run_dir: str | os.PathLike, out: str | os.PathLike, policy_dir: str = "policy",
               repo_id: str | None = None, overwrite: bool = False) -> Path:
    """Write the Hub layout of the module docstring for ``run_dir``'s saved policy into the folder ``out`` (built
    beside it and renamed into place when complete)."""
    run = Path(run_dir)
    src = run / policy_dir
    for f in ("config.json", "model.safetensors"):
        if not (src / f).is_file():
            raise FileNotFoundError(f"{src / f} not found: {run} has no saved policy {policy_dir!r}")
    with atomic_folder(out, overwrite) as tmp:
        for f in ("config.json", "model.safetensors"):
            shutil.copy2(src / f, tmp / f)
        train = _json(run / "train_config.json")
        if train is not None:
            (tmp / "train_config.json").write_text(json.dumps(_cut_paths(train), indent=2))
        if (run / "train_summary.json").is_file():
            shutil.copy2(run / "train_summary.json", tmp / "train_summary.json")
        for r in _records(run):
            (tmp / "results").mkdir(exist_ok=True)
            shutil.copy2(run / "eval" / r["_file"], tmp / "results" / r["_file"])
        card = model_card(run, policy_dir, repo_id=repo_id, parameters=_parameters(tmp))
        (tmp / "README.md").write_text(card)
    return Path(out)


def push_run(run_dir: str | os.PathLike, repo_id: str, policy_dir: str = "policy", private: bool = False,
             token: str | None = None) -> str:
    """Export ``run_dir`` (:func:`export_run`) to a temporary folder and upload it to the Hub repository
    ``repo_id``; returns the commit's URL."""
    from sdp.policies.hub import push_folder

    with tempfile.TemporaryDirectory() as tmp:
        folder = export_run(run_dir, Path(tmp) / "repo", policy_dir, repo_id=repo_id)
        return push_folder(folder, repo_id, private=private, token=token,
                           commit_message=f"{Path(run_dir).name}: {policy_dir}")
