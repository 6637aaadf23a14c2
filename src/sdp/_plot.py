"""Figures for reports: matplotlib on the Agg backend (no screen needed), saved atomically as PNG."""

from __future__ import annotations

import io
from pathlib import Path

from sdp._atomic import atomic_write_bytes

__all__ = ["pyplot", "save_figure", "interval_error_bars"]


def pyplot():
    """``matplotlib.pyplot`` with the Agg backend selected (unless the program already chose one)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path) -> Path:
    """Write ``fig`` as PNG to ``path`` (temporary file + rename: a kill never leaves half a PNG) and close it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    pyplot().close(fig)
    atomic_write_bytes(Path(path), buf.getvalue())
    return Path(path)


def interval_error_bars(rates_percent, intervals) -> list[list[float]]:
    """matplotlib's ``yerr`` (below, above) of rates in percent and their intervals as fractions ``(lo, hi)``, clamped
    at 0: at 0 % or 100 % the interval's end equals the rate up to rounding, and matplotlib refuses a negative bar."""
    return [[max(0.0, v - 100.0 * lo) for v, (lo, _) in zip(rates_percent, intervals)],
            [max(0.0, 100.0 * hi - v) for v, (_, hi) in zip(rates_percent, intervals)]]
