"""Planning a comparison: the compared policies (variants and specs), its settings, and a plan of training steps
and evaluation episodes that fits a time budget, from the measured cost of a training step, an action chunk and
an environment step."""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sdp._atomic import atomic_write_bytes
from sdp._fields import config_field
from sdp.rollouts.runner import EVAL_SEED

__all__ = ["VARIANTS", "PolicySpec", "parse_policy_spec", "CompareConfig", "Plan", "equal_time_steps", "plan_budget",
           "measure_policy", "measure_env_step", "plan_comparison"]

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
            raise ValueError(f"unknown policy variant {text!r}; known: {sorted(VARIANTS)} "
                             f"(or write LABEL=NAME,key=value)")
        name, overrides = VARIANTS[text]
        return PolicySpec(text, name, dict(overrides))
    head, *pairs = parts
    label, name = (s.strip() for s in head.split("=", 1))
    base = VARIANTS.get(name)
    policy, overrides = (base[0], dict(base[1])) if base else (name, {})
    if policy not in POLICIES:
        raise ValueError(f"{text!r}: unknown policy {name!r}; registered: {sorted(POLICIES)}, "
                         f"variants: {sorted(VARIANTS)}")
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
        budget_safety: the measured costs are multiplied by this when planning (1.5: room for a shared machine
            whose speed drifts between the measurement and the runs; docs/baselines.md).
        batch_size, lr: training batch and learning rate (the same for every policy).
        seeds: training seeds (the table averages over them); eval_seed: seed of evaluation episode 0.
        n_envs: environments stepped in lockstep during evaluation; workers: processes for collection and evaluation.
        threads: torch CPU threads for the whole comparison (process-wide ``torch.set_num_threads``; ``None`` leaves
            it; default 1, as ``sdp compare`` always had). On a CPU shared with other work one thread trains far faster
            than two (docs/baselines.md).
        out: output folder; command: the command line, recorded in the report; progress: progress bars.
    """

    policies: tuple[str, ...] = config_field(("sdp", "diffpo", "dp3", "equibot"),
                                             "variant names or LABEL=NAME,key=value specs")
    tasks: tuple[str, ...] = config_field(("lift", "push"), "benchmark tasks")
    tilts: tuple[float, ...] = config_field((0.0, 15.0, 30.0), "evaluation tilt levels (degrees)")
    demo_tilt: float = config_field(15.0, "tilt level of the demos (degrees; 15: within +-15)")
    demos: int = config_field(40, "demos per task")
    preset: str | None = config_field("cpu-small", "config preset of every policy ('none' for the defaults)",
                                      none="the defaults")
    steps: int | None = config_field(None, "training steps of every run", none="from --budget, else 300")
    train_minutes: float | None = config_field(
        None, "train every policy for about this long per run instead of the same steps (equal CPU budget)")
    episodes: int = config_field(10, "evaluation episodes per task and tilt level (at most)")
    budget_minutes: float | None = config_field(None, "wall-clock budget of the whole comparison (minutes)")
    eval_fraction: float = 0.4
    budget_safety: float = config_field(1.5, "multiply the measured costs by this when planning for --budget "
                                             "(room for a busy machine)")
    min_steps: int = 20
    max_steps: int = 20000
    min_episodes: int = 2
    batch_size: int = config_field(8, "training batch")
    lr: float = config_field(1e-3, "learning rate")
    seeds: tuple[int, ...] = config_field((0,), "training seeds")
    eval_seed: int = EVAL_SEED
    n_envs: int = config_field(10, "environments stepped in lockstep during evaluation")
    workers: int = config_field(1, "processes for collection and evaluation")
    threads: int | None = config_field(1, "torch CPU threads (on a shared CPU more threads can be slower)",
                                       none="leave torch's")
    out: str = config_field("compare", "output folder")
    command: str = ""
    progress: bool = config_field(True, "no progress bars")

    def __post_init__(self) -> None:
        self.policies, self.tasks, self.seeds = (tuple(self.policies), tuple(self.tasks),
                                                 tuple(int(s) for s in self.seeds))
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
    from sdp.envs import make_env
    from sdp.workflows.realtime import hold_action

    env = make_env(task, tilt, n_points)
    try:
        obs, _ = env.reset(seed=0)
        a = hold_action(obs)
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


def plan_comparison(config: CompareConfig, data: dict[str, Path], budget_left_s: float | None,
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


