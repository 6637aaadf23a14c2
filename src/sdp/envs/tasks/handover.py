"""``bi-handover``: arm 0 picks up a bar that only it can reach and hands it to arm 1 in the air (two arms).

Each arm has a limited reach (its TCP is kept on its own side: arm 0 at world ``y <= +3 cm``, arm 1 at ``y >= -3 cm``),
so arm 1 cannot get the bar from the table and arm 0 cannot bring it to arm 1's side: the bar has to change hands, and
the hand-over needs the two arms in step (arm 1 must hold before arm 0 lets go).

Bar: a yellow 18 x 3 x 3 cm bar (80 g, friction 1.0), placed on arm 0's side of the table (table-frame ``y`` in
[-26, -15] cm, both ends at table ``y < -9 cm``, so at world ``y < -5.5 cm``) with a uniform yaw.
Success: arm 1 holds the bar (both of its pads
touch it), arm 0 does not touch it, the bar's centre is at world ``y > 5 cm`` and its bottom 8 cm or more above the
table plane. Step limit 400 (20 s).

Expert: arm 0 grasps the bar's far half from above, lifts it and brings it over the table centre, 20 cm up, with the
bar along the world ``y`` axis; arm 1 grasps the other half from above; arm 0 opens and backs away; arm 1 carries the
bar to its side.
"""

from __future__ import annotations

import numpy as np

from .base import Task, TaskXML
from .objects import box_body

__all__ = ["HandoverTask"]

BAR = (0.09, 0.015, 0.015)  # half sizes, metres
REACH = 0.03  # metres past the middle (world y = 0) that each arm can reach
HANDOVER = np.array([0.0, 0.0, 0.20])  # world frame, metres: the bar centre at the hand-over
GRASP_ALONG = 0.05  # metres from the bar centre to each grasp point


class HandoverTask(Task):
    name = "bi-handover"
    n_arms = 2
    max_episode_steps = 400
    summary = "arm 0 picks up the bar on its side and hands it over to arm 1, which carries it to its side"
    success_text = ("arm 1 holds the bar (both pads touch it), arm 0 does not touch it, bar centre at world y > 5 cm, "
                    "bar bottom >= 8 cm above the table plane")

    def workspace(self, arm: int):
        lo, hi = super().workspace(arm)
        if arm == 0:
            hi[1] = REACH
        else:
            lo[1] = -REACH
        return lo, hi

    def xml(self) -> TaskXML:
        return TaskXML(objects=box_body("bar", BAR, 0.08, (0.95, 0.8, 0.15, 1)))

    def bind(self, sim) -> None:
        self.bar = sim.model.body("bar").id
        self.bar_geoms = sim.subtree_geoms("bar")

    def place(self, sim, rng) -> dict:
        # rejection sampling in the table frame (the same scene at every tilt level): both ends at table y < -9 cm,
        # which keeps them at world y < -5.5 cm for tilts up to 30 degrees (out of arm 1's reach)
        while True:
            xy = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.26, -0.15)])
            yaw = rng.uniform(-np.pi, np.pi)
            if xy[1] + BAR[0] * abs(np.sin(yaw)) < -0.09:
                break
        self.place_free(sim, "bar_free", xy, yaw, BAR[2] + 0.001)
        return {"object_xy": xy.tolist(), "object_yaw": float(yaw)}

    def success(self, sim) -> bool:
        p = sim.data.xpos[self.bar]
        if p[1] <= 0.05 or self.height_above_table(sim, p) - BAR[2] < 0.08:
            return False
        return sim.grasping(1, self.bar_geoms) and not sim.touching(sim.gripper_geoms[0], self.bar_geoms)

    def metrics(self, sim) -> dict:
        p = sim.data.xpos[self.bar]
        return {"bar_y": float(p[1]), "bar_height": self.height_above_table(sim, p) - BAR[2]}

