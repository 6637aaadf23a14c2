"""The ``KEY=VALUE`` argument type that ``sdp train`` and ``sdp quickstart`` share."""

import argparse

import pytest

from sdp.cli import build_parser
from sdp.cli._args import key_value


def test_key_value_splits_at_the_first_equals_sign_and_strips():
    assert key_value(" horizon = 16 ") == ("horizon", "16")
    assert key_value("name=a=b") == ("name", "a=b")
    assert key_value("empty=") == ("empty", "")
    with pytest.raises(argparse.ArgumentTypeError, match="expected KEY=VALUE, got 'novalue'"):
        key_value("novalue")


@pytest.mark.parametrize("command", [["train", "--out", "run"], ["quickstart"]])
def test_train_and_quickstart_parse_set_with_it(command):
    args = build_parser().parse_args([*command, "--set", "horizon=16", "--set", "n_points = 512"])
    assert args.policy_overrides == [("horizon", "16"), ("n_points", "512")]  # both: their config field's name
