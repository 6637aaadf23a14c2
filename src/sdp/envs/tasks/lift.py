"""``lift``: pick a 5 cm block up 10 cm off the table (one arm).

Block: 5 cm wooden cube (88 g, friction 1.0), placed uniformly in a 24 x 24 cm square around the table centre with a
uniform yaw. Check: the block's centre is more than 12.5 cm above the table plane (its bottom face 10 cm off the
surface, measured along the table normal), with the block touching something (the gripper: not thrown); success is
the check held for 10 control steps (:mod:`sdp.envs.success`). Step limit 200 (10 s).
"""

from __future__ import annotations

import numpy as np

from ..success import touches_other
from .base import Task, TaskXML, sample_in_rect
from .objects import box_body

__all__ = ["LiftTask"]

HALF = 0.025  # metres, half size of the cube
LIFT = 0.10  # metres of the bottom face above the table


class LiftTask(Task):
    name = "lift"
    n_arms = 1
    max_episode_steps = 200
    summary = "pick the 5 cm block up and lift it 10 cm off the table"
    success_text = "block centre > 12.5 cm above the table plane (bottom face 10 cm off the surface)"

    def xml(self) -> TaskXML:
        return TaskXML(objects=box_body("cube", (HALF, HALF, HALF), mass=0.088, rgba=(0.85, 0.15, 0.12, 1)))

    def bind(self, sim) -> None:
        self.cube = sim.model.body("cube").id
        self.cube_geoms = sim.subtree_geoms("cube")

    def place(self, sim, rng) -> dict:
        xy = sample_in_rect(rng, (0.12, 0.12), (0.02, 0.0))
        yaw = rng.uniform(-np.pi, np.pi)
        self.place_free(sim, "cube_free", xy, yaw, HALF + 0.001)
        return {"object_xy": xy.tolist(), "object_yaw": float(yaw)}

    def lift_height(self, sim) -> float:
        return self.height_above_table(sim, sim.data.xpos[self.cube]) - HALF

    def success(self, sim) -> bool:
        return self.lift_height(sim) > LIFT

    def metrics(self, sim) -> dict:
        return {"lift_height": self.lift_height(sim)}

    def supported(self, sim) -> bool:
        return touches_other(sim.data, self.cube_geoms)

    def phases(self, sim) -> dict[str, bool]:
        return {"grasped": sim.grasping(0, self.cube_geoms), "lifted": self.success(sim)}

