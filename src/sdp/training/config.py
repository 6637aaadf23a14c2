"""The training run's configuration: one dataclass, validated on construction, saved as
``RUN_DIR/train_config.json``."""

from __future__ import annotations

import dataclasses
from typing import Any

from sdp._fields import config_field as _field

__all__ = ["TrainConfig", "RESUME_MUST_MATCH", "COMPILE_BACKENDS"]

# The names of the choices live here, without torch, so that `sdp train --help` builds from this file alone
# (precision.AUTOCAST_DTYPES maps the same names to dtypes: tests/training/test_cli_options.py checks they agree).
_PRECISIONS = ("no", "bf16", "fp16")
SCHEDULES = ("cosine", "constant")  # learning-rate schedules (schedule.lr_factor)
COMPILE_BACKENDS = ("no", "inductor", "aot_eager", "eager", "cudagraphs")
_RESAMPLE = ("fps", "random")

# Fields that change what a run computes: a resumed run must have the same values as the run it continues.
RESUME_MUST_MATCH = (
    "data", "policy", "preset", "policy_overrides", "batch_size", "lr", "betas", "weight_decay", "adam_eps",
    "lr_schedule", "warmup_steps", "grad_clip_norm", "ema", "ema_power", "ema_max_decay", "ema_min_decay",
    "ema_inv_gamma", "ema_update_after_step", "augment_rotation_deg", "seed", "max_demos", "resample",
    "mixed_precision", "val_demos",
)


@dataclasses.dataclass
class TrainConfig:
    """Everything a training run needs. Defaults follow Diffusion Policy / SDP (docs/design.md section 5).

    Attributes:
        data: hdf5 demonstration files (robomimic layout), used together.
        out: run folder (``train_config.json``, ``checkpoints/``, ``policy/``, ``tb/``, ``eval/``).
        policy: registered policy name (``sdp.policies.POLICIES``); preset: its config preset, ``None`` for defaults.
        policy_overrides: policy config fields to replace, ``{"key": value}`` (strings are parsed by field type).
        steps: optimiser steps in total (a resumed run continues up to this number).
        batch_size: samples per process per step (the global batch is ``batch_size * processes``).
        lr, betas, weight_decay, adam_eps: AdamW settings.
        lr_schedule: ``"cosine"`` (to zero at ``steps``) or ``"constant"``, after linear warm-up.
        warmup_steps: warm-up length; the run uses ``min(warmup_steps, steps // 10)`` so short runs warm up briefly.
        grad_clip_norm: clip the global gradient norm to this value; ``0`` disables clipping.
        ema: keep an exponential moving average of the weights (saved as the final policy); ema_*: its schedule
            (:func:`sdp.training.ema.ema_decay`).
        augment_rotation_deg: maximum angle of the random SO(3) augmentation of whole samples; ``0`` disables it
            (the default: SDP is equivariant and does not need it).
        seed: seeds the policy initialisation, the batch order and every step's randomness.
        max_demos: use only the first ``max_demos`` demos of each file; resample: ``"fps"`` or ``"random"``
            resampling of point clouds whose count differs from the policy's ``n_points``.
        data_cache: where the dataset's arrays live (``DemoDataset(cache=...)``, :mod:`sdp.data.cache`): ``"off"``,
            each process reads the files into its memory; ``"auto"`` or a folder, they are converted once into a
            cache on disk and memory-mapped, so the processes of one machine share one copy and a dataset larger than
            the memory streams. The batches are the same either way.
        orientation_key: read the gripper orientation from ``obs/robot{i}_<orientation_key>`` (default robomimic's
            ``eef_quat``). robosuite writes ``eef_quat`` for its hand body and ``eef_quat_site`` for the grip site its
            controller tracks; `sdp validate` says which of them matches the actions' orientations. Deployment must
            give the policy the same frame (the embedded and rs-* environments observe the TCP frame of the actions).
        val_demos: hold out the last ``val_demos`` demos of the data (after ``max_demos``; in file order) as a
            validation split: never trained on, not used by the normaliser; offline action metrics of the (EMA)
            policy's sampled chunks on its windows (:mod:`sdp.training.offline`) every ``val_every`` steps and at the
            end, on ``val_windows`` windows spread over the split.
        checkpoint_every: steps between checkpoints (one is always written at the end).
        log_every: steps between TensorBoard / progress-bar updates.
        eval_task: benchmark task to evaluate on during training (``None``: no evaluation);
            eval_every: steps between evaluations (``0``: only at the end when ``eval_task`` is set);
            eval_episodes, eval_tilts, eval_seed: episodes per tilt level, tilt levels in degrees, first episode seed.
        resume: continue from ``out/checkpoints`` (the settings in :data:`RESUME_MUST_MATCH` must agree).
        cpu: train on the CPU even when a GPU is present; mixed_precision: ``"no"``, ``"fp16"`` or ``"bf16"``
            (autocast; what stays in float32 is listed in ``sdp.so3._autocast``).
        compile: ``torch.compile`` backend for the loss (forward and backward), ``"no"`` to run eagerly; ``"inductor"``
            fuses kernels on GPUs (on a CPU its long compilation was not repaid for SDP, docs/performance.md).
        tf32: TF32 matrix products and convolutions on NVIDIA GPUs (Ampere and later) for this run; no effect elsewhere.
        ddp_find_unused_parameters: pass to DDP when a policy has parameters its loss does not use.
        wandb: also log to Weights & Biases (needs ``pip install wandb``); wandb_project: its project name.
        progress: show a progress bar (main process only).
        threads: torch CPU threads of this process during the run (``torch.set_num_threads``, restored afterwards);
            ``None`` leaves torch's choice. On a CPU shared with other work one thread per process avoids the
            collapse of multi-threaded steps (docs/training.md).

    :meth:`recipe` gives the training settings recommended for a policy preset (its ``TRAIN_RECIPES``), which
    ``sdp train`` uses for every setting not given on the command line. ``sdp train`` has an option for each field
    but a few (``sdp.cli.train``), named, typed and documented by the field (``metadata["help"]``, see ``_field``).
    """

    data: tuple[str, ...] = _field(help="robomimic-style hdf5 demonstration files (used together)")
    out: str = _field(help="run folder: checkpoints/, policy/, tb/, eval/")
    policy: str = _field("sdp", "registered policy name")
    preset: str | None = _field(None, "policy config preset, e.g. cpu-small or paper")
    policy_overrides: dict[str, Any] = _field(factory=dict, help="override a policy config field")
    steps: int = _field(20000, "optimiser steps in total")
    batch_size: int = _field(32, "samples per process per step")
    lr: float = _field(1e-4, "AdamW learning rate")
    betas: tuple[float, float] = (0.95, 0.999)
    weight_decay: float = 1e-6
    adam_eps: float = 1e-8
    lr_schedule: str = "cosine"
    warmup_steps: int = _field(500, "learning-rate warm-up (default {default}, at most steps/10)")
    grad_clip_norm: float = 10.0
    ema: bool = _field(True, "save the raw weights instead of their EMA")
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    ema_min_decay: float = 0.0
    ema_inv_gamma: float = 1.0
    ema_update_after_step: int = 0
    augment_rotation_deg: float = _field(
        0.0, "maximum angle of random SO(3) augmentation of whole samples (default {default}: off)")
    seed: int = _field(0, "seed of initialisation, batch order and per-step randomness")
    max_demos: int | None = _field(None, "use only the first N demos of each file")
    resample: str = "fps"
    data_cache: str = _field("off", "the data in its training layout on disk, memory-mapped and shared by the "
                             "processes of a machine: off (each process reads it into memory), auto "
                             "($SDP_DATA_CACHE, else .sdp_cache beside the first file) or a folder")
    orientation_key: str = _field("eef_quat", "read the gripper orientation from obs/robot{i}_<KEY> (robosuite also "
                                  "writes eef_quat_site, the frame its controller tracks; see sdp validate)")
    val_demos: int = _field(0, "hold out the last N demos as a validation split with offline action metrics")
    val_every: int = _field(500, "steps between offline metrics on the validation split")
    val_windows: int = 64
    checkpoint_every: int = _field(1000, "steps between checkpoints")
    log_every: int = _field(20, "steps between log entries")
    eval_task: str | None = _field(None, "benchmark task to evaluate on during training")
    eval_every: int = _field(0, "steps between evaluations (default {default}: only at the end)")
    eval_episodes: int = _field(10, "episodes per tilt level in those evaluations")
    eval_tilts: tuple[float, ...] = _field((0.0,), "tilt levels of those evaluations in degrees")
    eval_seed: int = 100_000  # the tuning range (sdp.envs.seeds): these evaluations choose policy_best
    resume: bool = _field(False, "continue the run in --out from its last checkpoint")
    cpu: bool = _field(False, "train on the CPU even if a GPU is present")
    mixed_precision: str = _field("no", "autocast precision on GPUs", choices=_PRECISIONS)
    compile: str = _field(
        "no", "torch.compile backend of the loss: inductor (GPUs), aot_eager, eager, cudagraphs or no")
    tf32: bool = _field(False, "TF32 products and convolutions on NVIDIA GPUs")
    ddp_find_unused_parameters: bool = False
    wandb: bool = _field(False, "also log to Weights & Biases (pip install wandb)")
    wandb_project: str = _field("sdp", "wandb project")
    progress: bool = _field(True, "no progress bar")
    threads: int | None = _field(None, "torch CPU threads per process", none="torch's choice")

    @staticmethod
    def recipe(policy: str, preset: str | None) -> dict[str, Any]:
        """Training settings recommended for ``policy`` with ``preset`` (``{}`` if it has none): the policy config
        class's ``TRAIN_RECIPES[preset]``, measured in docs/learning.md."""
        from sdp.policies import policy_class

        recipes = getattr(policy_class(policy).config_class, "TRAIN_RECIPES", {})
        return dict(recipes.get(preset, {})) if preset else {}

    def __post_init__(self) -> None:
        if isinstance(self.data, str):
            self.data = (self.data,)
        self.data = tuple(str(p) for p in self.data)
        self.out = str(self.out)
        self.betas = tuple(float(b) for b in self.betas)
        self.eval_tilts = tuple(float(t) for t in self.eval_tilts)
        self.policy_overrides = dict(self.policy_overrides)
        if not self.data:
            raise ValueError("TrainConfig.data: give at least one hdf5 file")
        positive = {"steps": self.steps, "batch_size": self.batch_size, "checkpoint_every": self.checkpoint_every,
                    "log_every": self.log_every, "eval_episodes": self.eval_episodes, "val_every": self.val_every,
                    "val_windows": self.val_windows}
        for name, value in positive.items():
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"TrainConfig.{name} must be an integer >= 1, got {value!r}")
        if not self.lr > 0:
            raise ValueError(f"TrainConfig.lr must be > 0, got {self.lr}")
        if len(self.betas) != 2 or not all(0.0 <= b < 1.0 for b in self.betas):
            raise ValueError(f"TrainConfig.betas must be two numbers in [0, 1), got {self.betas}")
        for name in ("weight_decay", "grad_clip_norm", "warmup_steps", "eval_every", "ema_update_after_step",
                     "val_demos"):
            if getattr(self, name) < 0:
                raise ValueError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.lr_schedule not in SCHEDULES:
            raise ValueError(f"TrainConfig.lr_schedule must be one of {SCHEDULES}, got {self.lr_schedule!r}")
        if not 0.0 <= self.ema_min_decay <= self.ema_max_decay < 1.0:
            raise ValueError(f"TrainConfig: need 0 <= ema_min_decay <= ema_max_decay < 1, "
                             f"got {self.ema_min_decay}, {self.ema_max_decay}")
        if self.ema_power <= 0 or self.ema_inv_gamma <= 0:
            raise ValueError("TrainConfig: ema_power and ema_inv_gamma must be > 0, "
                             f"got {self.ema_power}, {self.ema_inv_gamma}")
        if not 0.0 <= self.augment_rotation_deg <= 180.0:
            raise ValueError(f"TrainConfig.augment_rotation_deg must be in [0, 180], got {self.augment_rotation_deg}")
        if self.seed < 0 or self.eval_seed < 0:
            raise ValueError(f"TrainConfig: seeds must be >= 0, got seed={self.seed}, eval_seed={self.eval_seed}")
        if self.max_demos is not None and self.max_demos < 1:
            raise ValueError(f"TrainConfig.max_demos must be >= 1 or None, got {self.max_demos}")
        self.data_cache = str(self.data_cache).strip()
        if not self.data_cache:
            raise ValueError("TrainConfig.data_cache: give 'off', 'auto' or a folder")
        from sdp.data.episodes import check_orientation_key

        self.orientation_key = check_orientation_key(self.orientation_key)
        if self.resample not in _RESAMPLE:
            raise ValueError(f"TrainConfig.resample must be one of {_RESAMPLE}, got {self.resample!r}")
        if self.mixed_precision not in _PRECISIONS:
            raise ValueError(f"TrainConfig.mixed_precision must be one of {_PRECISIONS}, got {self.mixed_precision!r}")
        if self.compile not in COMPILE_BACKENDS:
            raise ValueError(f"TrainConfig.compile must be one of {COMPILE_BACKENDS}, got {self.compile!r}")
        if self.threads is not None and (not isinstance(self.threads, int) or self.threads < 1):
            raise ValueError(f"TrainConfig.threads must be an integer >= 1 or None, got {self.threads!r}")
        if self.eval_every and not self.eval_task:
            raise ValueError("TrainConfig.eval_every is set but eval_task is not: "
                             "name the benchmark task to evaluate on")
        if not self.eval_tilts:
            raise ValueError("TrainConfig.eval_tilts: give at least one tilt level")

    @property
    def effective_warmup_steps(self) -> int:
        """Warm-up actually used: ``min(warmup_steps, steps // 10)``."""
        return min(self.warmup_steps, self.steps // 10)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown TrainConfig keys: {unknown}")
        return cls(**d)

    def resume_mismatches(self, saved: TrainConfig) -> list[str]:
        """``"field: saved -> now"`` for every field of :data:`RESUME_MUST_MATCH` that differs from ``saved``."""
        a, b = saved.to_dict(), self.to_dict()
        return [f"{k}: {a[k]!r} -> {b[k]!r}" for k in RESUME_MUST_MATCH if a[k] != b[k]]
