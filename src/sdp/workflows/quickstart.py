"""The quickstart: collect demonstrations on a tilted table, train SDP, evaluate it at three tilt levels, print a table.

``quickstart(QuickstartConfig())`` runs, in ``out/``::

    1. collect   out/demos_{task}_tilt{T}.hdf5   scripted-expert demos at tilt level T (tables tilted within [-T, T])
    2. train     out/run/                        the cpu-small SDP, through the same loop as ``sdp train``
    3. evaluate  out/run/eval/                   success rate at tilt 0, 15 and 30 (JSON records and the plot)

Each stage reuses what an earlier (interrupted) quickstart in the same folder finished: a demo file with enough demos
is kept, a run is resumed from its checkpoint. Evaluation episodes use seeds far from the collection seeds, so every
evaluation scene is unseen. Training uses the preset's recipe (:meth:`sdp.training.TrainConfig.recipe`: batch, learning
rate, threads), shortened to ``steps``; the defaults are sized for a short run on a small CPU (a timed run:
docs/training.md).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any

from sdp._fields import config_field

__all__ = ["QuickstartConfig", "QuickstartResult", "quickstart"]

log = logging.getLogger(__name__)


@dataclasses.dataclass
class QuickstartConfig:
    """Settings of :func:`quickstart`.

    Attributes:
        task: benchmark task (``sdp tasks``); demos: successful expert demos to collect; collect_tilt: their tilt level.
        steps, batch_size, lr: training length, batch and learning rate (``None``: the preset's recipe);
            policy, preset, policy_overrides: the model.
        eval_tilts: tilt levels to evaluate at; eval_episodes: episodes per level; eval_envs: envs stepped in lockstep.
        out: output folder; seed: collection and training seed; workers: processes for collection and evaluation (the
            results do not depend on it).
        threads: torch CPU threads (``torch.set_num_threads``; ``None``: the recipe's, else torch's choice). One
            thread is the default: on a CPU shared with other work, more threads made SDP training steps several times
            slower (docs/training.md).
        progress: progress bars.
    """

    task: str = config_field("lift", "benchmark task (see sdp tasks)")
    demos: int = config_field(40, "expert demos to collect")
    collect_tilt: float = config_field(15.0, "tilt level of the demos (degrees)")
    steps: int = config_field(800, "training steps")
    batch_size: int | None = config_field(None, "training batch", none="the preset's recipe")
    lr: float | None = config_field(None, "learning rate", none="the preset's recipe")
    policy: str = config_field("sdp", "policy")
    preset: str | None = config_field("cpu-small", "policy preset", none="the policy's defaults")
    policy_overrides: dict[str, Any] = config_field(help="override a policy config field, KEY=VALUE", factory=dict)
    eval_tilts: tuple[float, ...] = config_field((0.0, 15.0, 30.0), "evaluation tilt levels (degrees)")
    eval_episodes: int = config_field(20, "evaluation episodes per tilt level")
    eval_envs: int = config_field(10, "environments stepped in lockstep during evaluation")
    out: str = config_field("quickstart", "output folder")
    seed: int = config_field(0, "seed of collection and training")
    workers: int = config_field(2, "processes for collection and evaluation")
    threads: int | None = config_field(1, "torch CPU threads", none="torch's choice")
    progress: bool = config_field(True, "no progress bars")

    def __post_init__(self) -> None:
        self.eval_tilts = tuple(float(t) for t in self.eval_tilts)
        for name in ("demos", "steps", "batch_size", "eval_episodes", "eval_envs", "workers", "threads"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"QuickstartConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not self.eval_tilts:
            raise ValueError("QuickstartConfig.eval_tilts: give at least one tilt level")


@dataclasses.dataclass
class QuickstartResult:
    """Records per tilt level, the plot, the run folder, the wall time of each stage (seconds) and the training
    settings used (batch, learning rate, threads)."""

    records: list[dict[str, Any]]
    plot: Path
    run_dir: Path
    data: Path
    seconds: dict[str, float]
    train: dict[str, Any] = dataclasses.field(default_factory=dict)


def _count_demos(path: Path) -> int:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return sum(1 for k in f["data"] if k.startswith("demo"))
    except (OSError, KeyError):
        return 0


def _collect(config: QuickstartConfig, n_points: int, path: Path) -> None:
    from sdp.rollouts.collect import collect_demos

    have = _count_demos(path) if path.exists() else 0
    if have >= config.demos:
        log.info("reusing %d demos in %s", have, path)
        return
    res = collect_demos(config.task, config.demos, config.collect_tilt, path, seed=config.seed, workers=config.workers,
                        n_points=n_points, resume=path.exists() and have > 0, overwrite=path.exists() and have == 0,
                        progress=config.progress)
    if res.demos < config.demos:
        raise RuntimeError(f"the expert produced only {res.demos} of {config.demos} demos of {config.task} "
                           f"({res.attempts} attempts)")


def quickstart(config: QuickstartConfig) -> QuickstartResult:
    """Collect, train, evaluate (see the module docstring); returns the records and where everything is."""
    from sdp.policies import policy_class
    from sdp.rollouts.runner import EVAL_SEED
    from sdp.training import TrainConfig, train
    from sdp.workflows.evaluation import evaluate_run, plot_success_vs_tilt

    recipe = TrainConfig.recipe(config.policy, config.preset)
    threads = config.threads if config.threads is not None else recipe.get("threads")
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    cls = policy_class(config.policy)
    pcfg = cls.config_class.preset(config.preset) if config.preset else cls.config_class()
    if config.policy_overrides:
        pcfg = pcfg.with_overrides(config.policy_overrides)
    seconds: dict[str, float] = {}

    t0 = time.perf_counter()
    data = out / f"demos_{config.task}_tilt{config.collect_tilt:g}.hdf5"
    _collect(config, pcfg.n_points, data)
    seconds["collect"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    run_dir = out / "run"
    given = {k: v for k, v in (("batch_size", config.batch_size), ("lr", config.lr)) if v is not None}
    settings = {**{k: v for k, v in recipe.items() if k != "steps"}, **given, "threads": threads}
    tcfg = TrainConfig(**settings, data=[str(data)], out=str(run_dir),
                       policy=config.policy, preset=config.preset, policy_overrides=dict(config.policy_overrides),
                       steps=config.steps, seed=config.seed, checkpoint_every=max(1, config.steps // 4),
                       log_every=max(1, min(20, config.steps // 10)), progress=config.progress,
                       max_demos=config.demos, resume=(run_dir / "checkpoints" / "last.pt").is_file())
    train(tcfg)
    seconds["train"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    records = evaluate_run(run_dir, config.task, config.eval_tilts, config.eval_episodes, seed=EVAL_SEED,
                           n_envs=min(config.eval_envs, config.eval_episodes), workers=config.workers,
                           progress=config.progress)
    label = f"{config.policy} ({config.preset or 'default'}), {config.demos} demos at tilt <= {config.collect_tilt:g}"
    plot = plot_success_vs_tilt({label: records}, run_dir / "eval" / f"{config.task}_success_vs_tilt.png",
                                title=f"{config.task}: {config.eval_episodes} episodes per tilt level, 95 % intervals")
    seconds["evaluate"] = time.perf_counter() - t0
    seconds["total"] = sum(seconds.values())
    return QuickstartResult(records=records, plot=plot, run_dir=run_dir, data=data, seconds=seconds,
                            train={"batch_size": tcfg.batch_size, "lr": tcfg.lr, "threads": tcfg.threads})
