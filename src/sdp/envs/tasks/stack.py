"""``stack``: put the small red block on the large green block (one arm).

Blocks: red 4.4 cm cube (60 g) and green 6 cm cube (150 g), both friction 1.0, placed uniformly in a 26 x 26 cm square
around the table centre at least 11 cm apart, with uniform yaws. Success: the red block rests on the green one (its
centre 2.2 cm +- 1 cm above the green top face along the table normal, within 3 cm of the green centre in the table
plane, the blocks in contact) and the gripper has let go (no finger pad touches it). Step limit 300 (15 s).
"""

from __future__ import annotations

import numpy as np

from .base import Task, TaskXML, sample_in_rect
from .objects import box_body

__all__ = ["StackTask"]

HALF_A = 0.022  # metres, the block that is moved
HALF_B = 0.030  # metres, the base block


class StackTask(Task):
    name = "stack"
    n_arms = 1
    max_episode_steps = 300
    summary = "stack the small red block on the large green block and let go"
    success_text = ("red centre 2.2 +- 1 cm above the green top face, within 3 cm of the green centre in the table "
                    "plane, blocks in contact, no finger pad touching the red block")

    def xml(self) -> TaskXML:
        return TaskXML(objects=box_body("cube_a", (HALF_A,) * 3, 0.06, (0.85, 0.15, 0.12, 1))
                       + box_body("cube_b", (HALF_B,) * 3, 0.15, (0.15, 0.65, 0.2, 1)))

    def bind(self, sim) -> None:
        self.a, self.b = sim.model.body("cube_a").id, sim.model.body("cube_b").id
        self.a_geoms, self.b_geoms = sim.subtree_geoms("cube_a"), sim.subtree_geoms("cube_b")

    def place(self, sim, rng) -> dict:
        while True:
            xa, xb = sample_in_rect(rng, (0.13, 0.13), (0.02, 0.0)), sample_in_rect(rng, (0.13, 0.13), (0.02, 0.0))
            if np.linalg.norm(xa - xb) > 0.11:
                break
        ya, yb = rng.uniform(-np.pi, np.pi, size=2)
        self.place_free(sim, "cube_a_free", xa, ya, HALF_A + 0.001)
        self.place_free(sim, "cube_b_free", xb, yb, HALF_B + 0.001)
        return {"object_xy": [xa.tolist(), xb.tolist()], "object_yaw": [float(ya), float(yb)]}

    def relative(self, sim) -> np.ndarray:
        """Red centre minus green centre in the table frame (3,), metres."""
        tab = sim.table
        return tab.R.T @ (sim.data.xpos[self.a] - sim.data.xpos[self.b])

    def on_top(self, sim) -> bool:
        d = self.relative(sim)
        return abs(d[2] - (HALF_B + HALF_A)) < 0.01 and np.hypot(d[0], d[1]) < HALF_B

    def success(self, sim) -> bool:
        if not self.on_top(sim) or not sim.touching(self.a_geoms, self.b_geoms):
            return False
        return not sim.touching(self.a_geoms, set(sim.pad_geoms[0]))

    def phases(self, sim) -> dict[str, bool]:
        return {"grasped": sim.grasping(0, self.a_geoms), "on_top": self.on_top(sim)}

    def metrics(self, sim) -> dict:
        d = self.relative(sim)
        return {"height_over_base": float(d[2] - HALF_B - HALF_A), "lateral_offset": float(np.hypot(d[0], d[1]))}



