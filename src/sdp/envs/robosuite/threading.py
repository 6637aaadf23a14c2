"""``rs-threading``: the paper's Threading (MimicGen's D0 variant, built here: :mod:`sdp.envs.robosuite.scenes`) on
the tilted table: a Panda picks the needle up by its handle and pushes its tip through the small ring on a tripod.

The tripod is a static body standing on the tilted top at its table-frame spot (the pose is written into the compiled
model per episode, as ``rs-square``'s pegs): MimicGen's tripod is free but fixed in place by its D0 placement, and a
free tripod 19 cm tall on a 30 degree top would tip over on its own.
"""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import rot_z

from ..sim import mj_mat_to_quat
from ..success import touches_other
from . import scenes
from .tasks import BuiltSceneTask, place_on_table

__all__ = ["RsThreadingTask"]


class RsThreadingTask(BuiltSceneTask):
    """``rs-threading``: the needle (a 1 x 1 x 12 cm shaft on a 4 cm handle cube, 7.6 g) and a square ring (1.6 cm
    hole, 1 cm deep) 18.8 cm above the table on a tripod; the shaft has 3 mm of clearance on each side in the hole.

    Placement (table frame, the episode's stream; MimicGen's D0 ranges): the needle's centre uniform in ``x`` -20 to
    -5 cm, ``y`` 15 to 25 cm from the centre of the top, its tip pointing away from the robot within 30 degrees
    (body yaw uniform in 150 to 210 degrees: the tip lies at the needle's ``-x``); the tripod at ``(0, -15)`` cm
    with the hole's axis along the table's ``y``.

    Success: the needle goes through the hole: its shaft's centre line crosses the ring's mid-plane inside the hole
    (within 8 mm of the ring's centre along both of the plane's axes), between the tip and the handle, and the tip is
    at least ``TIP_PAST`` beyond that plane. Nothing asks the gripper to let go (MimicGen's neither). Step limit 400
    control steps.
    """

    name = "rs-threading"
    X_RANGE = (-0.20, -0.05)  # metres, needle centre, table frame (MimicGen D0)
    Y_RANGE = (0.15, 0.25)
    YAW_RANGE = (5 * np.pi / 6, 7 * np.pi / 6)  # needle body yaw: its tip (at -x) points away from the robot +- 30 deg
    TRIPOD_XY = (0.0, -0.15)  # metres, table frame (MimicGen D0)
    TRIPOD_YAW = np.pi / 2  # the hole's axis along the table's y
    TIP_PAST = 0.02  # metres of the tip beyond the ring's mid-plane

    def bind(self, sim) -> None:
        env, m = sim.env, sim.model
        needle, tripod = env.objects["needle"], env.objects["tripod"]
        self.needle = int(env.obj_body_id["needle"])
        self.needle_joint = needle.joints[0]
        self.needle_geoms = {m.geom(g).id for g in needle.contact_geoms}
        self.tripod = int(env.obj_body_id["tripod"])
        self.tripod_geoms = {m.geom(g).id for g in tripod.contact_geoms}
        self.finger_geoms = sim.finger_geoms(0)

    def place(self, sim, rng, forced: dict | None = None) -> dict:
        tab = sim.table
        sim.model.body_pos[self.tripod] = tab.to_world([*self.TRIPOD_XY, 0.0])
        sim.model.body_quat[self.tripod] = mj_mat_to_quat(tab.R @ rot_z(self.TRIPOD_YAW))
        xy = np.array([rng.uniform(*self.X_RANGE), rng.uniform(*self.Y_RANGE)])
        yaw = rng.uniform(*self.YAW_RANGE)
        return place_on_table(sim, self.needle_joint, scenes.NEEDLE.handle_half, xy, yaw, forced)

    # ---- geometry (table frame) --------------------------------------------------------------------------------------
    def ring_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Ring centre (3,) and the hole's axis (3,), pointing from the needle's side of the table into the hole."""
        c = np.array([*self.TRIPOD_XY, scenes.RING.height])
        return c, rot_z(self.TRIPOD_YAW) @ np.array([-1.0, 0.0, 0.0])

    def needle_points(self, sim) -> tuple[np.ndarray, np.ndarray]:
        """The shaft's tip and root (where it meets the handle) on its centre line, table frame."""
        tab = sim.table
        p, R = tab.to_table(sim.data.xpos[self.needle]), tab.R.T @ sim.data.xmat[self.needle].reshape(3, 3)
        return p + R[:, 0] * scenes.NEEDLE.tip, p + R[:, 0] * scenes.NEEDLE.root

    def crossing(self, sim) -> tuple[float, float]:
        """``(past, off)``: how far the tip is beyond the ring's mid-plane along the axis (metres, negative before it)
        and where the shaft's centre line meets that plane, as the larger distance from the ring centre along the
        plane's two axes (inf when the shaft does not reach the plane)."""
        c, a = self.ring_frame()
        tip, root = self.needle_points(sim)
        s_tip, s_root = float((tip - c) @ a), float((root - c) @ a)
        if s_tip <= 0.0 or s_root >= 0.0:
            return s_tip, np.inf
        q = tip + (root - tip) * (s_tip / (s_tip - s_root)) - c
        side = np.cross([0.0, 0.0, 1.0], a)
        return s_tip, max(abs(float(q @ side)), abs(float(q[2])))

    def through(self, sim) -> bool:
        past, off = self.crossing(sim)
        return past >= self.TIP_PAST and off < scenes.RING.hole_half

    def success(self, sim) -> bool:
        return self.through(sim)

    def supported(self, sim) -> bool:
        return touches_other(sim.data, self.needle_geoms)

    def phases(self, sim) -> dict[str, bool]:
        past, off = self.crossing(sim)
        return {"grasped": sim.grasping(0, self.needle_geoms), "entered": past > 0.0 and np.isfinite(off),
                "through": self.through(sim)}

    def metrics(self, sim) -> dict:
        past, off = self.crossing(sim)
        return {"tip_past_ring": past, "ring_offset": float(off) if np.isfinite(off) else -1.0}





