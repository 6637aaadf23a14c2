"""Crash-safe training checkpoints and the random-number state that makes a resumed run repeat an uninterrupted one.

A checkpoint is one ``torch.save`` file, written to a temporary file in the same folder, flushed to disk and renamed
over the previous one (``os.replace`` is atomic), so a kill at any moment leaves either the old or the new checkpoint,
never a torn one. A small JSON sidecar (``last.json``: step, time) is written the same way after it (a kill between
the two renames leaves it one checkpoint behind: ``last.pt`` is the truth). Temporary files that a kill left behind
are deleted after the next complete write.

Randomness: every training step reseeds torch, NumPy and Python from ``(seed, step, rank)`` (:func:`seed_step`), so
the noise, timesteps and augmentation of step ``k`` do not depend on what ran before it; the generator states are also
saved and restored (:func:`rng_state` / :func:`set_rng_state`) for anything random between steps.
"""

from __future__ import annotations

import json
import os
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sdp._atomic import atomic_write, atomic_write_bytes

__all__ = ["save_checkpoint", "load_checkpoint", "read_checkpoint_info", "rng_state", "set_rng_state", "seed_step",
           "CHECKPOINT_NAME"]

CHECKPOINT_NAME = "last.pt"
_FORMAT = 1


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save_checkpoint(directory: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Atomically write ``state`` (must hold ``"step"``) to ``directory/last.pt`` and ``directory/last.json``."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    path = d / CHECKPOINT_NAME
    atomic_write(path, lambda f: torch.save({"format": _FORMAT, **state}, f))
    info = {"step": int(state["step"]), "time": time.time(), "file": CHECKPOINT_NAME}
    atomic_write_bytes(d / "last.json", json.dumps(info).encode())
    _fsync_dir(d)
    _remove_stale_temporaries(d)
    return path


def _remove_stale_temporaries(directory: Path) -> None:
    """Delete the temporary files of earlier writes that a kill interrupted (each as large as a checkpoint); called
    after a complete write, when every temporary file left in the folder is stale (one writer per run folder)."""
    for pattern in (f".{CHECKPOINT_NAME}.*.tmp", ".last.json.*.tmp"):
        for p in directory.glob(pattern):
            p.unlink(missing_ok=True)


def load_checkpoint(directory: str | os.PathLike) -> dict[str, Any] | None:
    """The state in ``directory/last.pt`` (tensors on the CPU), or ``None`` when there is none."""
    path = Path(directory) / CHECKPOINT_NAME
    if not path.is_file():
        return None
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a checkpoint that cannot be read must not be silently replaced
        raise RuntimeError(f"checkpoint {path} cannot be read ({e}); move it away to start the run afresh") from e
    if state.get("format") != _FORMAT:
        raise RuntimeError(f"checkpoint {path} has format {state.get('format')!r}, expected {_FORMAT}")
    return state


def read_checkpoint_info(directory: str | os.PathLike) -> dict[str, Any] | None:
    """The JSON sidecar of the latest checkpoint (``step``, ``time``), or ``None``."""
    path = Path(directory) / "last.json"
    return json.loads(path.read_text()) if path.is_file() else None


def rng_state() -> dict[str, Any]:
    """Torch (CPU and CUDA), NumPy and Python generator states, in types ``torch.load(weights_only=True)`` accepts."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "gauss": float(gauss)},
        "python": {"version": version, "internal": list(internal), "gauss_next": gauss_next},
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Inverse of :func:`rng_state`."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["internal"]), p["gauss_next"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def seed_step(seed: int, step: int, rank: int = 0) -> None:
    """Seed torch (all devices), NumPy and Python from ``(seed, step, rank)`` (distinct streams, no collisions)."""
    s = int(np.random.SeedSequence([seed, step, rank]).generate_state(1, dtype=np.uint64)[0])
    torch.manual_seed(s)
    np.random.seed(s % 2**32)
    random.seed(s)
