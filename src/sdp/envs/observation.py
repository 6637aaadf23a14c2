"""The observation pipeline: render the fixed cameras, back-project, crop, remove the table, farthest-point-sample.

Per control step (all in the world frame, metres):

1. render colour + depth of every observation camera (:class:`~sdp.envs.cameras.CameraRenderer`);
2. back-project the valid depth pixels with the camera intrinsics and pose
   (:class:`sdp.geometry.pointcloud.RayBackProjector`, the cached fast path of
   :func:`sdp.geometry.pointcloud.depth_to_points`);
3. keep the points inside the workspace box ``WORKSPACE_LO``/``WORKSPACE_HI`` (world axes;
   :func:`~sdp.geometry.pointcloud.crop_box`);
4. drop the table: points less than ``plane_threshold`` above the table-top plane, and everything below it
   (:func:`~sdp.geometry.pointcloud.remove_plane`);
5. farthest point sampling to ``n_points`` with a deterministic start (:func:`sdp.geometry.pointcloud.sample_points`),
   after an even thinning of the raw points to at most ``fps_candidates`` (default 1536) that bounds the FPS cost.

The result is ``point_cloud (N, 6)`` float32: xyz, then rgb in [0, 1]. :attr:`PointCloudObserver.timings` keeps the
wall-clock seconds spent in each stage of the last call (``render``, ``points``, ``fps``, ``total``) and the process
CPU seconds of the whole call (``cpu``), for ``benchmarks/bench_obs.py``.
"""

from __future__ import annotations

import time

import numpy as np

from sdp.geometry.pointcloud import RayBackProjector, sample_points

from .cameras import CameraRenderer, camera_to_world
from .scene import DEFAULT_CAMERAS
from .sim import Sim

__all__ = ["PointCloudObserver", "WORKSPACE_LO", "WORKSPACE_HI", "robot_state", "benchmark_spaces"]

WORKSPACE_LO = (-0.5, -0.5, -0.35)  # metres, world frame
WORKSPACE_HI = (0.5, 0.5, 0.7)


def benchmark_spaces(n_arms: int, n_points: int, max_opening: float, position_bound: float):
    """The gymnasium ``(observation_space, action_space)`` of docs/interfaces.md's layout: ``point_cloud (N, 6)``,
    ``ee_pos (A, 3)``, ``ee_rot (A, 3, 3)``, ``gripper (A, 1)`` in ``[-0.01, max_opening]``; actions ``(A, 13)``
    with positions within ``position_bound`` metres of the origin."""
    import gymnasium as gym

    A, N = n_arms, n_points
    observation_space = gym.spaces.Dict({
        "point_cloud": gym.spaces.Box(-np.inf, np.inf, (N, 6), np.float32),
        "ee_pos": gym.spaces.Box(-np.inf, np.inf, (A, 3), np.float32),
        "ee_rot": gym.spaces.Box(-1.0, 1.0, (A, 3, 3), np.float32),
        "gripper": gym.spaces.Box(-0.01, max_opening, (A, 1), np.float32),
    })
    low = np.tile(np.array([-position_bound] * 3 + [-1.0] * 9 + [-1.0], dtype=np.float32), (A, 1))
    return observation_space, gym.spaces.Box(low, -low, (A, 13), np.float32)


def robot_state(sim: Sim) -> dict[str, np.ndarray]:
    """Per-arm state in the world frame: ``ee_pos (A, 3)``, ``ee_rot (A, 3, 3)``, ``gripper (A, 1)`` (opening,
    metres), float32."""
    pos = np.zeros((sim.n_arms, 3), dtype=np.float32)
    rot = np.zeros((sim.n_arms, 3, 3), dtype=np.float32)
    grip = np.zeros((sim.n_arms, 1), dtype=np.float32)
    for i in range(sim.n_arms):
        p, R = sim.ee_pose(i)
        pos[i], rot[i], grip[i, 0] = p, R, sim.opening(i)
    return {"ee_pos": pos, "ee_rot": rot, "gripper": grip}


class PointCloudObserver:
    """Coloured point clouds ``(n_points, 6)`` of a :class:`~sdp.envs.sim.Sim` from its fixed cameras.

    Args:
        sim: the scene (its model must contain the named cameras).
        n_points: points per cloud ``N``.
        cameras: names of the observation cameras (default: the two of :data:`~sdp.envs.scene.DEFAULT_CAMERAS`).
        width, height: image size in pixels of each camera.
        plane_threshold: metres above the table plane below which points count as table.
        fps_candidates: raw points kept (evenly, in pixel order) before farthest point sampling; ``None``: all.
        workspace: the crop box ``(lo, hi)`` (world frame, metres; default ``WORKSPACE_LO``, ``WORKSPACE_HI``).
        geom_groups, sites: what the cameras draw (:class:`~sdp.envs.cameras.CameraRenderer`).

    ``sim`` may be any object with ``model``, ``data`` (MuJoCo's) and ``table`` (a :class:`~sdp.envs.tilt.TableTilt`),
    such as the robosuite layer :class:`sdp.envs.robosuite.sim.SuiteSim`.
    """

    def __init__(self, sim: Sim, n_points: int = 1024, cameras=None, width: int = 256, height: int = 192,
                 plane_threshold: float = 0.004, fps_candidates: int | None = 1536, workspace=None,
                 geom_groups=None, sites: bool = True):
        if n_points < 1:
            raise ValueError(f"n_points must be >= 1, got {n_points}")
        self.sim, self.n_points, self.plane_threshold = sim, int(n_points), float(plane_threshold)
        self.fps_candidates = fps_candidates
        names = tuple(cameras) if cameras is not None else tuple(c.name for c in DEFAULT_CAMERAS)
        self.renderer = CameraRenderer(sim.model, width, height, geom_groups=geom_groups, sites=sites)
        self.camera_ids = [self.renderer.camera_id(n) for n in names]
        self.camera_names = names
        self._projectors = [RayBackProjector(self.renderer.intrinsics(c), width, height) for c in self.camera_ids]
        lo, hi = workspace if workspace is not None else (WORKSPACE_LO, WORKSPACE_HI)
        self._lo, self._hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
        self.timings: dict[str, float] = {}
        self.n_raw = 0  # points left after crop and table removal in the last call

    def intrinsics(self) -> dict[str, list]:
        """Per camera: ``K`` (3x3 list), ``width``, ``height`` (JSON-friendly, for file attributes)."""
        return {n: {"K": self.renderer.intrinsics(c).tolist(), "width": self.renderer.width,
                    "height": self.renderer.height}
                for n, c in zip(self.camera_names, self.camera_ids)}

    def raw_points(self) -> np.ndarray:
        """Cropped, table-free points of all cameras before sampling: ``(M, 6)`` float32 (xyz world, rgb [0, 1])."""
        t0 = time.perf_counter()
        images = [self.renderer.render(self.sim.data, c) for c in self.camera_ids]
        t1 = time.perf_counter()
        table = self.sim.table
        n, c0 = table.normal.astype(np.float32), table.origin.astype(np.float32)
        chunks = []
        for (rgb, depth), c, proj in zip(images, self.camera_ids, self._projectors):
            # cameras are fixed in the world: their rays are cached (static=True re-checks the pose anyway)
            # table removal (above the table-top plane) per pixel, then the workspace crop (world box) on what is left
            pts, idx = proj.project_above_plane(depth, camera_to_world(self.sim.data, c), n, c0, self.plane_threshold,
                                                max_depth=0.99 * self.renderer.far, static=True)
            keep = np.all((pts >= self._lo) & (pts <= self._hi), axis=1)
            col = rgb.reshape(-1, 3)[idx[keep]].astype(np.float32) * np.float32(1.0 / 255.0)
            chunks.append(np.concatenate([pts[keep], col], axis=1))
        cloud = np.concatenate(chunks, axis=0)
        t2 = time.perf_counter()
        self.timings = {"render": t1 - t0, "points": t2 - t1}
        self.n_raw = cloud.shape[0]
        return cloud

    def observe(self) -> np.ndarray:
        """The point cloud ``(n_points, 6)`` float32 of the current state (see the module docstring)."""
        c0 = time.process_time()
        cloud = self.raw_points()
        t0 = time.perf_counter()
        out = sample_points(cloud, self.n_points, self.fps_candidates)
        self.timings["fps"] = time.perf_counter() - t0
        self.timings["total"] = self.timings["render"] + self.timings["points"] + self.timings["fps"]
        self.timings["cpu"] = time.process_time() - c0  # CPU time of this process (all threads), less sensitive to load
        return out

    def close(self) -> None:
        self.renderer.close()
