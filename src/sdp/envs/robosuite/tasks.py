"""The robosuite tasks: which robosuite environment, how its objects are placed on the tilted table, the tilt-aware
success check (their scripted experts are :mod:`sdp.experts.robosuite`).

A task never builds the robosuite environment itself: :class:`~sdp.envs.robosuite.env.RobosuiteTiltedEnv` calls
``robosuite.make(**task.make_kwargs())``, tilts the table, starts the arms, calls :meth:`RobosuiteTask.place` and asks
:meth:`RobosuiteTask.success` after every control step. Objects are placed in the *table frame* (origin at the centre
of the top, ``z`` along its normal) from the episode's random stream, never from robosuite's own placement sampler
(whose draws are overwritten), so episode seed ``s`` gives the same placement in the table frame at every tilt level.
"""

from __future__ import annotations

import importlib

import numpy as np

from sdp.geometry.rotations import rot_z

from ..specs import TaskSpec
from ..success import touches_other
from ..tasks.base import Task, sample_in_rect
from .specs import ROBOSUITE_TASKS

__all__ = ["RobosuiteTask", "BuiltSceneTask", "RsLiftTask", "get_robosuite_task", "place_on_table"]




def place_on_table(sim, joint: int, half_height: float, xy, yaw: float, forced: dict | None = None) -> dict:
    """Put the free body of ``joint`` on the table at table-frame ``xy`` with ``yaw`` (its bottom 1 mm above the top,
    ``half_height`` below its centre), unless ``forced`` names ``object_xy`` / ``object_yaw``; returns the
    placement facts of the episode."""
    forced = forced or {}
    xy, yaw = np.asarray(forced.get("object_xy", xy), dtype=np.float64), float(forced.get("object_yaw", yaw))
    tab = sim.table
    sim.set_free_pose(joint, tab.to_world([xy[0], xy[1], half_height + 0.001]), tab.rot_to_world(rot_z(yaw)))
    return {"object_xy": xy.tolist(), "object_yaw": float(yaw)}


class RobosuiteTask:
    """Base class of the robosuite tasks (the counterpart of :class:`sdp.envs.tasks.base.Task`).

    Class attributes: ``name`` (a key of :data:`sdp.envs.robosuite.ROBOSUITE_TASKS`, whose spec gives the arms, step
    limit, summary and success text) and ``home_offsets`` (per arm, the home TCP position relative to the centre of the
    flat table top, world axes, metres).
    """

    name = ""
    home_offsets: tuple[tuple[float, float, float], ...] = ((-0.10, 0.0, 0.25),)

    @property
    def spec(self) -> TaskSpec:
        return ROBOSUITE_TASKS[self.name]

    @property
    def n_arms(self) -> int:
        return self.spec.n_arms

    @property
    def max_episode_steps(self) -> int:
        return self.spec.max_episode_steps

    def make_kwargs(self) -> dict:
        """Keyword arguments of ``robosuite.make`` (the env wrapper adds the controller, rendering and reset ones)."""
        return {"env_name": self.spec.robosuite_env, "robots": "Panda"}

    def bind(self, sim) -> None:
        """Look up the ids the task needs (the model is compiled)."""

    def homes(self, sim) -> list[np.ndarray]:
        """Home TCP positions (world frame, metres), one per arm."""
        return [sim.table_top + np.asarray(o) for o in self.home_offsets]

    def place(self, sim, rng: np.random.Generator, forced: dict | None = None) -> dict:
        """Put the task's objects on the tilted table (``sim.table`` is set); return episode facts (JSON-able).

        ``forced``: facts to use instead of the drawn ones (the draws are made all the same)."""
        raise NotImplementedError

    def success(self, sim) -> bool:
        raise NotImplementedError

    def robosuite_success(self, sim) -> bool:
        """robosuite's own success check of the environment (which assumes a flat table)."""
        return bool(sim.env._check_success())

    def metrics(self, sim) -> dict:
        return {}

    def supported(self, sim) -> bool:
        """As :meth:`sdp.envs.tasks.base.Task.supported`: the objects not in free flight (default: always)."""
        return True

    def phases(self, sim) -> dict[str, bool]:
        """As :meth:`sdp.envs.tasks.base.Task.phases`."""
        return {}


class BuiltSceneTask(RobosuiteTask):
    """A task on a scene built here (:mod:`sdp.envs.robosuite.scenes`): robosuite has no check of its own, so
    ``info["robosuite_success"]`` is the task's."""

    def robosuite_success(self, sim) -> bool:
        return self.success(sim)


class RsLiftTask(RobosuiteTask):
    """``rs-lift``: robosuite's Lift (a Panda, a red cube of half size 2.0-2.2 cm: robosuite draws it once per
    environment from its ``seed``) on the tilted table.

    Placement: uniform in a 20 x 20 cm square around the table centre (robosuite: 6 x 6 cm) with a uniform yaw, in the
    table frame. Success: the cube centre more than ``LIFT_CENTRE`` above the table plane along its normal. robosuite's
    check (centre 4 cm above the world height of the flat top) counts a cube resting on the uphill half of a tilted
    table as lifted before anything moved, and misses a lifted cube over the downhill half: the same threshold is
    measured along the table normal instead. Step limit 200 (10 s).
    """

    name = "rs-lift"
    LIFT_CENTRE = 0.04  # metres of the cube centre above the table plane (robosuite's threshold above the table top)
    HALF_RANGE = (0.10, 0.10)  # metres, half extents of the placement square (table frame)

    def bind(self, sim) -> None:
        env = sim.env
        self.cube = int(env.cube_body_id)
        self.cube_joint = env.cube.joints[0]
        self.cube_geoms = {sim.model.geom(g).id for g in env.cube.contact_geoms}
        self.half = float(sim.model.geom_size[min(self.cube_geoms)][2])

    def place(self, sim, rng, forced: dict | None = None) -> dict:
        xy = sample_in_rect(rng, self.HALF_RANGE)
        yaw = rng.uniform(-np.pi, np.pi)
        return place_on_table(sim, self.cube_joint, self.half, xy, yaw, forced)

    def height(self, sim) -> float:
        """Height (metres) of the cube centre above the table plane, along its normal."""
        return Task.height_above_table(sim, sim.data.xpos[self.cube])

    def success(self, sim) -> bool:
        return self.height(sim) > self.LIFT_CENTRE

    def metrics(self, sim) -> dict:
        return {"lift_height": self.height(sim) - self.half}

    def supported(self, sim) -> bool:
        return touches_other(sim.data, self.cube_geoms)

    def phases(self, sim) -> dict[str, bool]:
        return {"grasped": sim.grasping(0, self.cube_geoms), "lifted": self.success(sim)}


class RsLiftAltTask(RsLiftTask):
    """``rs-lift-alt``: :class:`RsLiftTask`'s world, placements and success; the scene variant's cameras, crop,
    colours and expert timing are in its spec (:data:`sdp.envs.robosuite.specs.ROBOSUITE_TASKS`)."""

    name = "rs-lift-alt"


def get_robosuite_task(name: str) -> RobosuiteTask:
    """A new task object of ``name``; its class is the spec's ``task_class`` (one module per task beside this one)."""
    if name not in ROBOSUITE_TASKS:
        raise ValueError(f"unknown robosuite task {name!r}; known: {', '.join(ROBOSUITE_TASKS)}")
    module, cls = ROBOSUITE_TASKS[name].task_class.split(":")  # "robosuite.MODULE:Class" under sdp.envs
    task = getattr(importlib.import_module(f"sdp.envs.{module}"), cls)()
    if task.name != name:
        raise RuntimeError(f"{ROBOSUITE_TASKS[name].task_class} is task {task.name!r}, registered as {name!r}")
    return task
