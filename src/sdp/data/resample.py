"""Resample stored point clouds to the point count a policy expects, once, when a dataset is loaded.

Two methods:

- ``"fps"`` (default): deterministic farthest point sampling on xyz with the rotation-invariant start of
  :func:`sdp.geometry.pointcloud.sample_points`, the same operation the benchmark applies to its observations, so
  training clouds and evaluation clouds are sampled alike. Fewer points than asked are repeated cyclically.
- ``"random"``: a seeded uniform choice per frame (without replacement when possible); cheaper, and the same seed
  gives the same subset.

Frames that already hold ``n`` points are returned unchanged.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RESAMPLE_METHODS", "resample_point_clouds"]

RESAMPLE_METHODS = ("fps", "random")


def resample_point_clouds(points: np.ndarray, n: int, method: str = "fps", seed: int = 0) -> np.ndarray:
    """``points (T, M, D)`` -> ``(T, n, D)`` with the same dtype (xyz in the first three channels).

    Args:
        points: per-frame clouds, any ``M >= 1``.
        n: points per frame wanted.
        method: ``"fps"`` or ``"random"`` (see the module docstring).
        seed: seed of ``"random"`` (frame ``t`` uses ``(seed, t)``).
    """
    if method not in RESAMPLE_METHODS:
        raise ValueError(f"unknown point resampling method {method!r}; choose one of {RESAMPLE_METHODS}")
    if points.ndim != 3 or points.shape[2] < 3:
        raise ValueError(f"point clouds: expected shape (T, M, D >= 3), got {points.shape}")
    T, M, _ = points.shape
    if M == n:
        return points
    if M < 1:
        raise ValueError(f"point clouds have no points (shape {points.shape}); cannot resample to {n}")
    out = np.empty((T, n, points.shape[2]), dtype=points.dtype)
    if method == "fps":
        from sdp.geometry.pointcloud import sample_points

        for t in range(T):
            out[t] = sample_points(points[t], n)
        return out
    for t in range(T):
        rng = np.random.default_rng([seed, t])
        idx = rng.choice(M, size=n, replace=M < n)
        out[t] = points[t, idx]
    return out
