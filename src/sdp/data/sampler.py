"""Which windows go into training batch ``k``: a pure function of ``(seed, k)``, so a resumed run sees the same data.

The stream of window indices is the concatenation of seeded permutations
``perm(seed, epoch 0), perm(seed, epoch 1), ...`` of ``range(n_windows)``. Global batch ``k`` is the slice
``[k G, (k + 1) G)`` of that stream with ``G = batch_size * num_replicas``; process ``rank`` takes its own
``batch_size`` entries of it, so data-parallel processes see disjoint samples and together see exactly what one process
with batch ``G`` would. Every window appears once per epoch.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BatchStream"]


class BatchStream:
    """Deterministic, resumable batch indices.

    Args:
        n_windows: dataset size ``W`` (``>= 1``).
        batch_size: samples per process per step.
        seed: permutation seed.
        num_replicas: data-parallel processes; rank: this process, ``0 <= rank < num_replicas``.
    """

    def __init__(self, n_windows: int, batch_size: int, seed: int = 0, num_replicas: int = 1, rank: int = 0):
        if n_windows < 1:
            raise ValueError(f"BatchStream needs at least one window, got {n_windows}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if not 0 <= rank < num_replicas:
            raise ValueError(f"rank {rank} outside [0, {num_replicas})")
        self.n_windows, self.batch_size, self.seed = int(n_windows), int(batch_size), int(seed)
        self.num_replicas, self.rank = int(num_replicas), int(rank)
        self.step = 0
        self._perms: dict[int, np.ndarray] = {}

    def _perm(self, epoch: int) -> np.ndarray:
        if epoch not in self._perms:
            if len(self._perms) > 4:
                self._perms.pop(min(self._perms))
            self._perms[epoch] = np.random.default_rng([self.seed, epoch]).permutation(self.n_windows)
        return self._perms[epoch]

    def indices(self, step: int) -> np.ndarray:
        """Window indices ``(batch_size,)`` of this process for training step ``step``."""
        start = (step * self.num_replicas + self.rank) * self.batch_size
        pos = np.arange(start, start + self.batch_size, dtype=np.int64)
        epochs, offsets = np.divmod(pos, self.n_windows)
        out = np.empty_like(pos)
        for e in np.unique(epochs):
            sel = epochs == e
            out[sel] = self._perm(int(e))[offsets[sel]]
        return out

    def epoch(self, step: int | None = None) -> float:
        """Epochs of data consumed (all processes together) after ``step`` steps."""
        step = self.step if step is None else step
        return step * self.batch_size * self.num_replicas / self.n_windows

    def __iter__(self):
        return self

    def __next__(self) -> np.ndarray:
        out = self.indices(self.step)
        self.step += 1
        return out

    def state_dict(self) -> dict:
        return {"step": self.step, "seed": self.seed, "n_windows": self.n_windows, "batch_size": self.batch_size,
                "num_replicas": self.num_replicas}

    def load_state_dict(self, state: dict) -> None:
        """Continue from a saved position; the seed, dataset size and batch size must match (else the data differs)."""
        for key in ("seed", "n_windows", "batch_size"):
            if int(state[key]) != getattr(self, key):
                raise ValueError(f"cannot resume the batch stream: saved {key}={state[key]} but this run has "
                                 f"{key}={getattr(self, key)}")
        self.step = int(state["step"])
