"""``sdp train``: train a policy on hdf5 demonstrations (a thin layer over :func:`sdp.training.train`).

Data-parallel on several GPUs or machines: ``accelerate launch [--num_processes N] -m sdp train ...`` or
``torchrun --nproc_per_node N -m sdp train ...`` (``--batch-size`` is per process).
"""

from __future__ import annotations

import argparse
import json

from ._args import key_value as _key_value

COMMAND = "train"
HELP = "train a policy on demonstrations (hdf5) into a run folder"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    a("--data", nargs="+", metavar="FILE", help="robomimic-style hdf5 demonstration files (used together)")
    a("--out", required=True, metavar="RUN_DIR", help="run folder: checkpoints/, policy/, tb/, eval/")
    a("--policy", help="registered policy name (default sdp)")
    a("--preset", help="policy config preset, e.g. cpu-small or paper")
    a("--set", dest="policy_set", type=_key_value, action="append", metavar="KEY=VALUE",
      help="override a policy config field (repeatable)")
    a("--steps", type=int, help="optimiser steps in total (default 20000)")
    a("--batch-size", type=int, help="samples per process per step (default 32)")
    a("--lr", type=float, help="AdamW learning rate (default 1e-4)")
    a("--warmup-steps", type=int, help="learning-rate warm-up (default 500, at most steps/10)")
    a("--seed", type=int, help="seed of initialisation, batch order and per-step randomness (default 0)")
    a("--augment-deg", type=float, dest="augment_rotation_deg",
      help="maximum angle of random SO(3) augmentation of whole samples (default 0: off)")
    a("--max-demos", type=int, help="use only the first N demos of each file")
    a("--val-demos", type=int, help="hold out the last N demos as a validation split with offline action metrics "
      "(default 0)")
    a("--val-every", type=int, help="steps between offline metrics on the validation split (default 500)")
    a("--checkpoint-every", type=int, help="steps between checkpoints (default 1000)")
    a("--log-every", type=int, help="steps between log entries (default 20)")
    a("--eval-task", help="benchmark task to evaluate on during training")
    a("--eval-every", type=int, help="steps between evaluations (default: only at the end)")
    a("--eval-episodes", type=int, help="episodes per tilt level in those evaluations (default 10)")
    a("--eval-tilts", type=float, nargs="+", help="tilt levels of those evaluations in degrees (default 0)")
    a("--resume", action="store_const", const=True, help="continue the run in --out from its last checkpoint")
    a("--cpu", action="store_const", const=True, help="train on the CPU even if a GPU is present")
    a("--mixed-precision", choices=("no", "fp16", "bf16"), help="autocast precision on GPUs (default no)")
    a("--compile", metavar="BACKEND", help="torch.compile backend of the loss: inductor (GPUs), aot_eager, eager, "
      "cudagraphs, or no (default)")
    a("--tf32", action="store_const", const=True, help="TF32 products and convolutions on NVIDIA GPUs")
    a("--no-ema", dest="ema", action="store_const", const=False, help="save the raw weights instead of their EMA")
    a("--wandb", action="store_const", const=True, help="also log to Weights & Biases (pip install wandb)")
    a("--wandb-project", help="wandb project (default sdp)")
    a("--no-progress", dest="progress", action="store_const", const=False, help="no progress bar")
    a("--threads", type=int, help="torch CPU threads per process (default: the preset's recipe, else torch's choice)")
    a("--train-set", dest="train_set", type=_key_value, action="append", metavar="KEY=VALUE",
      help="set any TrainConfig field (value parsed as JSON, else taken as a string), e.g. ema_power=0.5")


_FIELDS = ("data", "policy", "preset", "steps", "batch_size", "lr", "warmup_steps", "seed", "augment_rotation_deg",
           "max_demos", "val_demos", "val_every", "checkpoint_every", "log_every", "eval_task", "eval_every", "eval_episodes", "eval_tilts",
           "resume", "cpu", "mixed_precision", "compile", "tf32", "ema", "wandb", "wandb_project", "progress", "threads")


def _json_or_str(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def config_from_args(args):
    """The :class:`TrainConfig` the arguments ask for. Settings not given come from the saved run (``--resume``),
    else from the preset's recipe (:meth:`TrainConfig.recipe`), else from the defaults."""
    from pathlib import Path

    from sdp.training import TrainConfig

    given = {k: getattr(args, k) for k in _FIELDS if getattr(args, k, None) is not None}
    if args.policy_set:
        given["policy_overrides"] = dict(args.policy_set)
    for k, v in args.train_set or []:
        given[k] = _json_or_str(v)
    saved = Path(args.out) / "train_config.json"
    base = {}
    if args.resume and saved.is_file():
        base = json.loads(saved.read_text())
    elif "data" not in given:
        raise SystemExit("sdp train: --data is required (unless --resume continues a run that has a train_config.json)")
    else:
        base = TrainConfig.recipe(given.get("policy", "sdp"), given.get("preset"))
    merged = {**base, **given, "out": args.out}
    unknown = sorted(set(merged) - set(TrainConfig.__dataclass_fields__))
    if unknown:
        raise SystemExit(f"sdp train: unknown TrainConfig fields {unknown}")
    return TrainConfig.from_dict(merged)


def run(args) -> int:
    import logging

    from sdp.training import train

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    config = config_from_args(args)
    result = train(config)
    from accelerate import PartialState

    if PartialState().is_main_process:
        last = sum(loss for _, loss in result.losses[-50:]) / max(1, len(result.losses[-50:]))
        print(f"trained {result.step} steps in {result.seconds:.0f} s (data {result.data_seconds:.1f} s, "
              f"steps {result.step_seconds:.1f} s); final loss {last:.4f}")
        print(f"policy saved to {result.policy_dir}")
    return 0
