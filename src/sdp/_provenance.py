"""Where a result came from: the source commit and the hash of a file."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

__all__ = ["source_commit", "file_sha256", "untracked_files"]


def source_commit() -> str:
    """The git commit of the source tree this package runs from, with ``+dirty`` when tracked files differ from it;
    ``"unknown"`` outside a git checkout."""
    root = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--", "."],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "") if head else "unknown"


def untracked_files(folder: str | Path, suffix: str = ".json") -> list[Path]:
    """Files ending in ``suffix`` under ``folder`` that git does not track (and does not ignore), sorted; ``[]``
    outside a git checkout. A document regenerated from such a file differs from what a clean clone regenerates."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    try:
        out = subprocess.run(["git", "-C", str(folder), "ls-files", "--others", "--exclude-standard", "--full-name",
                              "-z", "--", "."], capture_output=True, text=True, timeout=30, check=True).stdout
        top = subprocess.run(["git", "-C", str(folder), "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return []
    return sorted(Path(top) / name for name in out.split("\0") if name.endswith(suffix))


def file_sha256(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()
