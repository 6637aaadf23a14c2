"""``sdp train``: train a policy on hdf5 demonstrations (a thin layer over :func:`sdp.training.train`).

Data-parallel on several GPUs or machines: ``accelerate launch [--num_processes N] -m sdp train ...`` or
``torchrun --nproc_per_node N -m sdp train ...`` (``--batch-size`` is per process). Settings not given come from
a settings file (``--config FILE``: YAML or JSON, e.g. the ``train_config.json`` of another run), else the saved run
(``--resume``), else from the preset's recipe, else from the defaults below.
"""

from __future__ import annotations

import argparse
import json

from ._args import key_value

COMMAND = "train"
HELP = "train a policy on demonstrations (hdf5) into a run folder"
DESCRIPTION = __doc__


# TrainConfig fields without an option of their own (``--train-set FIELD=VALUE`` sets them, and any other field).
EXCLUDED = ("betas", "weight_decay", "adam_eps", "lr_schedule", "grad_clip_norm", "ema_power", "ema_max_decay",
            "ema_min_decay", "ema_inv_gamma", "ema_update_after_step", "resample", "val_windows", "eval_seed",
            "ddp_find_unused_parameters")
# Options whose name is not the field's (``--field-name``, ``--no-field-name`` for a flag that defaults to True).
RENAMED = {"augment_rotation_deg": "--augment-deg", "policy_overrides": "--set"}
# More argparse settings of some options.
_ARGPARSE = {"data": {"metavar": "FILE"}, "out": {"metavar": "RUN_DIR", "required": True},
             "policy_overrides": {"metavar": "KEY=VALUE"}, "compile": {"metavar": "BACKEND"},
             "data_cache": {"metavar": "off|auto|DIR"}}


def add_config_arguments(parser: argparse.ArgumentParser) -> list:
    """Add the options of :class:`TrainConfig`'s fields (and ``--train-set``) to ``parser``; returns the
    :class:`~sdp.cli._config_args.ConfigOption` of each field."""
    from sdp.training.config import TrainConfig

    from ._config_args import add_config_options

    options = add_config_options(parser, TrainConfig, exclude=EXCLUDED, flags=RENAMED, extra=_ARGPARSE,
                                 key_value=key_value)
    parser.add_argument("--train-set", dest="train_set", type=key_value, action="append", metavar="KEY=VALUE",
                        help="set any TrainConfig field (value parsed as JSON, else taken as a string), "
                        "e.g. ema_power=0.5")
    parser.add_argument("--config", dest="config_file", metavar="FILE",
                        help="TrainConfig settings from a YAML or JSON file (a run's train_config.json works); the "
                        "command line overrides it, its 'out' is ignored")
    parser.set_defaults(_config_options=options)
    return options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser)


def _json_or_str(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def read_config_file(path: str) -> dict:
    """The settings of a YAML or JSON file (a map of TrainConfig fields); a clear error for anything else."""
    from pathlib import Path

    file = Path(path)
    if not file.is_file():
        raise SystemExit(f"sdp train: --config {path}: no such file")
    text = file.read_text()
    kind = "JSON" if file.suffix.lower() == ".json" else "YAML"
    try:
        if kind == "JSON":
            settings = json.loads(text)
        else:
            import yaml  # a dependency of accelerate

            settings = yaml.safe_load(text)
    except Exception as e:  # noqa: BLE001 - json.JSONDecodeError or yaml.YAMLError
        raise SystemExit(f"sdp train: --config {path} is not valid {kind}: {e}") from e
    if not isinstance(settings, dict):
        raise SystemExit(f"sdp train: --config {path} must hold a map of TrainConfig fields, found "
                         f"{type(settings).__name__}")
    settings.pop("out", None)  # the run folder is always the command line's
    return settings


def config_from_args(args):
    """The :class:`TrainConfig` the arguments ask for. Settings not given come from ``--config FILE``, else the
    saved run (``--resume``), else from the preset's recipe (:meth:`TrainConfig.recipe`), else from the defaults."""
    from pathlib import Path

    from sdp.training import TrainConfig

    from ._config_args import field_default, given_values

    given = given_values(args, args._config_options)
    for k, v in args.train_set or []:
        given[k] = _json_or_str(v)
    from_file = read_config_file(args.config_file) if getattr(args, "config_file", None) else {}
    wanted = {**from_file, **given}
    saved = Path(args.out) / "train_config.json"
    base = {}
    if args.resume and saved.is_file():
        base = json.loads(saved.read_text())
    elif "data" not in wanted:
        raise SystemExit("sdp train: --data is required (unless --config gives it or --resume continues a run that "
                         "has a train_config.json)")
    else:
        fields = TrainConfig.__dataclass_fields__
        base = TrainConfig.recipe(wanted.get("policy", field_default(fields["policy"])), wanted.get("preset"))
    merged = {**base, **wanted, "out": args.out}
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
