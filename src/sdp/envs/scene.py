"""The MuJoCo scene shared by every task: floor, tilted table, lights, fixed cameras, grippers, and the task's own
bodies.

World frame: the origin is the centre of the table top at tilt 0, ``z`` up, gravity ``-z``. The robot (one arm) stands
at ``-x``; with two arms, arm 0 stands at ``-y`` and arm 1 at ``+y``. The table body ``table`` has its origin at the
centre of its top surface and its ``z`` axis along the surface normal (the *table frame*); its pose is set per episode
(see :mod:`sdp.envs.tilt`), and everything a task attaches to it (mats, hinges) moves with it. Free objects are placed
on it.

Physics: 2 ms time step, ``implicitfast`` integrator, elliptic friction cones with ``impratio = 10`` (stable grasps).
Rendering: shadows, reflections and multi-sampling off, so that a depth + colour render stays cheap on the CPU
(MUJOCO_GL=egl; timings: docs/benchmark.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gripper import gripper_xml

__all__ = ["TABLE_HALF", "TABLE_THICKNESS", "PHYSICS_DT", "CONTROL_HZ", "CameraSpec", "DEFAULT_CAMERAS",
           "OVERVIEW_CAMERA", "build_scene_xml", "look_at_xyaxes"]

TABLE_HALF = (0.40, 0.40)  # metres, half extents of the table top in its own x and y
TABLE_THICKNESS = 0.04  # metres
PHYSICS_DT = 0.002  # seconds per physics step
CONTROL_HZ = 20  # control steps per second: 25 physics steps each


@dataclass(frozen=True)
class CameraSpec:
    """A fixed camera looking from ``pos`` at ``target`` (world frame, metres), vertical field of view ``fovy``
    (degrees)."""

    name: str
    pos: tuple[float, float, float]
    target: tuple[float, float, float] = (0.0, 0.0, 0.05)
    fovy: float = 42.0


# Two stationary cameras above the far side of the table, one on either side (as on the paper's physical station).
DEFAULT_CAMERAS: tuple[CameraSpec, ...] = (
    CameraSpec("cam_left", (0.30, -0.62, 0.78)),
    CameraSpec("cam_right", (0.30, 0.62, 0.78)),
)
# For pictures and videos only; never part of the observation.
OVERVIEW_CAMERA = CameraSpec("overview", (0.72, -0.52, 0.5), (0.0, 0.0, 0.1), 45.0)


def look_at_xyaxes(pos, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """MuJoCo camera ``xyaxes`` (6,) for a camera at ``pos`` looking at ``target`` (MuJoCo cameras look along their
    -z)."""
    pos, target, up = (np.asarray(v, dtype=np.float64) for v in (pos, target, up))
    f = target - pos
    f /= np.linalg.norm(f)
    x = np.cross(f, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("camera looks along the up vector; pick another up")
    x /= np.linalg.norm(x)
    y = np.cross(-f, x)  # camera z = -f, y = z cross x
    return np.concatenate([x, y])


def _camera_xml(spec: CameraSpec) -> str:
    xy = " ".join(f"{v:.6f}" for v in look_at_xyaxes(spec.pos, spec.target))
    pos = " ".join(f"{v:.4f}" for v in spec.pos)
    return f'<camera name="{spec.name}" pos="{pos}" xyaxes="{xy}" fovy="{spec.fovy}"/>'


def _scene_head(w: int, h: int, assets: str) -> str:
    """The MJCF up to the world body: compiler, physics options, offscreen buffer ``w`` x ``h``, defaults and the
    shared materials with the task's ``assets``."""
    return f"""<mujoco model="sdp_tilted_table">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{PHYSICS_DT}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <statistic extent="2" center="0 0 0"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="{w}" offheight="{h}"/>
    <map znear="0.02" zfar="3"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
  </visual>
  <default>
    <geom solref="0.005 1" solimp="0.95 0.99 0.001"/>
    <default class="visual"><geom contype="0" conaffinity="0" group="1"/></default>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.72 0.78 0.85" rgb2="0.25 0.28 0.33" width="64"
             height="64"/>
    <material name="floor" rgba="0.42 0.44 0.47 1"/>
    <material name="table" rgba="0.74 0.66 0.55 1" specular="0.1"/>
    <material name="stand" rgba="0.25 0.25 0.27 1"/>
    <material name="gripper0" rgba="0.22 0.24 0.28 1" specular="0.3"/>
    <material name="gripper1" rgba="0.30 0.26 0.22 1" specular="0.3"/>
    <material name="pad" rgba="0.12 0.12 0.12 1"/>
    {assets}
  </asset>
"""


def build_scene_xml(*, n_arms: int, arm_homes, assets: str = "", table_children: str = "", objects: str = "",
                    extra: str = "", cameras=DEFAULT_CAMERAS, image_size=(320, 240)) -> str:
    """The full MJCF text.

    Args:
        n_arms: 1 or 2 grippers (bodies ``gripper0``, ``gripper1`` and their mocap bodies ``mocap0``, ``mocap1``).
        arm_homes: per arm, the home TCP position (3,) in the world frame (the gripper starts there, upright).
        assets: MJCF ``<asset>`` children of the task (materials, textures).
        table_children: MJCF bodies/geoms attached to the table (table frame: origin on the top surface, z = normal).
        objects: MJCF free bodies of the task (their poses are set at reset).
        extra: MJCF top-level sections of the task (``<equality>``, ``<contact>``, ...), inserted before the actuators.
        cameras: the fixed observation cameras.
        image_size: (width, height) of the largest image rendered (sets the offscreen buffer).
    """
    w, h = max(image_size[0], 640), max(image_size[1], 480)
    hx, hy = TABLE_HALF
    t = TABLE_THICKNESS / 2
    grippers, actuators, equality, contact = [], [], [], []
    for i in range(n_arms):
        g = gripper_xml(i, arm_homes[i])
        grippers.append(g.bodies)
        actuators.append(g.actuators)
        equality.append(g.equality)
        contact.append(g.contact)
    cams = "\n    ".join(_camera_xml(c) for c in (*cameras, OVERVIEW_CAMERA))
    return _scene_head(w, h, assets) + f"""  <worldbody>
    <light name="sun" pos="0.3 -0.2 2.5" dir="-0.1 0.1 -1" directional="true" diffuse="0.55 0.55 0.55"
           castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="2 2 0.05" material="floor" contype="0" conaffinity="0"/>
    <geom name="stand" class="visual" type="cylinder" pos="0 0 -0.4" size="0.05 0.33" material="stand"/>
    {cams}
    <body name="table" pos="0 0 0">
      <geom name="table_top" type="box" pos="0 0 {-t}" size="{hx} {hy} {t}" material="table"
            friction="0.9 0.005 0.0001"/>
      {table_children}
    </body>
    {objects}
    {"".join(grippers)}
  </worldbody>
  <contact>{"".join(contact)}</contact>
  <equality>{"".join(equality)}</equality>
  {extra}
  <actuator>{"".join(actuators)}</actuator>
</mujoco>
"""
