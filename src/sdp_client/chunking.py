"""The bookkeeping of real-time chunking, in NumPy (the torch-free client uses it; :mod:`sdp.policies.guidance`
samples with it).

Steps and indices: a chunk predicted from the observation of control step ``r`` holds at index ``i`` the action for
step ``r - (To - 1) + i`` (index ``To - 1`` is the action for step ``r``). When the next chunk is requested at step
``s``, the previous plan covers its indices ``i`` with ``0 <= i + (s - r) < H``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["soft_mask", "aligned_plan"]


def soft_mask(horizon: int, frozen: int, overlap: int) -> np.ndarray:
    """The soft mask ``(horizon,)`` float64 of real-time chunking (Black, Galliker and Levine, 2025): 1 on the first
    ``frozen`` indices, an exponential decay ``c (e^c - 1) / (e - 1)`` over ``frozen .. overlap - 1`` with ``c``
    running linearly from near 1 down towards 0, and 0 from ``overlap`` on."""
    if not 0 <= frozen <= overlap <= horizon:
        raise ValueError(f"the soft mask needs 0 <= frozen <= overlap <= horizon, got frozen={frozen}, "
                         f"overlap={overlap}, horizon={horizon}")
    w = np.zeros(horizon)
    w[:frozen] = 1.0
    n = overlap - frozen
    if n > 0:
        c = np.arange(n, 0, -1) / (n + 1)
        w[frozen:overlap] = c * np.expm1(c) / math.expm1(1.0)
    return w


def aligned_plan(chunk: np.ndarray, chunk_step: int, step: int, n_obs_steps: int,
                 committed: int) -> tuple[np.ndarray, np.ndarray]:
    """The previous ``chunk (B, H, ...)`` (predicted at step ``chunk_step``) re-indexed for a chunk requested at
    ``step``, and its soft mask ``(H,)``.

    ``committed``: actions the robot will execute from the previous plan from ``step`` on whatever the new chunk
    says (the actions left in its queue). Frozen are the ``n_obs_steps - 1`` past steps and the committed ones;
    the weights decay over the rest of the previous chunk. Indices the previous chunk does not cover hold its last
    action, with weight 0."""
    h = chunk.shape[1]
    shift = step - chunk_step
    if shift < 0:
        raise ValueError(f"the previous chunk is from step {chunk_step}, after the request's step {step}")
    overlap = max(0, h - shift)
    frozen = min(n_obs_steps - 1 + committed, overlap)
    index = np.minimum(np.arange(h) + shift, h - 1)
    return chunk[:, index], soft_mask(h, frozen, overlap)
