"""The gymnasium environment of the robosuite tasks, with the observation, action and episode rules of
:class:`sdp.envs.env.TiltedTableEnv` (docs/interfaces.md), so the runner, the collector, the controls and the
policies use it unchanged.

Observation (NumPy float32, robosuite's world frame: the flat table top at ``z`` = 0.8 m, the robot at ``-x``):
``point_cloud (N, 6)`` (xyz + rgb in [0, 1], from robosuite's ``agentview`` and ``sideview`` cameras by default,
:class:`~sdp.envs.observation.PointCloudObserver`), ``ee_pos (A, 3)``, ``ee_rot (A, 3, 3)`` (the TCP frame of
:mod:`sdp.envs.robosuite.sim`), ``gripper (A, 1)`` (finger opening ``q_1 - q_2``, metres).

Action ``(A, 13)``: absolute TCP targets ``[p, R[:, 0], R[:, 1], R[:, 2], g]`` per arm, the rotation block projected to
the nearest rotation; ``g`` < 0 opens, > 0 closes (robosuite's gripper command). Control at 20 Hz.

Episode: ``reset(seed=s)`` draws, from the episode's stream and in this order, the table tilt
(:func:`sdp.envs.tilt.sample_tilt`), the arms' start offsets (within 1.5 cm of home), the task's placement and the
expert's seed, exactly like the embedded env. The arm starts upright (``ee_rot`` = ``diag(1, -1, -1)``), joints solved
for the start pose, fingers open; the objects settle for 0.3 s with the arm holding. ``info["success"]`` is the
task's tilt-aware check, ``info["robosuite_success"]`` robosuite's own (flat-table) check, for comparison.
"""

from __future__ import annotations

import logging

import numpy as np

from ..env import START_JITTER, TableEnvBase
from ..gripper import UPRIGHT
from ..observation import PointCloudObserver, benchmark_spaces
from ..tilt import TableTilt, sample_tilt, tilt_matrix
from .sim import OBSERVATION_GROUPS, PICTURE_GROUPS, SuiteSim
from .specs import ROBOSUITE_TASKS
from .tasks import get_robosuite_task

__all__ = ["RobosuiteTiltedEnv", "DEFAULT_CAMERAS", "IMAGE_SIZE", "OVERVIEW", "CONTROL_HZ", "WORKSPACE"]

CONTROL_HZ = 20
DEFAULT_CAMERAS = ("agentview", "sideview")
IMAGE_SIZE = (256, 192)  # width, height of the observation cameras' images
OVERVIEW = "sideview"  # pictures and videos (the runner asks for the embedded scene's "overview")
WORKSPACE = ((-0.35, -0.35, -0.2), (0.35, 0.35, 0.4))  # point-cloud crop, metres, from the centre of the flat top


def _controller_config(robot: str | list[str]) -> dict | list[dict]:
    """robosuite's default composite controller of ``robot`` with its arms' OSC_POSE in absolute world-frame mode
    (a list of robots: one controller configuration each)."""
    from robosuite.controllers import load_composite_controller_config

    if not isinstance(robot, str):
        return [_controller_config(r) for r in robot]
    cfg = load_composite_controller_config(robot=robot)
    for part in cfg["body_parts"].values():
        if part.get("type") == "OSC_POSE":
            part.update(input_type="absolute", input_ref_frame="world")
    return cfg


def _import_robosuite():
    """robosuite, imported with its import-time log lines held back (no private macro file, robosuite_models and the
    mink IK not installed: none of them matters here), and its logger at WARNING (not an INFO line per environment)."""
    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)
    try:
        import robosuite
    finally:
        logging.disable(previous)
    logging.getLogger("robosuite_logs").setLevel(logging.WARNING)
    return robosuite


class RobosuiteTiltedEnv(TableEnvBase):
    """A robosuite task on the tilted table (``task``: a name of :data:`sdp.envs.robosuite.ROBOSUITE_TASKS`).

    Args: as :class:`~sdp.envs.env.TiltedTableEnv` (``tilt_deg``, ``n_points``, ``point_cloud``, ``cameras``,
    ``image_size``, ``render_mode``, ``render_size``, ``terminate_on_success``, ``success_rule``),
    ``robosuite_seed``: the seed of robosuite's own generator, which draws the object sizes once when the environment
    is built (fixed, so every process builds the same objects), ``workspace``: the point-cloud crop ``(lo, hi)`` in
    metres from the centre of the flat top (default :data:`WORKSPACE`), and ``colours``: what the points' colours come
    from, ``"visual"`` (the objects' visual geoms and materials; the robot's collision meshes coloured like its visual
    ones) or ``"collision"`` (every observed geom a collision geom with robosuite's own colour,
    :meth:`~sdp.envs.robosuite.sim.SuiteSim.split_render_groups`). ``cameras``, ``image_size``, ``workspace`` and
    ``colours`` left unset take a scene variant's values from its spec (``TaskSpec.observation``), else the defaults.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(self, task: str = "rs-lift", tilt_deg: float = 0.0, n_points: int = 1024, point_cloud: bool = True,
                 cameras=None, image_size=None, render_mode: str | None = None, render_size=(480, 360),
                 terminate_on_success: bool = True, robosuite_seed: int = 0, success_rule=None, workspace=None,
                 colours: str | None = None):
        super().__init__()
        robosuite = _import_robosuite()
        variant = dict(ROBOSUITE_TASKS[task].observation) if task in ROBOSUITE_TASKS else {}
        cameras = cameras or variant.get("cameras") or DEFAULT_CAMERAS
        image_size = image_size or variant.get("image_size") or IMAGE_SIZE
        workspace = workspace or variant.get("workspace") or WORKSPACE
        colours = colours or variant.get("colours") or "visual"

        self._set_task(get_robosuite_task(task), tilt_deg, n_points, render_mode, terminate_on_success,
                       success_rule)
        kwargs = self.task.make_kwargs()
        self.rs_env = robosuite.make(
            **kwargs, controller_configs=_controller_config(kwargs["robots"]), initialization_noise=None,
            has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False, use_object_obs=False,
            control_freq=CONTROL_HZ, horizon=10**9, ignore_done=True, hard_reset=False, seed=int(robosuite_seed))
        for name in self.rs_env.observation_names:  # robosuite's own observations: not read, not computed
            self.rs_env.modify_observable(name, "enabled", False)
        self.sim = SuiteSim(self.rs_env, colours=colours)
        if self.sim.n_arms != self.n_arms:
            raise RuntimeError(f"{task}: robosuite env has {self.sim.n_arms} arms, the task {self.n_arms}")
        self.task.bind(self.sim)
        m = self.sim.model
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, image_size[0], render_size[0])
        m.vis.global_.offheight = max(m.vis.global_.offheight, image_size[1], render_size[1])
        top = self.sim.table_top
        samples, m.vis.quality.offsamples = m.vis.quality.offsamples, 0  # no multi-sampling: no mixed depth at edges
        lo, hi = (np.asarray(b, dtype=np.float64) for b in workspace)
        self.observer = (PointCloudObserver(self.sim, n_points, list(cameras), image_size[0],
                                            image_size[1], workspace=(top + lo, top + hi),
                                            geom_groups=OBSERVATION_GROUPS, sites=False)
                         if point_cloud else None)
        m.vis.quality.offsamples = samples  # pictures keep robosuite's anti-aliasing
        self._render_size = tuple(render_size)
        self._overview = None
        self.observation_space, self.action_space = benchmark_spaces(self.n_arms, self.n_points, 0.09,
                                                                     position_bound=2.0)
        self._steps = 0
        self._episode: dict = {}
        self._expert_seed = 0

    # ---- gym API -----------------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options`` may hold ``"tilt": (t_deg, d_deg)`` (force the table pose) and
        ``"placement"``: task facts to force (``{"object_xy": (x, y), "object_yaw": yaw}`` for ``rs-lift``; tests and
        analysis); the random draws are made all the same."""
        super().reset(seed=seed)
        rng = self.np_random
        options = options or {}
        sim = self.sim
        tilt = sample_tilt(rng, self.tilt_deg, origin=sim.table_top)
        if "tilt" in options:
            t, d = np.deg2rad(options["tilt"][0]), np.deg2rad(options["tilt"][1])
            tilt = TableTilt(float(t), float(d), tilt_matrix(t, d), sim.table_top.copy())
        sim.set_table(tilt)
        starts = [np.asarray(h) + rng.uniform(-START_JITTER, START_JITTER, size=3) for h in self.task.homes(sim)]
        for i, p in enumerate(starts):
            sim.arms[i].robot.init_qpos = sim.solve_joints(i, p, UPRIGHT)
        self.rs_env.reset()  # robots at init_qpos, controllers reset; robosuite's object placement is replaced below
        for i in range(self.n_arms):
            sim.open_fingers(i)
        facts = self.task.place(sim, rng, options.get("placement"))
        sim.forward()
        sim.set_command_to_current()  # the arms hold where they are while the objects settle
        return self._start_episode(rng, seed, tilt, facts)

    def render(self):
        """Colour image ``(H, W, 3)`` uint8 of robosuite's ``sideview`` camera (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        return self.render_camera(OVERVIEW)

    def render_camera(self, name: str) -> np.ndarray:
        """Colour image of a camera of the model at ``render_size``; ``"overview"`` (the embedded scene's name) is
        robosuite's ``sideview``."""
        from ..cameras import CameraRenderer

        if self._overview is None:
            self._overview = CameraRenderer(self.sim.model, *self._render_size, skybox=True,
                                            geom_groups=PICTURE_GROUPS, sites=False)
        cam = OVERVIEW if name == "overview" else name
        rgb, _ = self._overview.render(self.sim.data, self._overview.camera_id(cam), depth=False)
        return rgb

    def close(self):
        """Free the renderers and robosuite's environment."""
        super().close()
        if self.rs_env is not None:
            self.rs_env.close()
            self.rs_env = None

    def _observe(self) -> dict[str, np.ndarray]:
        A = self.n_arms
        pos, rot, grip = np.zeros((A, 3), np.float32), np.zeros((A, 3, 3), np.float32), np.zeros((A, 1), np.float32)
        for i in range(A):
            p, R = self.sim.ee_pose(i)
            pos[i], rot[i], grip[i, 0] = p, R, self.sim.opening(i)
        cloud = (self.observer.observe() if self.observer is not None
                 else np.zeros((self.n_points, 6), dtype=np.float32))
        return {"point_cloud": cloud, "ee_pos": pos, "ee_rot": rot, "gripper": grip}

    def _info(self, success: bool) -> dict:
        return {"success": success, "robosuite_success": self.task.robosuite_success(self.sim), "step": self._steps,
                **self._episode, **self.task.metrics(self.sim), "physics_recoveries": self.sim.recoveries,
                **self._rule_info()}

