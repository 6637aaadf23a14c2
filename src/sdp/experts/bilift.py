"""The scripted expert of ``bi-lift`` (:class:`~sdp.envs.tasks.bilift.BiLiftTask`): both arms grasp the box's ends at
once, lift it together along the table normal and hold.

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

import numpy as np

from sdp.envs.gripper import FINGER_HALF_THICKNESS
from sdp.envs.tasks.bilift import BOX
from sdp.experts.base import Phase, PhaseExpert, down_rotation, speed_steps
from sdp.experts.primitives import hold_phase
from sdp.geometry.rotations import planar_yaw


def expert(task, sim, rng) -> PhaseExpert:
    tab = sim.table
    speed = rng.uniform(0.8, 1.25)
    c = tab.to_table(sim.data.xpos[task.box])
    yaw = planar_yaw(tab.R.T @ sim.data.xmat[task.box].reshape(3, 3))
    axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])  # the box's long axis, table frame
    ends = [tab.to_world(c + s * BOX[0] * axis) for s in (1.0, -1.0)]
    homes = np.array(task.homes())
    if np.linalg.norm(ends[0] - homes[0]) + np.linalg.norm(ends[1] - homes[1]) > \
            np.linalg.norm(ends[1] - homes[0]) + np.linalg.norm(ends[0] - homes[1]):
        axis = -axis
    signs = (1.0, -1.0)  # arm 0 at the +axis end, arm 1 at the -axis end
    touch = BOX[0] + 2 * FINGER_HALF_THICKNESS  # TCP distance from the box centre when the finger touches the face
    h = rng.uniform(-0.01, 0.005)  # TCP height relative to the box centre
    squeeze = rng.uniform(0.012, 0.018)
    lift = rng.uniform(0.15, 0.19)
    rots = np.stack([down_rotation(tab.R, yaw + (0.0 if s * axis @ [np.cos(yaw), np.sin(yaw), 0] > 0 else np.pi))
                     for s in signs])

    def pose(dist: float, height: float):
        def target(s):
            p = np.stack([tab.to_world(c + sg * dist * axis + np.array([0.0, 0.0, height])) for sg in signs])
            return p, rots
        return target

    def up(s):
        p, R = s.command
        return p + lift * tab.normal, R

    pre = rng.uniform(0.03, 0.05)
    return PhaseExpert(sim, [
        Phase("approach", pose(touch + pre, BOX[2] + h + rng.uniform(0.08, 0.12)), speed_steps(rng, 1.8, speed),
              [1.0, 1.0]),
        Phase("descend", pose(touch + pre, h), speed_steps(rng, 1.0, speed), [1.0, 1.0]),
        Phase("pinch", pose(touch - squeeze, h), speed_steps(rng, 0.9, speed), [1.0, 1.0]),
        hold_phase(rng, 0.3, [1.0, 1.0], "settle"),
        Phase("lift", up, speed_steps(rng, 1.6, speed), [1.0, 1.0]),
        hold_phase(rng, 1.0, [1.0, 1.0]),
    ])
