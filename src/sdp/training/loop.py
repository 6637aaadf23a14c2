"""The one training loop for every policy; runs alone or data-parallel under ``accelerate launch`` / ``torchrun``.

It only uses the :class:`~sdp.policies.base.Policy` interface: ``fit_normalizer`` once, ``compute_loss`` per step,
``save_pretrained`` at the end (and ``predict_action`` through the benchmark runner when evaluating). Per step::

    seed_step(seed, step, rank) -> batch = dataset windows of BatchStream(step) -> [SO(3) augmentation]
    -> loss = policy.compute_loss(batch) -> backward (DDP all-reduce) -> clip -> AdamW -> LR schedule -> EMA

Data parallel (HF Accelerate): every process holds the whole dataset (in its memory, or with ``data_cache`` mapped
from one cache on disk that the processes of a machine share) and takes its own part of the global batch; gradients
are averaged by DDP. The EMA, checkpoints, evaluation, TensorBoard and the progress bar live on the
main process only; the others wait at barriers. A run folder::

    RUN_DIR/train_config.json   RUN_DIR/checkpoints/last.pt (+ last.json)   RUN_DIR/policy/ (EMA policy)
    RUN_DIR/tb/                 RUN_DIR/eval/ (evaluations during training)  RUN_DIR/policy_best/ (best evaluation)
    RUN_DIR/offline_metrics.json (validation split)   RUN_DIR/learning_curves.png (offline metrics and success)
    RUN_DIR/train_summary.json (steps, wall and CPU seconds)
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path
from typing import Any

import torch
from torch import nn

from sdp._atomic import atomic_write_bytes
from sdp._provenance import source_commit
from sdp.data.dataset import DemoDataset
from sdp.data.sampler import BatchStream
from sdp.policies import make_policy, policy_class
from sdp.policies.base import Policy

from .augment import augment_rotation
from .checkpoint import CHECKPOINT_NAME, load_checkpoint, rng_state, save_checkpoint, seed_step, set_rng_state
from .compile import compile_loss
from .config import TrainConfig
from .curves import OFFLINE_METRICS_FILE, plot_learning_curves
from .ema import EMA
from .logger import RunLogger
from .offline import METRIC_NAMES, offline_metrics, select_windows
from .precision import tf32
from .schedule import make_optimizer, make_scheduler

__all__ = ["train", "TrainResult", "SUMMARY_FILE"]

SUMMARY_FILE = "train_summary.json"
"""Written at the end of a run: steps, wall and CPU seconds of training (this process, all calls of a resumed run),
threads, processes, final loss, windows and demos trained on."""

log = logging.getLogger("sdp.training")


@dataclasses.dataclass
class TrainResult:
    """What :func:`train` returns (on every process; ``policy_dir`` is written by the main process).

    Attributes:
        run_dir, policy_dir: the run folder and its saved (EMA) policy.
        step: optimiser steps done; losses: ``(step, loss)`` of every step this call ran (this process's batch).
        evaluations: records of evaluations during training; seconds: wall time of this call.
        data_seconds, step_seconds: total time spent building batches and in forward/backward/update.
        policy: the trained policy (raw weights, this process); ema_policy: the EMA policy (main process; ``None``
            elsewhere or without EMA).
    """

    run_dir: Path
    policy_dir: Path
    step: int
    losses: list[tuple[int, float]]
    evaluations: list[dict[str, Any]]
    seconds: float
    data_seconds: float
    step_seconds: float
    policy: Policy | None = None
    ema_policy: Policy | None = None


class _LossModule(nn.Module):
    """Wraps a policy so that DDP sees ``compute_loss`` as ``forward`` (DDP syncs gradients only through forward)."""

    def __init__(self, policy: Policy):
        super().__init__()
        self.policy = policy

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.policy.compute_loss(batch)



def _nonfinite_message(step: int, what: str, value: float, checkpoints: Path) -> str:
    """Why training stopped, and where the last good state is (if any was written)."""
    where = (f"the last good checkpoint is in {checkpoints}" if (checkpoints / CHECKPOINT_NAME).exists()
             else "no checkpoint was written before it")
    return f"step {step}: {what} is {value}; training stopped, {where}"


def _allow_new_precision(mixed_precision: str) -> None:
    """accelerate keeps one mixed-precision setting per process and refuses another: a second ``train`` in the same
    single-process program (a notebook, a sweep) with a different ``mixed_precision`` forgets the old setting first.
    Distributed runs are left alone (every process starts with the run's own setting)."""
    from accelerate.state import AcceleratorState, PartialState

    shared = AcceleratorState._shared_state
    old = shared.get("_mixed_precision")
    if old is not None and old != mixed_precision and PartialState().num_processes == 1:
        AcceleratorState._reset_state()  # accelerate's own reset (internal API; the partial state stays)


def _make_accelerator(config: TrainConfig):
    from accelerate import Accelerator
    from accelerate.utils import DistributedDataParallelKwargs

    handlers = [DistributedDataParallelKwargs(find_unused_parameters=config.ddp_find_unused_parameters)]
    cpu = config.cpu or not torch.cuda.is_available()
    _allow_new_precision(config.mixed_precision)
    return Accelerator(cpu=cpu, mixed_precision=config.mixed_precision, kwargs_handlers=handlers)


def _prepare_run_dir(config: TrainConfig, main: bool) -> tuple[dict[str, Any] | None, TrainConfig]:
    """Load the checkpoint to resume from (or refuse to overwrite one); returns ``(state or None, config)``."""
    out = Path(config.out)
    ckpt_dir = out / "checkpoints"
    state = load_checkpoint(ckpt_dir)
    if state is not None and not config.resume:
        raise FileExistsError(f"{ckpt_dir} already holds a checkpoint (step {state['step']}); pass resume=True "
                              f"(--resume) to continue that run, or choose another output folder")
    if state is not None:
        saved = TrainConfig.from_dict(state["train_config"])
        bad = config.resume_mismatches(saved)
        if bad:
            raise ValueError(f"cannot resume {out}: settings differ from the run being continued: " + "; ".join(bad))
        if saved.steps != config.steps:
            log.warning("resuming with steps=%d instead of %d: the learning-rate schedule changes", config.steps,
                        saved.steps)
    elif config.resume:
        log.warning("resume asked for but %s holds no checkpoint: starting from step 0", ckpt_dir)
    if main:
        atomic_write_bytes(out / "train_config.json", json.dumps(config.to_dict(), indent=2).encode())
    return state, config


def _build_policy(config: TrainConfig, state: dict[str, Any] | None, policy: Policy | None) -> Policy:
    if state is not None:
        cls = policy_class(state["policy_name"]) if policy is None else type(policy)
        p = cls(cls.config_class.from_dict(state["policy_config"]))
        p.load_state_dict(state["model"])
        return p
    if policy is not None:
        return policy
    torch.manual_seed(config.seed)
    overrides = dict(config.policy_overrides)
    if "n_arms" not in overrides:  # one or two arms, as the (first) data file has them
        from sdp.data.episodes import file_arms

        overrides["n_arms"] = file_arms(config.data[0])
    return make_policy(config.policy, config.preset, **overrides)


def _eval_records(model: Policy, config: TrainConfig, step: int, runner) -> list[dict[str, Any]]:
    from sdp.rollouts.records import evaluate_policy

    records = evaluate_policy(model, config.eval_task, config.eval_tilts, config.eval_episodes, config.eval_seed,
                            runner=runner)
    for r in records:
        r["train_step"] = step
    return records


def train(config: TrainConfig, policy: Policy | None = None, dataset: DemoDataset | None = None,
          runner=None) -> TrainResult:
    """Train a policy as ``config`` says and save the (EMA) policy to ``config.out/policy``.

    Args:
        config: the run's settings (:class:`TrainConfig`).
        policy: an already built policy to train instead of ``make_policy(config.policy, config.preset, ...)``
            (its class must be registered in ``sdp.policies.POLICIES`` for ``load_policy`` to find it later).
        dataset: an already loaded dataset instead of ``DemoDataset.for_policy(config.data, ...)``.
        runner: the evaluation runner (default: the benchmark's :func:`sdp.rollouts.runner.run_episodes`).
    """
    threads = torch.get_num_threads()
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    try:
        with tf32(config.tf32):
            return _train(config, policy, dataset, runner)
    finally:
        torch.set_num_threads(threads)


def _train(config: TrainConfig, policy: Policy | None, dataset: DemoDataset | None, runner) -> TrainResult:
    """:func:`train` inside its thread and TF32 settings: prepare the run, run the steps, save and summarise."""
    run = _prepare(config, policy, dataset, runner)
    _step_loop(run)
    return _finish(run)


@dataclasses.dataclass
class _Run:
    """What the steps of one :func:`train` call share (built by :func:`_prepare`).

    Attributes:
        config, accelerator, policy (raw weights, unwrapped), dataset (training split), val_set (validation split
            or ``None``), optimizer (accelerate's wrapper once prepared), scheduler, ema (main process, or ``None``),
            stream (the batch order), runner (of evaluations; ``None``: the benchmark's).
        t_start, cpu_start: wall and CPU clocks at the start of this call.
        start: the step this call starts from (the checkpoint's on resume).
        best, evaluations, validations, spent, wandb_id: carried across a resume in the checkpoint (the best
            evaluation score and its step, the evaluation and validation records, the training time of the earlier
            calls, the wandb run).
        module, logger, val_windows: the loss module (DDP-wrapped, maybe compiled), the run logger and the
            validation windows, set once the run is prepared.
        losses, data_s, step_s, mean_loss: ``(step, loss)`` of every step this call ran, the seconds spent building
            batches and stepping, the last logged window's mean loss (all processes).
    """

    config: TrainConfig
    accelerator: Any
    policy: Policy
    dataset: DemoDataset
    val_set: DemoDataset | None
    optimizer: Any
    scheduler: Any
    ema: EMA | None
    stream: BatchStream
    runner: Any
    t_start: float
    cpu_start: float
    commit: str = dataclasses.field(default_factory=source_commit)  # the code of this call, taken at its start
    start: int = 0
    best: dict[str, Any] = dataclasses.field(default_factory=lambda: {"score": -1.0, "step": None})
    evaluations: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    validations: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    spent: dict[str, float] = dataclasses.field(default_factory=lambda: {"wall_s": 0.0, "cpu_s": 0.0})
    wandb_id: str | None = None
    module: Any = None
    logger: RunLogger | None = None
    val_windows: Any = None
    losses: list[tuple[int, float]] = dataclasses.field(default_factory=list)
    data_s: float = 0.0
    step_s: float = 0.0
    mean_loss: float | None = None

    @property
    def out(self) -> Path:
        return Path(self.config.out)

    @property
    def main(self) -> bool:
        return self.accelerator.is_main_process

    @property
    def model(self) -> Policy:
        """The policy that is evaluated and saved: the EMA policy if there is one, else the raw one."""
        return self.ema.model if self.ema is not None else self.policy

    def totals(self) -> dict[str, float]:
        """Wall and CPU seconds of training so far, the earlier calls of a resumed run included."""
        return {"wall_s": self.spent["wall_s"] + time.perf_counter() - self.t_start,
                "cpu_s": self.spent["cpu_s"] + time.process_time() - self.cpu_start}


def _prepare(config: TrainConfig, policy: Policy | None, dataset: DemoDataset | None, runner) -> _Run:
    """Set up a run: the accelerator, the run folder (or the checkpoint to resume), policy and data, optimiser,
    schedule, EMA and batch order, then the resumed state, the DDP module and the logger; returns the run."""
    t_start, cpu_start = time.perf_counter(), time.process_time()
    accelerator = _make_accelerator(config)
    state, config = _prepare_run_dir(config, accelerator.is_main_process)
    accelerator.wait_for_everyone()
    policy, dataset, val_set = _policy_and_data(config, state, policy, dataset)
    policy.to(accelerator.device)
    run = _Run(config, accelerator, policy, dataset, val_set, *_optimisation(config, policy, dataset, accelerator),
               runner=runner, t_start=t_start, cpu_start=cpu_start)
    if state is not None:
        _restore(run, state)
    del state
    _wrap(run)
    return run


def _policy_and_data(config: TrainConfig, state: dict[str, Any] | None, policy: Policy | None,
                     dataset: DemoDataset | None) -> tuple[Policy, DemoDataset, DemoDataset | None]:
    """The policy (from the checkpoint, the caller or the config), the training and validation splits of the data,
    and, for a fresh run, the policy's normaliser fitted to the training split; returns ``(policy, train, val)``."""
    policy = _build_policy(config, state, policy)
    if dataset is None:
        dataset = DemoDataset.for_policy(config.data, policy.config, resample=config.resample,
                                         max_demos=config.max_demos, seed=config.seed, cache=config.data_cache,
                                         orientation_key=config.orientation_key)
    dataset, val_set = dataset.split(config.val_demos)
    if state is None:
        policy.fit_normalizer(dataset.normalizer_batch())
    return policy, dataset, val_set


def _optimisation(config: TrainConfig, policy: Policy, dataset: DemoDataset,
                  accelerator) -> tuple[Any, Any, EMA | None, BatchStream]:
    """The optimiser and learning-rate schedule of ``policy``, its EMA (main process only, if ``config.ema``) and
    this process's batch order over ``dataset``; returns ``(optimizer, scheduler, ema, stream)``."""
    optimizer = make_optimizer(policy.parameters(), config.lr, config.betas, config.weight_decay, config.adam_eps)
    scheduler = make_scheduler(optimizer, config.steps, config.effective_warmup_steps, config.lr_schedule)
    ema = None
    if config.ema and accelerator.is_main_process:
        ema = EMA(policy, power=config.ema_power, max_decay=config.ema_max_decay, min_decay=config.ema_min_decay,
                  inv_gamma=config.ema_inv_gamma, update_after_step=config.ema_update_after_step)
    stream = BatchStream(len(dataset), config.batch_size, seed=config.seed, num_replicas=accelerator.num_processes,
                         rank=accelerator.process_index)
    return optimizer, scheduler, ema, stream


def _restore(run: _Run, state: dict[str, Any]) -> None:
    """Continue from checkpoint ``state``: optimiser, schedule, EMA, batch order, RNG and the records carried across
    a resume; the run starts at the checkpoint's step."""
    world = run.accelerator.num_processes
    run.optimizer.load_state_dict(state["optimizer"])
    run.scheduler.load_state_dict(state["scheduler"])
    if run.ema is not None and state.get("ema") is not None:
        run.ema.load_state_dict(state["ema"])
    run.stream.load_state_dict(state["sampler"])
    set_rng_state(state["rng"])
    run.best = state.get("best", run.best)
    run.evaluations = list(state.get("evaluations", []))
    run.validations = list(state.get("validations", []))
    run.wandb_id = state.get("wandb_id")
    run.spent.update(state.get("spent", {}))
    if int(state["sampler"].get("num_replicas", world)) != world:
        log.warning("resuming on %d processes instead of %d: the batch order changes", world,
                    state["sampler"]["num_replicas"])
    run.start = run.stream.step


def _wrap(run: _Run) -> None:
    """Wrap the loss for DDP (and compile it if asked), open the run logger, log what is trained and pick the
    validation windows."""
    config, policy, device = run.config, run.policy, run.accelerator.device
    run.module, run.optimizer = run.accelerator.prepare(_LossModule(policy), run.optimizer)
    if config.compile != "no":  # after DDP's wrapper, as PyTorch recommends; the policy itself stays uncompiled
        example = {k: v.to(device) for k, v in run.dataset.get_batch(run.stream.indices(run.start)).items()}
        run.module = compile_loss(run.module, example, config.compile)
    run.logger = RunLogger(run.out / "tb", enabled=run.main,
                           wandb_project=config.wandb_project if config.wandb else None, wandb_config=config.to_dict(),
                           wandb_id=run.wandb_id, purge_step=run.start + 1 if run.start else None)
    if run.main:
        n_params = sum(p.numel() for p in policy.parameters())
        log.info("training %s (%.2f M parameters) on %s x %d, %s", policy.name, n_params / 1e6, device,
                 run.accelerator.num_processes, run.dataset.describe())
    run.val_windows = None if run.val_set is None else select_windows(len(run.val_set), config.val_windows)


def _step_loop(run: _Run) -> None:
    """Run the optimiser steps from ``run.start`` to ``config.steps``: each step, the log window's metrics when it
    is full, then validation, evaluation and checkpoint when they are due; fills ``run.losses`` and the timings."""
    from tqdm.auto import tqdm

    config = run.config
    bar = tqdm(total=config.steps, initial=run.start, disable=not (run.main and config.progress), dynamic_ncols=True,
               desc=f"train {run.policy.name}")
    window_loss = torch.zeros((), device=run.accelerator.device)
    window_n = 0
    run.module.train()
    for step in range(run.start, config.steps):
        seed_step(config.seed, step, run.accelerator.process_index)
        t0 = time.perf_counter()
        batch = _batch(run, step)
        t1 = time.perf_counter()
        loss, grad_norm = _optimise(run, batch, step)
        t2 = time.perf_counter()
        run.data_s += t1 - t0
        run.step_s += t2 - t1
        window_loss += loss.detach()
        window_n += 1
        run.losses.append((step, loss.item()))
        done = step + 1
        if done % config.log_every == 0 or done == config.steps:
            run.mean_loss = _log_window(run, bar, window_loss / window_n, grad_norm, t1 - t0, t2 - t1, done)
            window_loss.zero_()
            window_n = 0
        bar.update(1)
        _periodic(run, done)
    bar.close()


def _batch(run: _Run, step: int) -> dict[str, torch.Tensor]:
    """This process's batch of ``step`` (windows of the batch order, SO(3)-augmented if asked), on the device."""
    config = run.config
    batch = run.dataset.get_batch(run.stream.indices(step))
    if config.augment_rotation_deg > 0:
        batch = augment_rotation(batch, config.augment_rotation_deg)
    return {k: v.to(run.accelerator.device, non_blocking=True) for k, v in batch.items()}


def _optimise(run: _Run, batch: dict[str, torch.Tensor], step: int) -> tuple[torch.Tensor, torch.Tensor | None]:
    """One optimiser step on ``batch``: loss, backward, clipping, AdamW, schedule, EMA, batch order; raises
    ``FloatingPointError`` on a non-finite loss or gradient norm. Returns ``(loss, gradient norm or None without
    clipping)``."""
    config, accelerator, module, optimizer = run.config, run.accelerator, run.module, run.optimizer
    loss = module(batch)
    if not torch.isfinite(loss):
        raise FloatingPointError(_nonfinite_message(step, "loss", loss.item(), run.out / "checkpoints"))
    accelerator.backward(loss)
    # the norm is needed even without clipping: a finite loss can still give NaN gradients, and stepping on them
    # would put NaN weights into the next checkpoint, over the last good one
    grad_norm = accelerator.clip_grad_norm_(module.parameters(), config.grad_clip_norm or float("inf"))
    if not torch.isfinite(grad_norm):
        raise FloatingPointError(_nonfinite_message(step, "gradient norm", float(grad_norm), run.out / "checkpoints"))
    if not config.grad_clip_norm:
        grad_norm = None
    optimizer.step()
    if not accelerator.optimizer_step_was_skipped:
        run.scheduler.step()
    optimizer.zero_grad(set_to_none=True)
    if run.ema is not None:
        run.ema.update(run.policy)
    run.stream.step = step + 1
    return loss, grad_norm


def _log_window(run: _Run, bar, window_mean: torch.Tensor, grad_norm: torch.Tensor | None, data_s: float,
                step_s: float, done: int) -> float:
    """Log the training metrics at step ``done``: the log window's mean loss over all processes, learning rate,
    epoch, this step's timings, gradient norm and EMA decay; returns that mean loss."""
    mean_loss = run.accelerator.reduce(window_mean, reduction="mean").item()
    metrics = {"train/loss": mean_loss, "train/lr": run.scheduler.get_last_lr()[0], "train/epoch": run.stream.epoch(),
               "time/data_ms": 1e3 * data_s, "time/step_ms": 1e3 * step_s}
    if grad_norm is not None:
        metrics["train/grad_norm"] = float(grad_norm)
    if run.ema is not None:
        metrics["train/ema_decay"] = run.ema.decay
    run.logger.log(metrics, done)
    bar.set_postfix(loss=f"{mean_loss:.4f}", lr=f"{metrics['train/lr']:.1e}", refresh=False)
    return mean_loss


def _periodic(run: _Run, done: int) -> None:
    """After step ``done``: validation, evaluation and checkpoint, each when it is due (all at the last step)."""
    config = run.config
    if run.val_set is not None and (done % config.val_every == 0 or done == config.steps):
        _validate(run, done)
    if config.eval_task and ((config.eval_every and done % config.eval_every == 0) or done == config.steps):
        _evaluate_and_log(run, done)  # before the checkpoint, so that it holds this evaluation and the best score
    if done % config.checkpoint_every == 0 or done == config.steps:
        _checkpoint(run, done)


def _checkpoint(run: _Run, step: int) -> None:
    """Save the checkpoint of ``step`` (main process); every process waits for it."""
    if run.main:
        policy, ema = run.policy, run.ema
        save_checkpoint(run.out / "checkpoints", {
            "step": step, "policy_name": policy.name, "policy_config": policy.config.to_dict(),
            "train_config": run.config.to_dict(), "model": policy.state_dict(),
            "ema": None if ema is None else ema.state_dict(), "optimizer": run.optimizer.state_dict(),
            "scheduler": run.scheduler.state_dict(), "sampler": run.stream.state_dict(), "rng": rng_state(),
            "best": run.best, "evaluations": run.evaluations, "validations": run.validations,
            "wandb_id": run.logger.wandb_id, "spent": run.totals(),
        })
    run.accelerator.wait_for_everyone()


def _evaluate_and_log(run: _Run, step: int) -> None:
    """Evaluate the (EMA) policy in the benchmark at ``step`` (main process): records into ``eval/``, metrics, the
    best policy into ``policy_best/`` when the mean success rate improves, the learning curves; every process waits."""
    if run.main:
        out, config, model = run.out, run.config, run.model
        records = _eval_records(model, config, step, run.runner)
        run.evaluations.extend(records)
        atomic_write_bytes(out / "eval" / "during_training.json", json.dumps(run.evaluations, indent=2).encode())
        score = sum(r["success_rate"] for r in records) / len(records)
        run.logger.log({f"eval/success_rate_tilt{r['tilt_deg']:g}": r["success_rate"] for r in records}
                       | {"eval/success_rate_mean": score}, step)
        log.info("step %d: %s success %s", step, config.eval_task,
                 ", ".join(f"{r['success_rate']:.0%} at {r['tilt_deg']:g} deg" for r in records))
        if score > run.best["score"]:
            run.best.update(score=score, step=step)
            model.save_pretrained(out / "policy_best")
        plot_learning_curves(out)
    run.accelerator.wait_for_everyone()


def _validate(run: _Run, step: int) -> None:
    """Offline metrics of the (EMA) policy on the validation split at ``step`` (main process), with the last logged
    training loss: into the metrics file, the logger and the learning curves; every process waits."""
    if run.main:
        out = run.out
        record = {"train_step": step, "train_loss": run.mean_loss,
                  **offline_metrics(run.model, run.val_set, run.val_windows, seed=run.config.seed)}
        run.validations.append(record)
        atomic_write_bytes(out / OFFLINE_METRICS_FILE, json.dumps(run.validations, indent=2).encode())
        run.logger.log({f"val/{k}": record[k] for k in (*METRIC_NAMES, "loss")}, step)
        log.info("step %d: validation %.2f cm, %.2f deg, gripper %.0f %%, loss %.4f", step, record["position_cm"],
                 record["rotation_deg"], 100 * record["gripper_agreement"], record["loss"])
        plot_learning_curves(out)
    run.accelerator.wait_for_everyone()


def _finish(run: _Run) -> TrainResult:
    """Save the (EMA) policy into ``policy/``, close the logger and write the summary (main process); returns the
    result of this call."""
    config, out, main = run.config, run.out, run.main
    if run.start >= config.steps and main:
        log.info("%s already trained to step %d", out, run.start)
    policy_dir = out / "policy"
    if main:
        run.model.save_pretrained(policy_dir)
        run.logger.close()
        summary = {"steps": max(run.start, config.steps), **{k: round(v, 1) for k, v in run.totals().items()},
                   "threads": torch.get_num_threads(), "processes": run.accelerator.num_processes,
                   "final_loss": run.mean_loss, "windows": len(run.dataset), "demos": run.dataset.n_episodes,
                   "commit": run.commit}
        atomic_write_bytes(out / SUMMARY_FILE, json.dumps(summary, indent=2).encode())
    run.accelerator.wait_for_everyone()
    return TrainResult(run_dir=out, policy_dir=policy_dir, step=max(run.start, config.steps), losses=run.losses,
                       evaluations=run.evaluations, seconds=time.perf_counter() - run.t_start, data_seconds=run.data_s,
                       step_seconds=run.step_s, policy=run.policy,
                       ema_policy=None if run.ema is None else run.ema.model)
