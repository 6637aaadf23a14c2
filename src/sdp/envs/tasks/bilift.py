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

