"""``sdp compare``: train and evaluate several policies on the same demos and seeds; a Markdown table and a plot.

``compare(CompareConfig(...))`` runs, in ``out/``::

    1. collect  out/demos/{task}_tilt{T}.hdf5          one demo file per task, shared by every policy
    2. plan     out/plan.json                          training steps and episodes that fit --budget (see plan_budget)
    3. train    out/runs/{task}/{label}/seed{s}/        sdp.train.train, the same loop, data, seed and steps for all
    4. eval     out/runs/.../eval/                     sdp.evaluate.evaluate_run: the same episode seeds for all
    5. report   out/results.json, out/results.md, out/results.png

Policies are named by a variant (:data:`VARIANTS`: the baselines and the paper's ablations) or written
``LABEL=NAME[,key=value...]``. Finished stages are reused when a comparison is re-run in the same folder (a run with a
saved policy and its ``train_config.json`` of the planned steps; evaluation records of the same episodes and seed).
The Markdown table follows the paper's tables: success rate (%) per task and tilt level, averaged over training seeds,
with an average over tasks; the best value of each column is bold.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import re
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sdp._atomic import atomic_write_bytes
from sdp._plot import pyplot, save_figure

__all__ = ["VARIANTS", "PolicySpec", "parse_policy_spec", "CompareConfig", "CompareResult", "Plan", "plan_budget",
           "compare", "results_table", "plot_results", "aggregate", "equal_time_steps"]

log = logging.getLogger(__name__)

# variant name -> (registered policy, config overrides); the paper's names are in docs/baselines.md
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "sdp": ("sdp", {}),
    "sdp-abs": ("sdp", {"relative_actions": False}),
    "sdp-l1": ("sdp", {"lmax": 1}),
    "sdp-l3": ("sdp", {"lmax": 3}),
    "diffpo": ("diffpo", {}),
    "dp3": ("dp3", {}),
    "dp3-canonical": ("dp3", {"canonical": True}),
    "equibot": ("equibot", {}),
    "equibot-abs": ("equibot", {"relative_actions": False}),
}
EVAL_SEED = 100_000  # the benchmark runner's default: far from the collection seeds


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """One compared policy: a table label, a registered policy name and config overrides (``--set`` strings allowed)."""

    label: str
    policy: str
    overrides: dict[str, Any]


def parse_policy_spec(text: str) -> PolicySpec:
    """``"dp3-canonical"`` (a :data:`VARIANTS` name) or ``"LABEL=NAME[,key=value...]"`` -> :class:`PolicySpec`.

    ``NAME`` is a registered policy or a variant (whose overrides come first); values are ``--set`` strings, and a
    tuple value keeps its commas: ``"small=dp3,unet_dims=32,64,canonical=true"``.
    """
    from sdp.policies import POLICIES

    text = text.strip()
    parts = re.split(r",(?=\s*[A-Za-z_][A-Za-z0-9_]*\s*=)", text)  # commas inside tuple values stay: unet_dims=16,32
    if "=" not in parts[0]:
        if text not in VARIANTS:
            raise ValueError(f"unknown policy variant {text!r}; known: {sorted(VARIANTS)} (or write LABEL=NAME,key=value)")
        name, overrides = VARIANTS[text]
        return PolicySpec(text, name, dict(overrides))
    head, *pairs = parts
    label, name = (s.strip() for s in head.split("=", 1))
    base = VARIANTS.get(name)
    policy, overrides = (base[0], dict(base[1])) if base else (name, {})
    if policy not in POLICIES:
        raise ValueError(f"{text!r}: unknown policy {name!r}; registered: {sorted(POLICIES)}, variants: {sorted(VARIANTS)}")
    for pair in pairs:
        if "=" not in pair:
            raise ValueError(f"{text!r}: expected key=value after the policy name, got {pair!r}")
        k, v = pair.split("=", 1)
        overrides[k.strip()] = v.strip()
    if not label:
        raise ValueError(f"{text!r}: empty label")
    return PolicySpec(label, policy, overrides)


@dataclasses.dataclass
class CompareConfig:
    """Settings of :func:`compare`.

    Attributes:
        policies: variant names or ``LABEL=NAME,key=value`` specs (:func:`parse_policy_spec`).
        tasks: benchmark tasks; tilts: evaluation tilt levels (degrees).
        demo_tilt: tilt level of the demonstrations (tables tilted within ``[-demo_tilt, demo_tilt]``); demos: per task.
        preset: config preset of every policy (each policy defines ``cpu-small`` and ``paper``; ``None``: defaults).
        steps: training steps of every run (``None``: from ``train_minutes`` or ``budget_minutes``, else 300).
        train_minutes: train every policy for the same time instead of the same steps: each run gets the steps that
            its measured step time (times ``budget_safety``) fits into this many minutes (an equal CPU budget).
        episodes: evaluation episodes per task and tilt level (reduced to fit ``budget_minutes`` when needed).
        budget_minutes: wall-clock budget of the whole comparison, collection included (``None``: no budget).
        eval_fraction: at most this share of the budget goes to evaluation.
        min_steps, max_steps, min_episodes: bounds of what the budget may choose.
        budget_safety: the measured costs are multiplied by this when planning (1.5: a 2-core machine shared with
            other jobs ran the SDP training steps about 1.4-1.8x slower than measured a minute before).
        batch_size, lr: training batch and learning rate (the same for every policy).
        seeds: training seeds (the table averages over them); eval_seed: seed of evaluation episode 0.
        n_envs: environments stepped in lockstep during evaluation; workers: processes for collection and evaluation.
        threads: torch CPU threads for the whole comparison (process-wide ``torch.set_num_threads``; ``None`` leaves
            it). On a shared 2-core machine 1 thread trained the cpu-small DiffPo-C 10-20x faster than 2.
        out: output folder; command: the command line, recorded in the report; progress: progress bars.
    """

    policies: tuple[str, ...] = ("sdp", "diffpo", "dp3", "equibot")
    tasks: tuple[str, ...] = ("lift", "push")
    tilts: tuple[float, ...] = (0.0, 15.0, 30.0)
    demo_tilt: float = 15.0
    demos: int = 40
    preset: str | None = "cpu-small"
    steps: int | None = None
    train_minutes: float | None = None
    episodes: int = 10
    budget_minutes: float | None = None
    eval_fraction: float = 0.4
    budget_safety: float = 1.5
    min_steps: int = 20
    max_steps: int = 20000
    min_episodes: int = 2
    batch_size: int = 8
    lr: float = 1e-3
    seeds: tuple[int, ...] = (0,)
    eval_seed: int = EVAL_SEED
    n_envs: int = 10
    workers: int = 1
    threads: int | None = None
    out: str = "compare"
    command: str = ""
    progress: bool = True

    def __post_init__(self) -> None:
        self.policies, self.tasks, self.seeds = tuple(self.policies), tuple(self.tasks), tuple(int(s) for s in self.seeds)
        self.tilts = tuple(float(t) for t in self.tilts)
        for name in ("policies", "tasks", "tilts", "seeds"):
            if not getattr(self, name):
                raise ValueError(f"CompareConfig.{name}: give at least one")
        labels = [parse_policy_spec(p).label for p in self.policies]
        if len(set(labels)) != len(labels):
            raise ValueError(f"CompareConfig.policies: labels must be unique, got {labels}")
        for name in ("demos", "episodes", "batch_size", "n_envs", "workers", "min_steps", "min_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"CompareConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"CompareConfig.threads must be >= 1 or None, got {self.threads}")
        if self.steps is not None and self.steps < 1:
            raise ValueError(f"CompareConfig.steps must be >= 1 or None, got {self.steps}")
        if self.train_minutes is not None and (self.train_minutes <= 0 or self.steps is not None):
            raise ValueError(f"CompareConfig.train_minutes must be > 0 and excludes steps, got {self.train_minutes}, "
                             f"steps={self.steps}")
        if self.budget_minutes is not None and self.budget_minutes <= 0:
            raise ValueError(f"CompareConfig.budget_minutes must be > 0, got {self.budget_minutes}")
        if self.budget_safety < 1.0:
            raise ValueError(f"CompareConfig.budget_safety must be >= 1, got {self.budget_safety}")
        if not 0.0 < self.eval_fraction < 1.0:
            raise ValueError(f"CompareConfig.eval_fraction must be in (0, 1), got {self.eval_fraction}")
        if self.max_steps < self.min_steps:
            raise ValueError(f"CompareConfig: max_steps {self.max_steps} < min_steps {self.min_steps}")

    @property
    def specs(self) -> list[PolicySpec]:
        return [parse_policy_spec(p) for p in self.policies]


@dataclasses.dataclass
class Plan:
    """What the budget chose: ``steps`` per run (or per policy label in ``steps_per_policy``, for an equal training
    time), ``episodes`` per task and tilt, and the estimated seconds."""

    steps: int
    episodes: int
    train_s: float
    eval_s: float
    notes: list[str]
    steps_per_policy: dict[str, int] = dataclasses.field(default_factory=dict)

    def steps_for(self, label: str) -> int:
        """Training steps of the runs of policy ``label``."""
        return int(self.steps_per_policy.get(label, self.steps))


def equal_time_steps(train_minutes: float, step_s: dict[str, float], safety: float = 1.0, min_steps: int = 20,
                     max_steps: int = 20000) -> dict[str, int]:
    """Steps per policy label that fit ``train_minutes`` at each policy's measured ``step_s`` (times ``safety``)."""
    return {k: int(min(max(60 * train_minutes // (safety * v), min_steps), max_steps)) for k, v in step_s.items()}


def plan_budget(budget_s: float | None, step_s: dict[str, float], episode_s: dict[tuple[str, str], float],
                n_tilts: int, n_seeds: int, steps: int | None, episodes: int, eval_fraction: float = 0.4,
                min_steps: int = 20, max_steps: int = 20000, min_episodes: int = 2, run_overhead_s: float = 0.0,
                safety: float = 1.0) -> Plan:
    """Choose training steps (the same for every policy) and episodes that fit ``budget_s`` seconds.

    Args:
        budget_s: seconds left for training and evaluation (``None``: no budget; ``steps`` defaults to 300).
        step_s: seconds per training step of each policy label.
        episode_s: worst-case seconds per evaluation episode of each ``(label, task)`` (an episode that runs to the step
            limit, its share of the policy's batched chunks included).
        n_tilts, n_seeds: tilt levels and training seeds.
        steps, episodes: what the user asked for; a given ``steps`` is kept, ``episodes`` is an upper bound.
        eval_fraction: at most this share of the budget for evaluation; run_overhead_s: fixed seconds per run.
        safety: every measured cost is multiplied by this (room for a busier machine and the training loop's own
            work: EMA, logging, checkpoints).
    """
    step_s = {k: safety * v for k, v in step_s.items()}
    episode_s = {k: safety * v for k, v in episode_s.items()}
    tasks = sorted({t for _, t in episode_s})
    n_runs = len(step_s) * len(tasks) * n_seeds
    eval_per_episode = n_seeds * n_tilts * sum(episode_s.values())  # one more episode in every setting
    notes: list[str] = []
    if budget_s is None:
        chosen_steps = steps if steps is not None else 300
        return Plan(chosen_steps, episodes, chosen_steps * len(tasks) * n_seeds * sum(step_s.values()),
                    episodes * eval_per_episode, ["no budget"])
    available = budget_s - n_runs * run_overhead_s
    chosen_episodes = episodes
    if episodes * eval_per_episode > eval_fraction * available:
        chosen_episodes = max(min_episodes, int(eval_fraction * available // max(eval_per_episode, 1e-9)))
        notes.append(f"episodes reduced from {episodes} to {chosen_episodes} to keep evaluation within "
                     f"{eval_fraction:.0%} of the budget")
    eval_s = chosen_episodes * eval_per_episode
    per_step = len(tasks) * n_seeds * sum(step_s.values())  # one more step of every run
    if steps is not None:
        chosen_steps = steps
    else:
        chosen_steps = int(max(0.0, available - eval_s) // max(per_step, 1e-9))
        if chosen_steps < min_steps:
            notes.append(f"the budget allows only {chosen_steps} steps; using the minimum {min_steps} (over budget)")
        chosen_steps = min(max(chosen_steps, min_steps), max_steps)
    train_s = chosen_steps * per_step
    if train_s + eval_s > available:
        notes.append(f"estimated {(train_s + eval_s) / 60:.1f} min exceeds the {available / 60:.1f} min left")
    return Plan(chosen_steps, chosen_episodes, train_s, eval_s, notes)


@dataclasses.dataclass
class CompareResult:
    """Records (one per label, task, tilt, seed), the report files, the plan and the wall time (seconds)."""

    records: list[dict[str, Any]]
    table: str
    markdown: Path
    plot: Path
    json: Path
    plan: Plan
    seconds: float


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
    from sdp.stats import wilson_interval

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


# ---- measuring, running, reporting ----------------------------------------------------------------------------------
def _collect(config: CompareConfig, task: str, n_points: int, path: Path) -> None:
    """Collect ``config.demos`` expert demos of ``task`` at ``config.demo_tilt`` into ``path`` unless already there."""
    import h5py

    from sdp.envs.collect import collect_demos

    have = 0
    if path.exists():
        try:
            with h5py.File(path, "r") as f:
                have = sum(1 for k in f["data"] if k.startswith("demo_"))
        except (OSError, KeyError):
            have = 0
    if have >= config.demos:
        log.info("reusing %d demos in %s", have, path)
        return
    res = collect_demos(task, config.demos, config.demo_tilt, path, seed=0, workers=config.workers, n_points=n_points,
                        resume=have > 0, overwrite=path.exists() and have == 0, progress=config.progress)
    if res.demos < config.demos:
        raise RuntimeError(f"the expert produced only {res.demos} of {config.demos} demos of {task} ({res.attempts} attempts)")


def _time(fn: Callable[[], Any], repeats: int) -> float:
    """Mean of ``repeats`` timed calls after one warm-up call, in seconds (a mean, not the best: the plan needs what
    the calls will cost on a machine shared with other jobs)."""
    fn()
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t0) / repeats


def measure_policy(spec: PolicySpec, preset: str | None, data: Path, batch_size: int, n_envs: int) -> dict[str, float]:
    """Parameters, seconds per training step (the training loop's AdamW, ``batch_size``) and per action chunk (batch 1
    and ``n_envs``)."""
    import torch

    from sdp.data.dataset import DemoDataset
    from sdp.policies import make_policy
    from sdp.training.schedule import make_optimizer

    torch.manual_seed(0)
    policy = make_policy(spec.policy, preset, **spec.overrides)
    t0 = time.perf_counter()
    dataset = DemoDataset.for_policy([str(data)], policy.config, max_demos=4)
    load_s = time.perf_counter() - t0
    policy.fit_normalizer(dataset.normalizer_batch())
    batch = dataset.get_batch(list(range(min(batch_size, len(dataset)))))
    opt = make_optimizer(policy.parameters(), lr=1e-6, betas=(0.95, 0.999), weight_decay=1e-6)  # the one training uses

    def step() -> None:
        loss = policy.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()

    policy.train()
    step_s = _time(step, 3)
    policy.eval()
    obs = {k: v[:1] for k, v in batch.items() if k != "action"}
    chunk1 = _time(lambda: policy.predict_action(obs), 2)
    obs_n = {k: v.expand(n_envs, *v.shape[1:]).contiguous() for k, v in obs.items()}
    chunk_n = _time(lambda: policy.predict_action(obs_n), 1)
    return {"params": float(sum(p.numel() for p in policy.parameters())), "step_s": step_s, "chunk1_s": chunk1,
            "chunk_s": chunk_n, "load_s": load_s, "n_action_steps": float(policy.config.n_action_steps),
            "n_points": float(policy.config.n_points)}


def measure_env_step(task: str, tilt: float, n_points: int, steps: int = 20) -> float:
    """Seconds per control step of one environment (physics + point-cloud rendering), holding the start pose."""
    import numpy as np

    from sdp.envs import make_env

    env = make_env(task, tilt, n_points)
    try:
        obs, _ = env.reset(seed=0)
        a = np.concatenate([obs["ee_pos"], obs["ee_rot"].transpose(0, 2, 1).reshape(obs["ee_pos"].shape[0], 9),
                            -np.ones((obs["ee_pos"].shape[0], 1))], axis=-1).astype(np.float32)
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(a)
        return (time.perf_counter() - t0) / steps
    finally:
        env.close()


def _fingerprint(config: CompareConfig) -> dict[str, Any]:
    keep = ("policies", "tasks", "tilts", "demo_tilt", "demos", "preset", "steps", "train_minutes", "episodes",
            "budget_minutes",
            "batch_size", "lr", "seeds", "eval_seed", "n_envs", "threads",
            "budget_safety", "eval_fraction")
    return {k: (list(v) if isinstance(v := getattr(config, k), tuple) else v) for k in keep}


def _plan(config: CompareConfig, data: dict[str, Path], budget_left_s: float | None,
          out: Path) -> tuple[Plan, dict[str, dict[str, float]]]:
    """Measure the costs and plan, or reuse ``out/plan.json`` written for the same settings."""
    from sdp.envs import task_info

    path = out / "plan.json"
    if path.is_file():
        saved = json.loads(path.read_text())
        if saved.get("config") == _fingerprint(config):
            log.info("reusing the plan in %s", path)
            return Plan(**saved["plan"]), saved["costs"]
    specs = config.specs
    first = data[config.tasks[0]]
    costs = {s.label: measure_policy(s, config.preset, first, config.batch_size, min(config.n_envs, config.episodes))
             for s in specs}
    n_points = int(max(c["n_points"] for c in costs.values()))
    env_s = {t: measure_env_step(t, config.demo_tilt, n_points) for t in config.tasks}
    n_envs = min(config.n_envs, config.episodes)
    episode_s = {}
    for s in specs:
        c = costs[s.label]
        for t in config.tasks:
            limit = task_info(t)["max_episode_steps"]
            episode_s[(s.label, t)] = limit * env_s[t] + math.ceil(limit / c["n_action_steps"]) * c["chunk_s"] / n_envs
    for t, v in env_s.items():
        costs[f"env:{t}"] = {"step_s": v}
    overhead = max(c["load_s"] for c in costs.values() if "load_s" in c) * config.demos / 4 + 5.0
    step_s = {s.label: costs[s.label]["step_s"] for s in specs}
    plan = plan_budget(budget_left_s, step_s, episode_s, len(config.tilts),
                       len(config.seeds), config.steps, config.episodes, config.eval_fraction, config.min_steps,
                       config.max_steps, config.min_episodes, run_overhead_s=overhead, safety=config.budget_safety)
    if config.train_minutes is not None:
        plan.steps_per_policy = equal_time_steps(config.train_minutes, step_s, config.budget_safety, config.min_steps,
                                                 config.max_steps)
        plan.train_s = len(config.tasks) * len(config.seeds) * len(specs) * 60 * config.train_minutes
        plan.notes.append(f"every policy trains about {config.train_minutes:g} min per run (equal time)")
    atomic_write_bytes(path, json.dumps({"config": _fingerprint(config), "plan": dataclasses.asdict(plan),
                                         "costs": costs}, indent=2).encode())
    return plan, costs


def _train_and_evaluate(config: CompareConfig, spec: PolicySpec, task: str, seed: int, data: Path, plan: Plan,
                        run_dir: Path, train_fn: Callable, evaluate_fn: Callable) -> list[dict[str, Any]]:
    """One run: train (unless its saved policy already has its planned steps), evaluate (unless recorded), return
    records."""
    from sdp.train import TrainConfig

    steps = plan.steps_for(spec.label)
    saved = run_dir / "train_config.json"
    done = (run_dir / "policy" / "config.json").is_file() and saved.is_file() and \
        json.loads(saved.read_text()).get("steps") == steps and (run_dir / "train_seconds.json").is_file()
    if done:
        train_s = json.loads((run_dir / "train_seconds.json").read_text())["seconds"]
    else:
        tcfg = TrainConfig(data=[str(data)], out=str(run_dir), policy=spec.policy, preset=config.preset,
                           policy_overrides=dict(spec.overrides), steps=steps, batch_size=config.batch_size,
                           lr=config.lr, seed=seed, max_demos=config.demos, checkpoint_every=max(1, steps // 4),
                           log_every=max(1, min(20, steps // 10)), progress=config.progress,
                           resume=(run_dir / "checkpoints" / "last.pt").is_file())
        t0 = time.perf_counter()
        train_fn(tcfg)
        train_s = time.perf_counter() - t0
        atomic_write_bytes(run_dir / "train_seconds.json", json.dumps({"seconds": train_s}).encode())
    cache = run_dir / "eval" / f"compare_{task}.json"  # what this comparison asked for and got
    want = {"episodes": plan.episodes, "seed": config.eval_seed, "tilts": list(config.tilts)}
    saved_eval = json.loads(cache.read_text()) if cache.is_file() else {}
    if done and {k: saved_eval.get(k) for k in want} == want:
        records = saved_eval["records"]
    else:
        records = evaluate_fn(run_dir, task, config.tilts, plan.episodes, seed=config.eval_seed,
                              n_envs=min(config.n_envs, plan.episodes), workers=config.workers, progress=config.progress)
        atomic_write_bytes(cache, json.dumps({**want, "records": records}, indent=2).encode())
    return [{**r, "label": spec.label, "policy": spec.policy, "train_seed": seed, "train_steps": steps,
             "train_s": round(train_s, 1)} for r in records]


def _steps_text(config: CompareConfig, plan: Plan) -> str:
    if not plan.steps_per_policy:
        return f"{plan.steps} steps"
    each = ", ".join(f"{s.label} {plan.steps_for(s.label)}" for s in config.specs)
    return f"about {config.train_minutes:g} min per run (steps: {each})"


def _report(config: CompareConfig, records: list[dict[str, Any]], plan: Plan, costs: dict[str, dict[str, float]],
            seconds: float, table: str) -> str:
    lines = ["# Policy comparison", ""]
    if config.command:
        lines += ["Command:", "", "```", config.command, "```", ""]
    lines += [f"Wall time: {seconds / 60:.1f} min (collection, measuring, training and evaluation). "
              f"Demos: {config.demos} per task at tilt level {config.demo_tilt:g} (tables tilted within "
              f"±{config.demo_tilt:g}°), the same files for every policy. Training: {_steps_text(config, plan)}, batch "
              f"{config.batch_size}, lr {config.lr:g}, seeds {list(config.seeds)}, preset {config.preset or 'defaults'}. "
              f"Evaluation: {plan.episodes} episodes per task and tilt level from seed {config.eval_seed} "
              f"(the same scenes for every policy). Torch threads: {config.threads or 'default'}.", "",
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


def compare(config: CompareConfig, train_fn: Callable | None = None, evaluate_fn: Callable | None = None,
            collect_fn: Callable | None = None, plan: Plan | None = None) -> CompareResult:
    """Collect, plan, train, evaluate and report (see the module docstring).

    ``train_fn(TrainConfig)``, ``evaluate_fn(run_dir, task, tilts, episodes, seed=..., **kw) -> records`` and
    ``collect_fn(config, task, n_points, path)`` default to :func:`sdp.train.train`, :func:`sdp.evaluate.evaluate_run`
    and the benchmark's expert collection; ``plan`` skips the measuring (tests and fixed-size runs).
    """
    t_start = time.perf_counter()
    if config.threads is not None:
        import torch

        torch.set_num_threads(config.threads)
    if train_fn is None:
        from sdp.train import train as train_fn
    if evaluate_fn is None:
        from sdp.evaluate import evaluate_run as evaluate_fn
    collect_fn = collect_fn or _collect
    from sdp.policies import policy_class

    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    specs = config.specs
    n_points = 0
    for s in specs:  # validates every spec's overrides before anything long starts
        cls = policy_class(s.policy)
        cfg = cls.config_class.preset(config.preset) if config.preset else cls.config_class()
        n_points = max(n_points, cfg.with_overrides(s.overrides).n_points)
    data = {}
    for task in config.tasks:
        data[task] = out / "demos" / f"{task}_tilt{config.demo_tilt:g}.hdf5"
        data[task].parent.mkdir(parents=True, exist_ok=True)
        collect_fn(config, task, n_points, data[task])
    costs: dict[str, dict[str, float]] = {}
    if plan is None:
        left = None if config.budget_minutes is None else 60 * config.budget_minutes - (time.perf_counter() - t_start)
        plan, costs = _plan(config, data, left, out)
    log.info("plan: %s, %d episodes per setting (%s)", _steps_text(config, plan), plan.episodes, "; ".join(plan.notes))
    records = []
    for task in config.tasks:
        for spec in specs:
            for seed in config.seeds:
                run_dir = out / "runs" / task / spec.label / f"seed{seed}"
                records += _train_and_evaluate(config, spec, task, seed, data[task], plan, run_dir, train_fn, evaluate_fn)
                atomic_write_bytes(out / "results.json", json.dumps(records, indent=2).encode())
    seconds = time.perf_counter() - t_start
    table = results_table(records, [s.label for s in specs], config.tasks, config.tilts, intervals=True)
    title = (f"{config.demos} demos at tilt <= {config.demo_tilt:g}, {_steps_text(config, plan)}, {plan.episodes} episodes "
             f"per setting")
    plot = plot_results(records, out / "results.png", title=title)
    md = out / "results.md"
    atomic_write_bytes(md, _report(config, records, plan, costs, seconds, table).encode())
    return CompareResult(records, table, md, plot, out / "results.json", plan, seconds)
