"""The one training loop for every policy; runs alone or data-parallel under ``accelerate launch`` / ``torchrun``.

It only uses the :class:`~sdp.policies.base.Policy` interface: ``fit_normalizer`` once, ``compute_loss`` per step,
``save_pretrained`` at the end (and ``predict_action`` through the benchmark runner when evaluating). Per step::

    seed_step(seed, step, rank) -> batch = dataset windows of BatchStream(step) -> [SO(3) augmentation]
    -> loss = policy.compute_loss(batch) -> backward (DDP all-reduce) -> clip -> AdamW -> LR schedule -> EMA

Data parallel (HF Accelerate): every process holds the whole dataset in memory and takes its own part of the global
batch; gradients are averaged by DDP. The EMA, checkpoints, evaluation, TensorBoard and the progress bar live on the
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
            log.warning("resuming with steps=%d instead of %d: the learning-rate schedule changes", config.steps, saved.steps)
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
    from sdp.envs.records import evaluate_policy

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
        runner: the evaluation runner (default: the benchmark's :func:`sdp.envs.runner.run_episodes`).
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
    t_start, cpu_start = time.perf_counter(), time.process_time()
    accelerator = _make_accelerator(config)
    main, rank, world = accelerator.is_main_process, accelerator.process_index, accelerator.num_processes
    out = Path(config.out)
    state, config = _prepare_run_dir(config, main)
    accelerator.wait_for_everyone()

    policy = _build_policy(config, state, policy)
    if dataset is None:
        dataset = DemoDataset.for_policy(config.data, policy.config, resample=config.resample, max_demos=config.max_demos,
                                         seed=config.seed)
    dataset, val_set = dataset.split(config.val_demos)
    if state is None:
        policy.fit_normalizer(dataset.normalizer_batch())
    device = accelerator.device
    policy.to(device)
    optimizer = make_optimizer(policy.parameters(), config.lr, config.betas, config.weight_decay, config.adam_eps)
    scheduler = make_scheduler(optimizer, config.steps, config.effective_warmup_steps, config.lr_schedule)
    ema = None
    if config.ema and main:
        ema = EMA(policy, power=config.ema_power, max_decay=config.ema_max_decay, min_decay=config.ema_min_decay,
                  inv_gamma=config.ema_inv_gamma, update_after_step=config.ema_update_after_step)
    stream = BatchStream(len(dataset), config.batch_size, seed=config.seed, num_replicas=world, rank=rank)
    best = {"score": -1.0, "step": None}
    evaluations: list[dict[str, Any]] = []
    validations: list[dict[str, Any]] = []
    spent = {"wall_s": 0.0, "cpu_s": 0.0}  # training time of the earlier calls of a resumed run
    wandb_id = None
    if state is not None:
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        if ema is not None and state.get("ema") is not None:
            ema.load_state_dict(state["ema"])
        stream.load_state_dict(state["sampler"])
        set_rng_state(state["rng"])
        best = state.get("best", best)
        evaluations = list(state.get("evaluations", []))
        validations = list(state.get("validations", []))
        wandb_id = state.get("wandb_id")
        spent.update(state.get("spent", {}))
        if int(state["sampler"].get("num_replicas", world)) != world:
            log.warning("resuming on %d processes instead of %d: the batch order changes", world,
                        state["sampler"]["num_replicas"])
    start = stream.step if state is not None else 0
    del state

    module, optimizer = accelerator.prepare(_LossModule(policy), optimizer)
    if config.compile != "no":  # after DDP's wrapper, as PyTorch recommends; the policy itself stays uncompiled
        example = {k: v.to(device) for k, v in dataset.get_batch(stream.indices(start)).items()}
        module = compile_loss(module, example, config.compile)
    logger = RunLogger(out / "tb", enabled=main, wandb_project=config.wandb_project if config.wandb else None,
                       wandb_config=config.to_dict(), wandb_id=wandb_id, purge_step=start + 1 if start else None)
    if main:
        n_params = sum(p.numel() for p in policy.parameters())
        log.info("training %s (%.2f M parameters) on %s x %d, %s", policy.name, n_params / 1e6, device, world,
                 dataset.describe())

    def totals() -> dict[str, float]:
        return {"wall_s": spent["wall_s"] + time.perf_counter() - t_start,
                "cpu_s": spent["cpu_s"] + time.process_time() - cpu_start}

    def checkpoint(step: int) -> None:
        if main:
            save_checkpoint(out / "checkpoints", {
                "step": step, "policy_name": policy.name, "policy_config": policy.config.to_dict(),
                "train_config": config.to_dict(), "model": policy.state_dict(),
                "ema": None if ema is None else ema.state_dict(), "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(), "sampler": stream.state_dict(), "rng": rng_state(),
                "best": best, "evaluations": evaluations, "validations": validations, "wandb_id": logger.wandb_id,
                "spent": totals(),
            })
        accelerator.wait_for_everyone()

    def evaluate_and_log(step: int) -> None:
        if main:
            model = ema.model if ema is not None else policy
            records = _eval_records(model, config, step, runner)
            evaluations.extend(records)
            atomic_write_bytes(out / "eval" / "during_training.json", json.dumps(evaluations, indent=2).encode())
            score = sum(r["success_rate"] for r in records) / len(records)
            logger.log({f"eval/success_rate_tilt{r['tilt_deg']:g}": r["success_rate"] for r in records}
                       | {"eval/success_rate_mean": score}, step)
            log.info("step %d: %s success %s", step, config.eval_task,
                     ", ".join(f"{r['success_rate']:.0%} at {r['tilt_deg']:g} deg" for r in records))
            if score > best["score"]:
                best.update(score=score, step=step)
                model.save_pretrained(out / "policy_best")
            plot_learning_curves(out)
        accelerator.wait_for_everyone()

    val_windows = None if val_set is None else select_windows(len(val_set), config.val_windows)

    def validate(step: int, train_loss: float | None) -> None:
        if main:
            model = ema.model if ema is not None else policy
            record = {"train_step": step, "train_loss": train_loss,
                      **offline_metrics(model, val_set, val_windows, seed=config.seed)}
            validations.append(record)
            atomic_write_bytes(out / OFFLINE_METRICS_FILE, json.dumps(validations, indent=2).encode())
            logger.log({f"val/{k}": record[k] for k in (*METRIC_NAMES, "loss")}, step)
            log.info("step %d: validation %.2f cm, %.2f deg, gripper %.0f %%, loss %.4f", step, record["position_cm"],
                     record["rotation_deg"], 100 * record["gripper_agreement"], record["loss"])
            plot_learning_curves(out)
        accelerator.wait_for_everyone()

    from tqdm.auto import tqdm

    bar = tqdm(total=config.steps, initial=start, disable=not (main and config.progress), dynamic_ncols=True,
               desc=f"train {policy.name}")
    losses: list[tuple[int, float]] = []
    data_s = step_s = 0.0
    window_loss = torch.zeros((), device=device)
    window_n = 0
    mean_loss = None
    module.train()
    for step in range(start, config.steps):
        seed_step(config.seed, step, rank)
        t0 = time.perf_counter()
        batch = dataset.get_batch(stream.indices(step))
        if config.augment_rotation_deg > 0:
            batch = augment_rotation(batch, config.augment_rotation_deg)
        batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
        t1 = time.perf_counter()
        loss = module(batch)
        if not torch.isfinite(loss):
            raise FloatingPointError(_nonfinite_message(step, "loss", loss.item(), out / "checkpoints"))
        accelerator.backward(loss)
        # the norm is needed even without clipping: a finite loss can still give NaN gradients, and stepping on them
        # would put NaN weights into the next checkpoint, over the last good one
        grad_norm = accelerator.clip_grad_norm_(module.parameters(), config.grad_clip_norm or float("inf"))
        if not torch.isfinite(grad_norm):
            raise FloatingPointError(_nonfinite_message(step, "gradient norm", float(grad_norm), out / "checkpoints"))
        if not config.grad_clip_norm:
            grad_norm = None
        optimizer.step()
        if not accelerator.optimizer_step_was_skipped:
            scheduler.step()
        optimizer.zero_grad(set_to_none=True)
        if ema is not None:
            ema.update(policy)
        stream.step = step + 1
        t2 = time.perf_counter()
        data_s += t1 - t0
        step_s += t2 - t1
        window_loss += loss.detach()
        window_n += 1
        losses.append((step, loss.item()))
        done = step + 1
        if done % config.log_every == 0 or done == config.steps:
            mean_loss = accelerator.reduce(window_loss / window_n, reduction="mean").item()
            metrics = {"train/loss": mean_loss, "train/lr": scheduler.get_last_lr()[0], "train/epoch": stream.epoch(),
                       "time/data_ms": 1e3 * (t1 - t0), "time/step_ms": 1e3 * (t2 - t1)}
            if grad_norm is not None:
                metrics["train/grad_norm"] = float(grad_norm)
            if ema is not None:
                metrics["train/ema_decay"] = ema.decay
            logger.log(metrics, done)
            bar.set_postfix(loss=f"{mean_loss:.4f}", lr=f"{metrics['train/lr']:.1e}", refresh=False)
            window_loss.zero_()
            window_n = 0
        bar.update(1)
        if val_set is not None and (done % config.val_every == 0 or done == config.steps):
            validate(done, mean_loss)
        if config.eval_task and ((config.eval_every and done % config.eval_every == 0) or done == config.steps):
            evaluate_and_log(done)  # before the checkpoint, so that it holds this evaluation and the best score
        if done % config.checkpoint_every == 0 or done == config.steps:
            checkpoint(done)
    bar.close()
    if start >= config.steps and main:
        log.info("%s already trained to step %d", out, start)
    policy_dir = out / "policy"
    if main:
        (ema.model if ema is not None else policy).save_pretrained(policy_dir)
        logger.close()
        summary = {"steps": max(start, config.steps), **{k: round(v, 1) for k, v in totals().items()},
                   "threads": torch.get_num_threads(), "processes": world,
                   "final_loss": mean_loss, "windows": len(dataset), "demos": dataset.n_episodes}
        atomic_write_bytes(out / SUMMARY_FILE, json.dumps(summary, indent=2).encode())
    accelerator.wait_for_everyone()
    return TrainResult(run_dir=out, policy_dir=policy_dir, step=max(start, config.steps), losses=losses,
                       evaluations=evaluations, seconds=time.perf_counter() - t_start, data_seconds=data_s,
                       step_seconds=step_s, policy=policy, ema_policy=None if ema is None else ema.model)
