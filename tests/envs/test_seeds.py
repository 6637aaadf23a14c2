"""The three seed ranges (sdp.envs.seeds) are disjoint and checked."""

import pytest

from sdp.envs.seeds import DEMO_SEEDS, EVAL_SEED, EVAL_SEEDS, TUNING_SEEDS, check_seeds, seed_range


def test_ranges_are_disjoint_and_named():
    ranges = [DEMO_SEEDS, TUNING_SEEDS, EVAL_SEEDS]
    for i, a in enumerate(ranges):
        for b in ranges[i + 1:]:
            assert a.stop <= b.start
    assert seed_range(0) == "demo" and seed_range(100_000) == "tuning" and seed_range(EVAL_SEED) == "evaluation"
    assert seed_range(10**7) == "other"


def test_check_seeds_refuses_spans_and_wrong_ranges():
    assert check_seeds(EVAL_SEED, 50, "evaluation") == "evaluation"
    with pytest.raises(ValueError, match="span the tuning and evaluation ranges"):
        check_seeds(EVAL_SEED - 10, 50)
    with pytest.raises(ValueError, match="expected evaluation"):
        check_seeds(100_000, 50, "evaluation")
    with pytest.raises(ValueError, match="unknown seed range"):
        check_seeds(0, 1, "test")
