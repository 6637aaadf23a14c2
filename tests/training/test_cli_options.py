"""``sdp train``'s options come from :class:`TrainConfig`'s fields: none missing, defaults from the fields, and the
same configs from the same command lines as the hand-written options gave."""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from typing import Any

import pytest

from sdp.cli import build_parser
from sdp.cli._args import key_value
from sdp.cli._config_args import add_config_options, field_default, given_values
from sdp.cli.train import EXCLUDED, RENAMED, add_config_arguments, config_from_args
from sdp.training import TrainConfig

# the options of `sdp train` before they were derived from TrainConfig: every one must stay
OPTIONS = {
    "--data": "data", "--out": "out", "--policy": "policy", "--preset": "preset", "--set": "policy_overrides",
    "--steps": "steps", "--batch-size": "batch_size", "--lr": "lr", "--warmup-steps": "warmup_steps",
    "--seed": "seed", "--augment-deg": "augment_rotation_deg", "--max-demos": "max_demos",
    "--val-demos": "val_demos", "--val-every": "val_every", "--checkpoint-every": "checkpoint_every",
    "--log-every": "log_every", "--eval-task": "eval_task", "--eval-every": "eval_every",
    "--eval-episodes": "eval_episodes", "--eval-tilts": "eval_tilts", "--resume": "resume", "--cpu": "cpu",
    "--mixed-precision": "mixed_precision", "--compile": "compile", "--tf32": "tf32", "--no-ema": "ema",
    "--wandb": "wandb", "--wandb-project": "wandb_project", "--no-progress": "progress", "--threads": "threads",
    "--train-set": "train_set", "--data-cache": "data_cache", "--orientation-key": "orientation_key",
    "--config": "config_file",  # added since: settings from a file
}


def _train_parser():
    parser = argparse.ArgumentParser(prog="sdp train")
    options = add_config_arguments(parser)
    return parser, options


def _parse(*argv: str) -> TrainConfig:
    return config_from_args(build_parser().parse_args(["train", *argv]))


def test_every_field_has_an_option_or_is_excluded():
    parser, options = _train_parser()
    fields = [f.name for f in dataclasses.fields(TrainConfig)]
    with_option = {o.dest for o in options}
    missing = [name for name in fields if name not in with_option and name not in EXCLUDED]
    assert not missing, f"TrainConfig fields without an `sdp train` option: {missing} (add one, or exclude them)"
    assert not with_option & set(EXCLUDED)
    assert set(EXCLUDED) <= set(fields) and set(RENAMED) <= set(fields)
    assert len(set(EXCLUDED)) == len(EXCLUDED)
    dests = {s: a.dest for a in parser._actions for s in a.option_strings if s not in ("-h", "--help")}
    assert dests == OPTIONS


def test_every_option_shows_its_fields_default():
    parser, options = _train_parser()
    helps = {a.dest: a.help for a in parser._actions}
    assert all(a.default is None for a in parser._actions if a.dest != "help")  # the preset's recipe can fill in
    expected = {  # written out: a change of a field's default shows here
        "policy": "sdp", "steps": "20000", "batch_size": "32", "lr": "0.0001", "warmup_steps": "500",
        "augment_rotation_deg": "0", "seed": "0", "val_demos": "0", "val_every": "500",
        "checkpoint_every": "1000", "log_every": "20", "eval_every": "0", "eval_episodes": "10", "eval_tilts": "0",
        "mixed_precision": "no", "compile": "no", "wandb_project": "sdp", "threads": "torch's choice",
        "data_cache": "off", "orientation_key": "eef_quat",
    }
    assert {o.dest: o.shown_default for o in options if o.shown_default is not None} == expected
    for option in options:
        f = option.field
        assert f.metadata.get("help"), f"TrainConfig.{f.name} has no help for its option"
        assert "default" not in f.metadata["help"].replace("default {default}", ""), f"{f.name}: default typed by hand"
        default = field_default(f)
        if option.kind == "flag":
            assert option.flag == RENAMED.get(f.name, ("--no-" if default else "--") + f.name.replace("_", "-"))
            assert isinstance(default, bool) and option.shown_default is None
        elif option.shown_default is not None and default is not None:
            assert f"default {option.shown_default}" in helps[f.name]
            parsed = parser.parse_args(["--out", "R", option.flag, *option.shown_default.split()])
            assert getattr(parsed, f.name) == (list(default) if isinstance(default, tuple) else default)
    assert "(default: torch's choice)" in helps["threads"]
    assert "(default 500, at most steps/10)" in helps["warmup_steps"]


def test_no_option_default_was_lost():
    """Every default the hand-written help showed is still shown, from the field."""
    help_text = " ".join(build_parser()._subparsers._group_actions[0].choices["train"].format_help().split())
    for shown in ("optimiser steps in total (default 20000)", "samples per process per step (default 32)",
                  "AdamW learning rate (default 0.0001)", "(default 500, at most steps/10)", "randomness (default 0)",
                  "whole samples (default 0: off)", "offline action metrics (default 0)",
                  "on the validation split (default 500)", "steps between checkpoints (default 1000)",
                  "steps between log entries (default 20)", "(default 0: only at the end)",
                  "in those evaluations (default 10)", "in degrees (default 0)",
                  "autocast precision on GPUs (default no)",
                  "or no (default no)", "wandb project (default sdp)", "registered policy name (default sdp)",
                  "(default: torch's choice)", "--set KEY=VALUE override a policy config field (repeatable)",
                  "--no-ema save the raw weights instead of their EMA", "--no-progress no progress bar",
                  "--out RUN_DIR run folder", "--data FILE [FILE ...]", "--compile BACKEND"):
        assert shown in help_text, shown


def test_command_lines_give_the_same_configs_as_before(tmp_path):
    assert _parse("--data", "a.hdf5", "--out", "R") == TrainConfig(data=("a.hdf5",), out="R")
    many = _parse(
        "--data", "a.hdf5", "b.hdf5", "--out", "R", "--policy", "sdp", "--steps", "5", "--batch-size", "4",
        "--lr", "3e-4", "--warmup-steps", "2", "--seed", "9", "--augment-deg", "30", "--max-demos", "6",
        "--val-demos", "2", "--val-every", "3", "--checkpoint-every", "4", "--log-every", "1", "--eval-task", "lift",
        "--eval-every", "5", "--eval-episodes", "2", "--eval-tilts", "0", "15.5", "--cpu", "--mixed-precision", "bf16",
        "--compile", "eager", "--tf32", "--no-ema", "--wandb", "--wandb-project", "p", "--no-progress",
        "--threads", "3")
    assert many == TrainConfig(
        data=("a.hdf5", "b.hdf5"), out="R", policy="sdp", steps=5, batch_size=4, lr=3e-4, warmup_steps=2, seed=9,
        augment_rotation_deg=30.0, max_demos=6, val_demos=2, val_every=3, checkpoint_every=4, log_every=1,
        eval_task="lift", eval_every=5, eval_episodes=2, eval_tilts=(0.0, 15.5), cpu=True, mixed_precision="bf16",
        compile="eager", tf32=True, ema=False, wandb=True, wandb_project="p", progress=False, threads=3)
    sets = _parse("--data", "a.hdf5", "--out", "R", "--set", "n_points=64", "--set", "lmax = 2",
                  "--train-set", "ema_power=0.5", "--train-set", "betas=[0.9, 0.99]", "--train-set", "resample=random")
    assert sets == TrainConfig(data=("a.hdf5",), out="R", policy_overrides={"n_points": "64", "lmax": "2"},
                               ema_power=0.5, betas=(0.9, 0.99), resample="random")
    # --train-set comes after --set
    assert _parse("--data", "a", "--out", "R", "--set", "a=1", "--train-set", 'policy_overrides={"b": 2}'
                  ).policy_overrides == {"b": 2}
    # the preset's recipe fills in what is not given
    assert _parse("--data", "a.hdf5", "--out", "R", "--policy", "tiny", "--preset", "test", "--steps", "10") == \
        TrainConfig(data=("a.hdf5",), out="R", policy="tiny", preset="test", steps=10, batch_size=2, lr=2e-3, threads=1)
    # --resume: the saved run's settings, then the command line's
    run = tmp_path / "run"
    run.mkdir()
    (run / "train_config.json").write_text(json.dumps({"data": ["old.hdf5"], "out": "elsewhere", "steps": 7,
                                                       "lr": 0.5}))
    assert _parse("--out", str(run), "--resume", "--batch-size", "3") == \
        TrainConfig(data=("old.hdf5",), out=str(run), steps=7, lr=0.5, batch_size=3, resume=True)


def test_config_file_gives_settings_and_the_command_line_overrides_it(tmp_path):
    yaml_file = tmp_path / "recipe.yaml"
    yaml_file.write_text("data: [a.hdf5]\npolicy: tiny\npreset: test\nsteps: 40\nlr: 0.01\nout: ignored\n"
                         "policy_overrides: {n_points: 64}\n")
    assert _parse("--config", str(yaml_file), "--out", "R", "--steps", "5") == TrainConfig(
        data=("a.hdf5",), out="R", policy="tiny", preset="test", steps=5, lr=0.01, batch_size=2, threads=1,
        policy_overrides={"n_points": 64})  # the recipe fills what neither gives; the file's out is ignored
    # a run's train_config.json is a config file: the same run, another folder and seed
    first = TrainConfig(data=("a.hdf5",), out="runs/a", steps=7, lr=0.5, batch_size=3, seed=0)
    saved = tmp_path / "train_config.json"
    saved.write_text(json.dumps(first.to_dict()))
    again = _parse("--config", str(saved), "--out", "runs/b", "--seed", "1")
    assert again == TrainConfig(**{**first.to_dict(), "data": ("a.hdf5",), "out": "runs/b", "seed": 1})
    for text, suffix, message in (("[1, 2]", ".yaml", "must hold a map"), ("{", ".json", "not valid JSON"),
                                  ("a: [", ".yml", "not valid YAML"), ("{\"nope\": 1}", ".json", "unknown")):
        bad = tmp_path / f"bad{suffix}"
        bad.write_text(text)
        with pytest.raises(SystemExit, match=message):
            _parse("--config", str(bad), "--out", "R", "--data", "a")
    with pytest.raises(SystemExit, match="no such file"):
        _parse("--config", str(tmp_path / "missing.yaml"), "--out", "R")


def test_command_line_errors_stay():
    with pytest.raises(SystemExit, match="--data is required"):
        _parse("--out", "R")
    with pytest.raises(SystemExit, match="unknown TrainConfig fields"):
        _parse("--data", "a", "--out", "R", "--train-set", "nope=1")
    for bad in (["--data", "a"], ["--out", "R", "--set", "novalue"], ["--out", "R", "--mixed-precision", "fp8"],
                ["--out", "R", "--steps", "1.5"]):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["train", *bad])


def test_building_the_command_line_does_not_import_torch():
    code = "import sys, sdp.cli; sdp.cli.build_parser(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"


# the generic helper, on a dataclass of every kind of field it handles


@dataclasses.dataclass
class _Example:
    name: str = dataclasses.field(metadata={"help": "a name"})
    count: int = dataclasses.field(default=3, metadata={"help": "how many"})
    scale: float | None = dataclasses.field(default=None, metadata={"help": "a scale", "none": "automatic"})
    pair: tuple[float, float] = (1.0, 2.5)
    items: list[int] = dataclasses.field(default_factory=list)
    quiet: bool = False
    loud: bool = dataclasses.field(default=True, metadata={"help": "keep it down"})
    extras: dict[str, Any] = dataclasses.field(default_factory=dict)
    mode: str = dataclasses.field(default="a", metadata={"help": "mode {default} or b", "choices": ("a", "b")})
    skipped: object = None


def test_add_config_options_of_every_kind():
    parser = argparse.ArgumentParser()
    options = add_config_options(parser, _Example, exclude=("skipped",), flags={"items": "--item"},
                                 extra={"name": {"required": True}}, key_value=key_value)
    assert [o.flag for o in options] == ["--name", "--count", "--scale", "--pair", "--item", "--quiet", "--no-loud",
                                         "--extras", "--mode"]
    helps = {a.dest: a.help for a in parser._actions}
    assert helps["name"] == "a name" and helps["count"] == "how many (default 3)"
    assert helps["scale"] == "a scale (default: automatic)" and helps["pair"] == "(default 1 2.5)"
    assert helps["items"] is None and helps["quiet"] is None and helps["loud"] == "keep it down"
    assert helps["extras"] == "(repeatable)" and helps["mode"] == "mode a or b"
    assert given_values(parser.parse_args(["--name", "x"]), options) == {"name": "x"}
    args = parser.parse_args(["--name", "x", "--count", "4", "--scale", "0.5", "--pair", "3", "4", "--item", "1", "2",
                              "--quiet", "--no-loud", "--extras", "k=v", "--extras", "j=w", "--mode", "b"])
    assert given_values(args, options) == {"name": "x", "count": 4, "scale": 0.5, "pair": [3.0, 4.0], "items": [1, 2],
                                           "quiet": True, "loud": False, "extras": {"k": "v", "j": "w"}, "mode": "b"}
    for bad in (["--count", "x"], ["--pair", "1"], ["--mode", "c"], []):
        with pytest.raises(SystemExit):
            parser.parse_args(["--name", "x", *bad] if bad else bad)


def test_add_config_options_refuses_what_it_cannot_map():
    with pytest.raises(TypeError, match="skipped"):
        add_config_options(argparse.ArgumentParser(), _Example, key_value=key_value)
    with pytest.raises(TypeError, match="extras"):  # a dict field needs a KEY=VALUE parser
        add_config_options(argparse.ArgumentParser(), _Example, exclude=("skipped",))
    with pytest.raises(ValueError, match="nope"):
        add_config_options(argparse.ArgumentParser(), _Example, exclude=("skipped", "nope"), key_value=key_value)


def test_defaults_are_shown_as_the_same_numbers():
    @dataclasses.dataclass
    class Numbers:
        big: float = 1234567.0
        small: float = 1e-8
        half: float = 0.5
        ints: tuple[int, ...] = (1, 2)

    options = add_config_options(argparse.ArgumentParser(), Numbers)
    assert [o.shown_default for o in options] == ["1234567.0", "1e-08", "0.5", "1 2"]


def test_choice_names_agree_with_what_they_name():
    from sdp.training.config import _PRECISIONS
    from sdp.training.precision import AUTOCAST_DTYPES

    assert set(_PRECISIONS) == set(AUTOCAST_DTYPES)
