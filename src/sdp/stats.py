"""Confidence intervals for success rates."""

from __future__ import annotations

import math

__all__ = ["wilson_interval", "format_rate"]


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` of a binomial proportion (95 % for the default ``z``).

    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or ``trials`` successes."""
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got {successes} of {trials}")
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def format_rate(successes: int, trials: int) -> str:
    """``"62% [48-74]"``: the rate and its 95 % Wilson interval, in percent."""
    lo, hi = wilson_interval(successes, trials)
    return f"{100 * successes / trials:.0f}% [{100 * lo:.0f}-{100 * hi:.0f}]"
