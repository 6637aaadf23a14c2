"""Point-cloud operations: depth to points, workspace crop, table-plane removal, farthest point sampling.

Conventions:

- Pixel coordinates follow OpenCV: ``u`` to the right (columns), ``v`` down (rows), pixel centres at
  ``(col + 0.5, row + 0.5)``.
- Camera frame follows OpenCV: ``x`` right, ``y`` down, ``z`` forward (along the optical axis). ``depth`` is the ``z``
  coordinate in that frame (metres), not the range along the ray.
- ``K`` is the 3x3 intrinsics matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
- ``cam_to_world`` is a 4x4 homogeneous transform taking camera-frame points to the world frame.

All functions take and return NumPy arrays; points are ``(N, 3)`` float, coloured points ``(N, 6)`` with rgb in [0, 1].
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "intrinsics_from_fovy",
    "depth_to_points",
    "crop_box",
    "plane_distance",
    "remove_plane",
    "farthest_point_sampling",
    "farthest_point_sampling_reference",
    "fps_start_index",
    "sample_points",
    "RayBackProjector",
]


def intrinsics_from_fovy(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """Pinhole intrinsics ``(3, 3)`` of a camera with vertical field of view ``fovy_deg`` and square pixels."""
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    f = 0.5 * height / np.tan(np.deg2rad(fovy_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def _valid_depth(flat: np.ndarray, max_depth: float | None) -> np.ndarray:
    """Mask ``(H W,)`` of the pixels of a flat depth image that hold a point: finite, positive, below ``max_depth``."""
    valid = np.isfinite(flat) & (flat > 0)
    if max_depth is not None:
        valid &= flat < max_depth
    return valid


def depth_to_points(depth: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray | None = None,
                    max_depth: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Back-project a depth image to 3-D points.

    Args:
        depth: ``(H, W)`` metres along the optical axis; ``0``, non-finite or ``>= max_depth`` pixels are dropped.
        K: ``(3, 3)`` intrinsics.
        cam_to_world: ``(4, 4)`` camera pose (OpenCV camera frame -> world); identity when ``None``.
        max_depth: optional far limit (metres), for example the renderer's far clipping plane.

    Returns:
        ``points (M, 3)`` in the world frame (float64) and ``index (M,)``, the flat pixel indices (``row * W + col``)
        they came from, so that colours can be gathered with ``rgb.reshape(-1, 3)[index]``.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {depth.shape}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must be (3, 3), got {K.shape}")
    H, W = depth.shape
    flat = depth.reshape(-1)
    index = np.flatnonzero(_valid_depth(flat, max_depth))
    z = flat[index].astype(np.float64)
    rows, cols = np.divmod(index, W)
    x = (cols + 0.5 - K[0, 2]) / K[0, 0] * z
    y = (rows + 0.5 - K[1, 2]) / K[1, 1] * z
    pts = np.stack([x, y, z], axis=-1)
    if cam_to_world is not None:
        T = np.asarray(cam_to_world, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"cam_to_world must be (4, 4), got {T.shape}")
        pts = pts @ T[:3, :3].T + T[:3, 3]
    return pts, index


class RayBackProjector:
    """Fast back-projection for a camera of fixed intrinsics: the pixel rays are computed once.

    ``project(depth, cam_to_world)`` gives the same points as :func:`depth_to_points` (its reference path), in float32.
    With ``cam_to_world`` fixed (a stationary camera) the world-frame rays are cached too (pass ``static=True``).

    Args:
        K: ``(3, 3)`` intrinsics; width, height: image size in pixels.
    """

    def __init__(self, K: np.ndarray, width: int, height: int):
        K = np.asarray(K, dtype=np.float64)
        cols, rows = np.meshgrid(np.arange(width), np.arange(height))
        x = (cols.reshape(-1) + 0.5 - K[0, 2]) / K[0, 0]
        y = (rows.reshape(-1) + 0.5 - K[1, 2]) / K[1, 1]
        self.rays = np.stack([x, y, np.ones_like(x)], axis=-1).astype(np.float32)  # (H W, 3), camera frame, z = 1
        self.shape = (height, width)
        self._cached_pose: np.ndarray | None = None
        self._world_rays: np.ndarray | None = None

    def _pose_rays(self, depth: np.ndarray, cam_to_world, static: bool) -> np.ndarray:
        """Check the image size and bring the world-frame rays ``self._world_rays (H W, 3)`` up to ``cam_to_world``
        (recomputed on every call unless ``static``, then only when the pose changes); returns the pose ``(4, 4)``
        as float64."""
        if depth.shape != self.shape:
            raise ValueError(f"depth must be {self.shape}, got {depth.shape}")
        T = np.asarray(cam_to_world, dtype=np.float64)
        if not static or self._world_rays is None or not np.array_equal(T, self._cached_pose):
            self._world_rays = self.rays @ T[:3, :3].T.astype(np.float32)
            self._cached_pose = T.copy()
        return T

    def _points(self, flat: np.ndarray, index: np.ndarray, T: np.ndarray) -> np.ndarray:
        """World-frame points ``(M, 3)`` float32 of the pixels ``index (M,)`` of the flat depth image ``flat``: the
        camera origin plus the depth times the pixel's world-frame ray (whose camera-frame ``z`` is 1)."""
        return self._world_rays[index] * flat[index, None].astype(np.float32) + T[:3, 3].astype(np.float32)

    def project(self, depth: np.ndarray, cam_to_world: np.ndarray, max_depth: float | None = None,
                static: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``points (M, 3)`` float32 in the world frame and the flat pixel ``index (M,)`` of the valid pixels."""
        T = self._pose_rays(depth, cam_to_world, static)
        flat = depth.reshape(-1)
        index = np.flatnonzero(_valid_depth(flat, max_depth))
        return self._points(flat, index, T), index

    def project_above_plane(self, depth: np.ndarray, cam_to_world: np.ndarray, normal, point_on_plane,
                            threshold: float, max_depth: float | None = None,
                            static: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`project`, keeping only the points more than ``threshold`` metres above a plane.

        The plane test runs per pixel before any point is formed (signed distance ``n.(o - c) + z n.r``), so the pixels
        of a table that fills most of the image cost almost nothing. Equals ``remove_plane`` applied to :meth:`project`.
        """
        T = self._pose_rays(depth, cam_to_world, static)
        n = np.asarray(normal, dtype=np.float64)
        n = n / np.linalg.norm(n)
        a = np.float32(n @ (T[:3, 3] - np.asarray(point_on_plane, dtype=np.float64)))
        flat = depth.reshape(-1)
        with np.errstate(invalid="ignore"):  # inf depth of background pixels
            keep = (a + flat * (self._world_rays @ n.astype(np.float32))) > threshold
        index = np.flatnonzero(keep & _valid_depth(flat, max_depth))
        return self._points(flat, index, T), index


def crop_box(points: np.ndarray, lo, hi, frame: np.ndarray | None = None) -> np.ndarray:
    """Boolean mask ``(N,)`` of the points inside the axis-aligned box ``[lo, hi]`` (metres).

    The box is axis-aligned in ``frame`` (a ``(4, 4)`` pose of the box frame in the world; world axes when ``None``).
    """
    p = np.asarray(points)[:, :3]
    if frame is not None:
        T = np.asarray(frame, dtype=np.float64)
        p = (p - T[:3, 3]) @ T[:3, :3]  # world -> box frame: R^T (p - t)
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return np.all((p >= lo) & (p <= hi), axis=-1)


def plane_distance(points: np.ndarray, normal, point_on_plane) -> np.ndarray:
    """Signed distance ``(N,)`` in metres of ``points (N, >=3)`` to the plane through ``point_on_plane`` with unit
    ``normal``."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    return (np.asarray(points)[:, :3] - np.asarray(point_on_plane, dtype=np.float64)) @ n


def remove_plane(points: np.ndarray, normal, point_on_plane, threshold: float = 0.004) -> np.ndarray:
    """Boolean mask ``(N,)`` keeping the points more than ``threshold`` metres above the plane (on the ``normal`` side).

    Points on the plane (the table top) and below it (its edges and underside) are dropped.
    """
    return plane_distance(points, normal, point_on_plane) > threshold


def fps_start_index(points: np.ndarray) -> int:
    """Deterministic, rotation-invariant FPS start: the point farthest from the centroid (lowest index on ties)."""
    p = np.asarray(points, dtype=np.float64)[:, :3]
    d = np.sum((p - p.mean(axis=0)) ** 2, axis=-1)
    return int(np.argmax(d))


def farthest_point_sampling_reference(points: np.ndarray, n: int, start: int | None = None) -> np.ndarray:
    """Plain NumPy farthest point sampling (O(N n)): indices ``(n,)`` into ``points (N, >=3)``, xyz only.

    The reference path for :func:`farthest_point_sampling`; ``start`` defaults to :func:`fps_start_index`.
    """
    p = np.asarray(points, dtype=np.float64)[:, :3]
    N = p.shape[0]
    if not 1 <= n <= N:
        raise ValueError(f"cannot sample {n} of {N} points")
    idx = np.empty(n, dtype=np.int64)
    idx[0] = fps_start_index(p) if start is None else start
    dist = np.sum((p - p[idx[0]]) ** 2, axis=-1)
    for i in range(1, n):
        idx[i] = int(np.argmax(dist))
        dist = np.minimum(dist, np.sum((p - p[idx[i]]) ** 2, axis=-1))
    return idx


def farthest_point_sampling(points: np.ndarray, n: int, start: int | None = None) -> np.ndarray:
    """Exact farthest point sampling with ``fpsample``: indices ``(n,)`` into ``points (N, >=3)``, xyz only, in FPS
    order.

    The start is deterministic and rotation invariant (``start`` or :func:`fps_start_index`), so the same cloud always
    gives the same samples and a rotated cloud gives the same indices (up to exact ties). Equals
    :func:`farthest_point_sampling_reference`.

    Uses ``fpsample.fps_sampling`` (O(N n)). The faster bucket/kd-tree variants of fpsample 1.0.2 are not used: they
    read ``start_idx`` as a position in their internally re-ordered copy, so they start from a point that depends on
    the kd-tree (and hence on the axes), not from the requested one.
    """
    import fpsample

    p = np.asarray(points)[:, :3]
    N = p.shape[0]
    if not 1 <= n <= N:
        raise ValueError(f"cannot sample {n} of {N} points")
    s = fps_start_index(p) if start is None else int(start)
    if not 0 <= s < N:
        raise ValueError(f"start index {s} out of range for {N} points")
    return np.asarray(fpsample.fps_sampling(np.asarray(p, dtype=np.float32), n, start_idx=s), dtype=np.int64)


def sample_points(points: np.ndarray, n: int, max_candidates: int | None = None) -> np.ndarray:
    """Exactly ``n`` points from ``points (M, D)`` by farthest point sampling (xyz), deterministic.

    With ``M >= n`` the result is the FPS subset in FPS order. With ``0 < M < n`` all points are kept (in FPS order) and
    repeated cyclically up to ``n``, so the output shape never changes. ``M == 0`` gives ``n`` zero points.
    ``max_candidates``: when ``M`` is larger, first keep ``max_candidates`` points evenly spaced in the input order
    (a deterministic thinning that bounds the O(M n) cost; ``None`` keeps all, for exact FPS).
    """
    points = np.asarray(points)
    M = points.shape[0]
    if M == 0:
        return np.zeros((n, points.shape[1]), dtype=points.dtype)
    if max_candidates is not None and M > max(max_candidates, n):
        keep = max(max_candidates, n)
        points = points[(np.arange(keep) * M) // keep]
        M = keep
    idx = farthest_point_sampling(points, min(n, M))
    if M < n:
        idx = np.resize(idx, n)
    return points[idx]
