"""Figures for reports: matplotlib on the Agg backend (no screen needed), saved atomically as PNG."""

from __future__ import annotations

import io
from pathlib import Path

from sdp._atomic import atomic_write_bytes

__all__ = ["pyplot", "save_figure"]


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
