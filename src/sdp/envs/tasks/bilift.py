"""``bi-lift``: two grippers pinch a box between them and lift it (two arms), like the paper's Grasp_Box.

Box: a 22 x 14 x 10 cm cardboard box (250 g, friction 1.0), too large for one gripper's 8 cm opening, placed within
+-6 cm of the table centre with a uniform yaw. Success: the box's bottom face is 10 cm or more above the table plane
(along the normal) while both grippers touch it. Step limit 300 (15 s).

Expert: each gripper takes the end face nearer to its home; with closed fingers pointing into the table, both
grippers move beside their faces, squeeze inwards by 1.5 cm (the bounded tracking of the arm controller turns that into
a squeezing force), lift together along the table normal, and hold.
"""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import planar_yaw

from ..experts.base import Phase, PhaseExpert, down_rotation, speed_steps
from ..experts.primitives import hold_phase
from ..gripper import FINGER_HALF_THICKNESS
from .base import Task, TaskXML, sample_in_rect
from .objects import box_body

__all__ = ["BiLiftTask"]

BOX = (0.11, 0.07, 0.05)  # half sizes, metres
LIFT = 0.10  # metres


class BiLiftTask(Task):
    name = "bi-lift"
    n_arms = 2
    max_episode_steps = 300
    summary = "pinch the box between both grippers and lift it 10 cm"
    success_text = "box bottom >= 10 cm above the table plane while both grippers touch the box"

    def xml(self) -> TaskXML:
        return TaskXML(objects=box_body("box", BOX, 0.25, (0.72, 0.55, 0.35, 1)))

    def bind(self, sim) -> None:
        self.box = sim.model.body("box").id
        self.box_geoms = sim.subtree_geoms("box")

    def place(self, sim, rng) -> dict:
        xy = sample_in_rect(rng, (0.06, 0.06), (0.0, 0.0))
        yaw = rng.uniform(-np.pi, np.pi)
        self.place_free(sim, "box_free", xy, yaw, BOX[2] + 0.001)
        return {"object_xy": xy.tolist(), "object_yaw": float(yaw)}

    def lift_height(self, sim) -> float:
        return self.height_above_table(sim, sim.data.xpos[self.box]) - BOX[2]

    def held(self, sim) -> bool:
        return all(sim.touching(sim.gripper_geoms[i], self.box_geoms) for i in range(2))

    def success(self, sim) -> bool:
        return self.lift_height(sim) >= LIFT and self.held(sim)

    def metrics(self, sim) -> dict:
        return {"lift_height": self.lift_height(sim)}

    def phases(self, sim) -> dict[str, bool]:
        return {"held": self.held(sim), "lifted": self.lift_height(sim) >= LIFT}

    def expert(self, sim, rng) -> PhaseExpert:
        tab = sim.table
        speed = rng.uniform(0.8, 1.25)
        c = tab.to_table(sim.data.xpos[self.box])
        yaw = planar_yaw(tab.R.T @ sim.data.xmat[self.box].reshape(3, 3))
        axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])  # the box's long axis, table frame
        ends = [tab.to_world(c + s * BOX[0] * axis) for s in (1.0, -1.0)]
        homes = np.array(self.homes())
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
