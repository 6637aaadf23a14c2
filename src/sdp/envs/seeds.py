"""The three seed ranges of the benchmark, disjoint: demonstrations, tuning, evaluation.

- :data:`DEMO_SEEDS` ``[0, 100000)``: demonstration collection (``sdp collect --seed``; attempt ``j``: ``seed + j``).
- :data:`TUNING_SEEDS` ``[100000, 200000)``: closed-loop episodes that any choice may look at (recipe screening,
  baselines' settings, training length). Every result before the results records (docs/results_history.md) was
  evaluated here, and the recipe was chosen here, so this range is spent for evaluation.
- :data:`EVAL_SEEDS` ``[200000, 300000)``: evaluation, fresh: the default of ``sdp eval``, ``sdp compare`` and the
  quickstart, never used for a choice.

Episode ``e`` of an evaluation from seed ``s`` resets with ``s + e`` at every tilt level (the same placement in the
table frame). :func:`check_seeds` refuses a span that leaves its range, and :func:`seed_range` names the range of a
seed, so tables can refuse to mix them.
"""

from __future__ import annotations

__all__ = ["DEMO_SEEDS", "TUNING_SEEDS", "EVAL_SEEDS", "SEED_RANGES", "TUNING_SEED", "EVAL_SEED", "seed_range",
           "check_seeds"]

DEMO_SEEDS = range(0, 100_000)
TUNING_SEEDS = range(100_000, 200_000)
EVAL_SEEDS = range(200_000, 300_000)
SEED_RANGES: dict[str, range] = {"demo": DEMO_SEEDS, "tuning": TUNING_SEEDS, "evaluation": EVAL_SEEDS}
TUNING_SEED = TUNING_SEEDS.start
EVAL_SEED = EVAL_SEEDS.start


def seed_range(seed: int) -> str:
    """``"demo"``, ``"tuning"``, ``"evaluation"`` or ``"other"`` (outside the three ranges)."""
    for name, r in SEED_RANGES.items():
        if int(seed) in r:
            return name
    return "other"


def check_seeds(first: int, count: int, expect: str | None = None) -> str:
    """The range of the seeds ``first .. first + count - 1``; raises ``ValueError`` when they leave one range, or are
    not in ``expect`` (a name of :data:`SEED_RANGES`) when it is given."""
    if expect is not None and expect not in SEED_RANGES:
        raise ValueError(f"unknown seed range {expect!r}; known: {', '.join(SEED_RANGES)}")
    a, b = seed_range(first), seed_range(int(first) + max(int(count), 1) - 1)
    if a != b:
        raise ValueError(f"seeds {first}..{int(first) + int(count) - 1} span the {a} and {b} ranges "
                         f"({', '.join(f'{k}: {r.start}-{r.stop - 1}' for k, r in SEED_RANGES.items())})")
    if expect is not None and a != expect:
        r = SEED_RANGES[expect]
        raise ValueError(f"seeds {first}..{int(first) + int(count) - 1} are in the {a} range, expected {expect} "
                         f"({r.start}-{r.stop - 1})")
    return a
