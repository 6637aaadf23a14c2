"""The gymnasium environment of every tilted-table task.

Observation (NumPy float32, world frame, metres; docs/interfaces.md):

- ``point_cloud (N, 6)``: xyz + rgb in [0, 1] from the fixed depth cameras (see :mod:`sdp.envs.observation`);
- ``ee_pos (A, 3)``, ``ee_rot (A, 3, 3)`` (columns = gripper axes), ``gripper (A, 1)`` (finger opening, metres).

Action ``(A, 13)``: absolute TCP targets ``[p (3), R[:, 0], R[:, 1], R[:, 2], g]`` per arm; the rotation block is
projected to the nearest rotation (SVD), ``g`` in [-1 open, +1 closed] sets the finger target linearly. Control at
20 Hz.

Episode: ``reset(seed=s)`` draws the table tilt (level ``tilt_deg``, see :mod:`sdp.envs.tilt`), small offsets of the
gripper start (upright, within 1.5 cm of home), the task's object poses, and lets the objects settle for 0.3 s.
``info["success"]`` is the success rule of :mod:`sdp.envs.success` (``success_rule``, default: the task's check held for
half a second (10 control steps) with its objects not in free flight, sticky once reached); ``info["check"]`` is the
task's check at this step alone and ``info["success_hold1"]`` whether it passed at any step so far (the instantaneous
test of earlier results); ``info["phases"]`` the task's stages reached so far. ``terminated`` is ``success`` (unless
``terminate_on_success`` is off); ``truncated`` is set at ``max_episode_steps``. Reward: 1 on success, else 0.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

from sdp.geometry.rotations import project_to_rotation

from .gripper import MAX_OPENING, UPRIGHT
from .observation import PointCloudObserver, benchmark_spaces, robot_state
from .scene import CONTROL_HZ, DEFAULT_CAMERAS, OVERVIEW_CAMERA, build_scene_xml
from .sim import Sim
from .success import DEFAULT_RULE, HoldCounter, SuccessRule
from .tasks import get_task
from .tasks.base import Task
from .tilt import TableTilt, sample_tilt, tilt_matrix

__all__ = ["TiltedTableEnv", "TableEnvBase", "SETTLE_SECONDS"]

SETTLE_SECONDS = 0.3
START_JITTER = 0.015  # metres


class TableEnvBase(gym.Env):
    """What every tilted-table environment shares (the embedded :class:`TiltedTableEnv` and
    :class:`sdp.envs.robosuite.env.RobosuiteTiltedEnv`): the action check and step rule, the expert seed of the
    episode and its accessors. A subclass sets ``n_arms``, ``max_episode_steps``, ``terminate_on_success``, ``task``,
    ``sim``, ``observer`` and ``_overview`` (renderers or ``None``), ``_steps``, ``_episode``, ``_expert_seed``, and
    defines ``reset``, ``render_camera``, ``_observe`` and ``_info``."""

    def _set_task(self, task, tilt_deg: float, n_points: int, render_mode: str | None,
                  terminate_on_success: bool, success_rule: SuccessRule | None = None) -> None:
        """The constructor arguments every environment shares, checked; arms and step limit from ``task``."""
        rule = DEFAULT_RULE if success_rule is None else success_rule
        if not isinstance(rule, SuccessRule):
            raise TypeError(f"success_rule must be a sdp.envs.success.SuccessRule, got {type(rule).__name__}")
        self.success_rule = rule
        self._hold = HoldCounter(rule)
        if not 0.0 <= float(tilt_deg) <= 90.0:
            raise ValueError(f"tilt_deg must be in [0, 90], got {tilt_deg}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.task = task
        self.tilt_deg = float(tilt_deg)
        self.n_points = int(n_points)
        self.render_mode = render_mode
        self.terminate_on_success = terminate_on_success
        self.max_episode_steps = self.task.max_episode_steps
        self.n_arms = self.task.n_arms

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.n_arms, 13):
            raise ValueError(f"action must have shape ({self.n_arms}, 13) = [p, R[:,0], R[:,1], R[:,2], g] per arm, "
                             f"got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError("action contains NaN or inf")
        rot = project_to_rotation(np.swapaxes(action[:, 3:12].reshape(self.n_arms, 3, 3), -1, -2))
        self.sim.control(action[:, :3], rot, action[:, 12])
        self._steps += 1
        check = bool(self.task.success(self.sim))
        supported = check and bool(self.task.supported(self.sim))
        success = self._hold.update(self._steps, check, supported, self.task.phases(self.sim))
        terminated = success and self.terminate_on_success
        truncated = self._steps >= self.max_episode_steps and not terminated
        return self._observe(), float(success), terminated, truncated, {**self._info(success), "check": check}

    def _start_episode(self, rng, seed: int | None, tilt: TableTilt, facts: dict):
        """The end of every reset, once the objects are placed: the expert's seed (the episode stream's next draw),
        the objects settling for :data:`SETTLE_SECONDS` with the arms holding their commands and fingers open, the
        episode's facts; returns ``(observation, info)``."""
        self._expert_seed = int(rng.integers(2**62))
        self.sim.forward()
        hold_pos, hold_rot = self.sim.command
        for _ in range(int(round(SETTLE_SECONDS * CONTROL_HZ))):
            self.sim.control(hold_pos, hold_rot, -np.ones(self.n_arms))
        self._steps = 0
        self._hold.reset()
        self._episode = {"seed": seed, "tilt_deg": float(np.rad2deg(tilt.t)),
                         "tilt_axis_deg": float(np.rad2deg(tilt.d)), "tilt_level_deg": self.tilt_deg, **facts}
        return self._observe(), {**self._info(False), "check": False}

    def _rule_info(self) -> dict:
        """The success rule's facts of the episode so far (``info`` keys; :meth:`HoldCounter.facts`)."""
        f = self._hold.facts()
        return {"success_hold1": f["success_hold1"], "first_check_step": f["first_check_step"],
                "success_step": f["success_step"], "phases": f["phases"]}

    def close(self):
        """Free the renderers (call it: EGL complains at exit about contexts left open)."""
        if self.observer is not None:
            self.observer.close()
            self.observer = None
        if self._overview is not None:
            self._overview.close()
            self._overview = None

    # ---- extras ------------------------------------------------------------------------------------------------------
    @property
    def expert_seed(self) -> int:
        """The seed of the current episode's scripted expert (drawn from the reset seed; :func:`sdp.experts.make_expert`
        builds the expert from it)."""
        return self._expert_seed

    def make_expert(self, seed: int | None = None):
        """Moved one floor up: the experts are :mod:`sdp.experts` now (this package is the world only)."""
        raise AttributeError("env.make_expert() moved to sdp.experts.make_expert(env, seed=None)")

    @property
    def table(self) -> TableTilt:
        """The current table pose (rotation, origin, tilt angles)."""
        return self.sim.table

    @property
    def steps(self) -> int:
        """Control steps taken in the current episode."""
        return self._steps

    @property
    def episode(self) -> dict:
        """Facts of the current episode (seed, drawn tilt in degrees, task placement)."""
        return dict(self._episode)

    def finger_qpos(self) -> np.ndarray:
        """Finger joint positions ``(A, 2)`` (metres; opening = q0 - q1), as stored in the hdf5 demos."""
        return np.stack([self.sim.finger_qpos(i) for i in range(self.n_arms)])


class TiltedTableEnv(TableEnvBase):
    """A tilted-table manipulation task (``task``: a name from :data:`sdp.envs.TASKS` or a :class:`Task`).

    Args:
        task: the task.
        tilt_deg: tilt level ``T`` in degrees (tilts drawn in ``[-T, T]`` about a random horizontal axis).
        n_points: points per cloud ``N``.
        point_cloud: render the point cloud (off: ``point_cloud`` is all zeros, for fast state-only rollouts).
        cameras: observation camera names (default: the scene's two fixed cameras).
        image_size: ``(width, height)`` of each observation camera.
        render_mode: ``"rgb_array"`` for :meth:`render` (overview camera, ``render_size``).
        terminate_on_success: end the episode once the success rule holds.
        success_rule: the rule (:class:`~sdp.envs.success.SuccessRule`; default: held 10 control steps, objects
            supported).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(self, task: str | Task = "lift", tilt_deg: float = 0.0, n_points: int = 1024, point_cloud: bool = True,
                 cameras=None, image_size=(256, 192), render_mode: str | None = None, render_size=(480, 360),
                 terminate_on_success: bool = True, success_rule: SuccessRule | None = None):
        super().__init__()
        self._set_task(get_task(task) if isinstance(task, str) else task, tilt_deg, n_points, render_mode,
                       terminate_on_success, success_rule)
        frag = self.task.xml()
        xml = build_scene_xml(n_arms=self.n_arms, arm_homes=self.task.homes(), assets=frag.get("assets", ""),
                              table_children=frag.get("table_children", ""), objects=frag.get("objects", ""),
                              extra=frag.get("extra", ""), image_size=(max(image_size[0], render_size[0]),
                                                                       max(image_size[1], render_size[1])))
        self.sim = Sim(xml, self.n_arms)
        for i in range(self.n_arms):
            self.sim.workspace[i] = self.task.workspace(i)
        self.task.bind(self.sim)
        self.observer = (PointCloudObserver(self.sim, n_points, cameras or [c.name for c in DEFAULT_CAMERAS],
                                            image_size[0], image_size[1]) if point_cloud else None)
        self._render_size = tuple(render_size)
        self._overview = None
        self.observation_space, self.action_space = benchmark_spaces(self.n_arms, self.n_points, MAX_OPENING + 0.01,
                                                                     position_bound=1.5)
        self._steps = 0
        self._episode: dict = {}
        self._expert_seed = 0

    # ---- gym API -----------------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options`` may hold ``"tilt": (t_deg, d_deg)`` to force the table pose (tests,
        analysis)."""
        super().reset(seed=seed)
        rng = self.np_random
        options = options or {}
        sim = self.sim
        mujoco.mj_resetData(sim.model, sim.data)
        tilt = sample_tilt(rng, self.tilt_deg)
        if "tilt" in options:
            t, d = np.deg2rad(options["tilt"][0]), np.deg2rad(options["tilt"][1])
            tilt = TableTilt(float(t), float(d), tilt_matrix(t, d), np.zeros(3))
        sim.set_table(tilt)
        for i, home in enumerate(self.task.homes()):
            jitter = rng.uniform(-START_JITTER, START_JITTER, size=3)
            sim.reset_arm(i, np.asarray(home) + jitter, UPRIGHT, MAX_OPENING)
        facts = self.task.place(sim, rng)
        return self._start_episode(rng, seed, tilt, facts)

    def render(self):
        """Colour image ``(H, W, 3)`` uint8 of the overview camera (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        return self.render_camera(OVERVIEW_CAMERA.name)

    def render_camera(self, name: str) -> np.ndarray:
        """Colour image of any camera of the scene at ``render_size``."""
        from .cameras import CameraRenderer

        if self._overview is None:
            self._overview = CameraRenderer(self.sim.model, *self._render_size, skybox=True)
        rgb, _ = self._overview.render(self.sim.data, self._overview.camera_id(name), depth=False)
        return rgb

    def _observe(self) -> dict[str, np.ndarray]:
        obs = robot_state(self.sim)
        if self.observer is not None:
            obs["point_cloud"] = self.observer.observe()
        else:
            obs["point_cloud"] = np.zeros((self.n_points, 6), dtype=np.float32)
        return obs

    def _info(self, success: bool) -> dict:
        return {"success": success, "step": self._steps, **self._episode, **self.task.metrics(self.sim),
                "physics_recoveries": self.sim.recoveries, **self._rule_info()}
