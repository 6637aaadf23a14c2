"""Sequence windows over concatenated episodes, with Diffusion Policy-style padding at the episode ends.

A window of length ``H`` (the horizon) starts at frame ``s`` of its episode (``T`` frames). Start offsets run from
``-pad_before`` to ``T - H + pad_after``; frames outside ``[0, T)`` repeat the first or last frame. With the defaults
``pad_before = To - 1`` and ``pad_after = n_action_steps - 1``, the first window's observations are
``[o0, o0]`` (To = 2) and its actions ``[a0, a0, a1, ...]``; the last window still holds ``n_action_steps``
actions that are not padding after its last observation. An episode shorter than that gets one window at
``s = -pad_before`` so that no demonstration is dropped.

Observation frames of a window are its first ``To`` entries, action frames all ``H`` entries (index ``To - 1`` is the
action issued at the current observation, as in :meth:`sdp.policies.base.Policy.select_action`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["window_starts", "window_frames"]


def window_starts(lengths: list[int] | np.ndarray, horizon: int, pad_before: int, pad_after: int) -> np.ndarray:
    """``(W, 2)`` int64 rows ``(episode, start)`` of every window; ``start`` may be negative (padding).

    Args:
        lengths: frames per episode, each ``>= 1``.
        horizon: window length ``H``.
        pad_before, pad_after: how far windows may reach past the first and last frame, ``>= 0``.
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if pad_before < 0 or pad_after < 0:
        raise ValueError(f"pad_before and pad_after must be >= 0, got {pad_before}, {pad_after}")
    rows = []
    for ep, T in enumerate(lengths):
        T = int(T)
        if T < 1:
            raise ValueError(f"episode {ep} has {T} frames; need at least 1")
        lo = -pad_before
        hi = max(T - horizon + pad_after, lo)
        starts = np.arange(lo, hi + 1, dtype=np.int64)
        rows.append(np.stack([np.full_like(starts, ep), starts], axis=1))
    if not rows:
        return np.zeros((0, 2), dtype=np.int64)
    return np.concatenate(rows, axis=0)


def window_frames(starts: np.ndarray, lengths: np.ndarray, offsets: np.ndarray, horizon: int) -> np.ndarray:
    """Global frame indices ``(W, H)`` of each window, clipped into its episode (padding repeats the end frames).

    Args:
        starts: ``(W, 2)`` rows ``(episode, start)`` from :func:`window_starts`.
        lengths: ``(E,)`` frames per episode; offsets: ``(E,)`` index of each episode's first frame in the
            concatenation.
        horizon: ``H``.
    """
    ep, s = starts[:, 0], starts[:, 1]
    local = s[:, None] + np.arange(horizon, dtype=np.int64)[None, :]  # (W, H)
    local = np.clip(local, 0, (np.asarray(lengths, dtype=np.int64)[ep] - 1)[:, None])
    return np.asarray(offsets, dtype=np.int64)[ep][:, None] + local
