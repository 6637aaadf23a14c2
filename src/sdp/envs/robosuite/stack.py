"""``rs-stack``: robosuite's Stack (a Panda picks the red cube A up and puts it on the green cube B), tilted table.

robosuite builds the cubes with fixed sizes (A: half size 2.0 cm, B: 2.5 cm); both are placed in the table frame from
the episode's random stream (:meth:`RsStackTask.place`), never by robosuite's sampler.

**Success, and what differs from robosuite.** robosuite's ``Stack._check_success`` (its ``staged_rewards``) counts the
blocks as stacked when (1) A is not grasped (not both finger-pad groups touching it, ``_check_grasp``), (2) A is
"lifted": its centre more than 4 cm above the *world height* of the flat table top, and (3) A touches B. On a tilted
table (2) is wrong both ways: a stack standing over the downhill half of a 30 degree table has A's centre below that
world height (it is counted as a failure; more than about 4 cm downhill of the centre), and A merely pushed against
B's side over the uphill half is "lifted" and touching, so it succeeds without having been stacked (the tests build
both). Touching alone says nothing about *on top*: even on a flat table, A leaning on B's side edge with its centre
4 cm up would pass. We measure in the table frame instead: A's centre above B's along the table normal by the sum of
the half sizes within :data:`RsStackTask.HEIGHT_TOL`, A's centre inside B's top face (B's own axes, in the table
plane), A touching B, and A not grasped in robosuite's sense (so the success can come as soon as one pad lets go,
with A resting on B). (2) holds then by construction (A's centre 7 cm above the plane, along the normal).
``info["robosuite_success"]`` keeps robosuite's own check.
"""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import planar_yaw, rot_z

from ..tasks.base import sample_in_rect
from .tasks import RobosuiteTask

__all__ = ["RsStackTask"]


class RsStackTask(RobosuiteTask):
    """``rs-stack``: robosuite's Stack (Panda; red cube A, half size 2.0 cm, on green cube B, 2.5 cm) on the tilted
    table.

    Placement: both cubes uniform in a 16 x 16 cm square around the table centre (as robosuite), centres at
    least 10 cm apart (so the open fingers around one clear the other), uniform yaws, in the table frame. Success: see
    the module docstring. Step limit 300 (15 s).
    """

    name = "rs-stack"
    HALF_RANGE = (0.08, 0.08)  # metres, half extents of the placement square (table frame; robosuite's own)
    MIN_DISTANCE = 0.10  # metres between the cube centres at placement
    HEIGHT_TOL = 0.01  # metres, |A centre - B centre along the normal - (half A + half B)|

    def bind(self, sim) -> None:
        env = sim.env
        m = sim.model
        self.a, self.b = int(env.cubeA_body_id), int(env.cubeB_body_id)
        self.a_joint, self.b_joint = env.cubeA.joints[0], env.cubeB.joints[0]
        self.a_geoms = {m.geom(g).id for g in env.cubeA.contact_geoms}
        self.b_geoms = {m.geom(g).id for g in env.cubeB.contact_geoms}
        self.half_a = float(m.geom_size[min(self.a_geoms)][2])
        self.half_b = float(m.geom_size[min(self.b_geoms)][2])

    def place(self, sim, rng, forced: dict | None = None) -> dict:
        while True:
            xa, xb = sample_in_rect(rng, self.HALF_RANGE), sample_in_rect(rng, self.HALF_RANGE)
            if np.linalg.norm(xa - xb) > self.MIN_DISTANCE:
                break
        ya, yb = rng.uniform(-np.pi, np.pi, size=2)
        forced = forced or {}
        xy = np.asarray(forced.get("object_xy", [xa, xb]), dtype=np.float64).reshape(2, 2)
        yaw = np.asarray(forced.get("object_yaw", [ya, yb]), dtype=np.float64).reshape(2)
        tab = sim.table
        for joint, p, y, h in zip((self.a_joint, self.b_joint), xy, yaw, (self.half_a, self.half_b)):
            sim.set_free_pose(joint, tab.to_world([p[0], p[1], h + 0.001]), tab.rot_to_world(rot_z(y)))
        return {"object_xy": xy.tolist(), "object_yaw": [float(y) for y in yaw]}

    # ---- success -----------------------------------------------------------------------------------------------------
    def relative(self, sim) -> np.ndarray:
        """A's centre minus B's in the table frame, the first two axes turned to B's own (3,), metres."""
        tab = sim.table
        d = tab.R.T @ (sim.data.xpos[self.a] - sim.data.xpos[self.b])
        yaw_b = planar_yaw(tab.R.T @ sim.data.xmat[self.b].reshape(3, 3))
        return np.array([*(rot_z(-yaw_b)[:2, :2] @ d[:2]), d[2]])

    def grasped(self, sim) -> bool:
        """robosuite's ``_check_grasp``: a geom of each finger-pad group touches A."""
        return sim.grasping(0, self.a_geoms)

    def on_top(self, sim) -> bool:
        d = self.relative(sim)
        return (abs(d[2] - self.half_a - self.half_b) < self.HEIGHT_TOL
                and bool(np.all(np.abs(d[:2]) < self.half_b)))

    def success(self, sim) -> bool:
        return self.on_top(sim) and sim.touching(self.a_geoms, self.b_geoms) and not self.grasped(sim)

    def phases(self, sim) -> dict[str, bool]:
        return {"grasped": self.grasped(sim), "on_top": self.on_top(sim)}

    def metrics(self, sim) -> dict:
        d = self.relative(sim)
        return {"height_over_base": float(d[2] - self.half_a - self.half_b),
                "lateral_offset": float(np.hypot(d[0], d[1])),
                "lift_height": float(sim.table.to_table(sim.data.xpos[self.a])[2] - self.half_a)}

