"""``rs-square``: robosuite's NutAssemblySquare (the paper's "Square") on the tilted table: a Panda picks the square
nut up by its handle and drops it over the square peg.

**The pegs on the tilted table.** robosuite's ``PegsArena`` puts the two pegs (``peg1``, square, 3.2 cm wide, 20 cm
long; ``peg2``, round) as separate static bodies of the world, not as children of the table: their bottom half is
sunk in the table and 13 cm stand above the top. Tilting the table body alone would leave them upright, cutting
through the tilted top. :meth:`RsSquareTask.place` therefore moves them with the table every episode, as
:meth:`~sdp.envs.robosuite.sim.SuiteSim.set_table` moves the table: their poses in the table frame (read from the
compiled model once, on the flat table) are written to ``model.body_pos`` / ``model.body_quat`` in the world frame of
the episode's tilt, so a peg stands along the table normal at the same table-frame spot at every tilt level. The
round peg has no nut in this task (robosuite's ``single_object_mode=2`` moves the round nut out of the scene) and is
moved all the same.
"""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import rot_z

from ..sim import mj_mat_to_quat, mj_quat_to_mat
from ..success import touches_other
from .tasks import RobosuiteTask

__all__ = ["RsSquareTask"]


class RsSquareTask(RobosuiteTask):
    """``rs-square``: robosuite's NutAssemblySquare (one square nut, 16 g, an 8.75 cm square ring 2 cm thick with a
    handle, and the square peg) on the tilted table.

    Placement (table frame, the episode's stream, never robosuite's sampler): the nut flat on the top, its centre
    uniform in robosuite's box (``x`` -11.5 to -11 cm, ``y`` 11 to 22.5 cm from the centre of the top) with a uniform
    yaw; the pegs at robosuite's table-frame spots (square peg at ``(23, 10)`` cm), standing along the table normal.

    Success: robosuite's ``on_peg`` check measured in the table frame, and the nut resting: (1) the nut centre within
    3 cm of the peg axis along the table's ``x`` and ``y`` and less than 5 cm above the table plane along its normal
    (robosuite: world ``x``, ``y`` and world height 5 cm above the flat top, so on a tilted table a nut around the
    peg's lower half fails when the peg leans away from world vertical, and a nut on the downhill half of the table
    near the peg's world ``x, y`` counts); (2) the peg axis passes through the nut's square hole (the axis meets the
    nut's mid-plane inside the hole, nut frame): robosuite's box test also accepts a nut standing on edge against the
    peg; (3) no finger touches the nut. robosuite asks instead that the grip site be more than 4.2 cm from the nut
    centre, which a gripper still holding the handle (the expert grasps it 6 cm from the centre) meets, so a nut held
    low on the peg counts; here the nut has to be let go. Step limit 400 control steps (robomimic's horizon for Square).
    """

    name = "rs-square"
    X_RANGE = (-0.115, -0.11)  # metres, nut centre, table frame (robosuite's sampler, relative to the top centre)
    Y_RANGE = (0.11, 0.225)
    ON_PEG_XY = 0.03  # robosuite's on_peg: |dx|, |dy| of nut centre and peg axis below this
    ON_PEG_HEIGHT = 0.05  # ... and the nut centre below this height above the table top
    HANDLE = 0.054  # metres from the nut centre to the centre of its handle, along the nut's x axis (square-nut.xml)

    def make_kwargs(self) -> dict:
        return {"env_name": self.spec.robosuite_env, "robots": "Panda"}  # NutAssemblySquare: single_object_mode=2

    def bind(self, sim) -> None:
        env, m = sim.env, sim.model
        nut = env.nuts[env.nut_id]
        self.nut = int(env.obj_body_id[nut.name])
        self.nut_joint = nut.joints[0]
        self.nut_geoms = {m.geom(g).id for g in nut.contact_geoms}
        self.peg = int(env.peg1_body_id)
        self.pegs = [int(env.peg1_body_id), int(env.peg2_body_id)]
        top = sim.table_top  # the model as compiled: flat table
        self.peg_local = {b: (m.body_pos[b] - top).copy() for b in self.pegs}
        self.peg_quat = {b: m.body_quat[b].copy() for b in self.pegs}
        g0 = m.geom(nut.contact_geoms[0]).id
        self.half = float(m.geom_size[g0][2])  # half thickness of the nut (1 cm)
        # inner half width of the square hole: the side bars' inner faces (nut frame)
        bars = [m.geom(g).id for g in nut.contact_geoms]
        inner = [abs(m.geom_pos[g][0]) - m.geom_size[g][0] for g in bars if abs(m.geom_pos[g][1]) < 1e-6
                 and abs(m.geom_pos[g][0]) < self.HANDLE - 1e-3]
        self.hole_half = float(min(inner))
        self.finger_geoms = sim.finger_geoms(0)

    def place(self, sim, rng, forced: dict | None = None) -> dict:
        tab = sim.table
        for b in self.pegs:  # the pegs stand on the tilted top, at their table-frame spots (module docstring)
            sim.model.body_pos[b] = tab.to_world(self.peg_local[b])
            sim.model.body_quat[b] = mj_mat_to_quat(tab.R @ mj_quat_to_mat(self.peg_quat[b]))
        xy = np.array([rng.uniform(*self.X_RANGE), rng.uniform(*self.Y_RANGE)])
        yaw = rng.uniform(-np.pi, np.pi)
        forced = forced or {}
        xy, yaw = np.asarray(forced.get("object_xy", xy), dtype=np.float64), float(forced.get("object_yaw", yaw))
        sim.set_free_pose(self.nut_joint, tab.to_world([xy[0], xy[1], self.half + 0.001]),
                          tab.rot_to_world(rot_z(yaw)))
        return {"object_xy": xy.tolist(), "object_yaw": float(yaw)}

    # ---- success -----------------------------------------------------------------------------------------------------
    def peg_table(self, sim) -> np.ndarray:
        """The square peg's axis point at the table top, table frame (its ``x, y``; ``z`` = 0)."""
        return np.array([self.peg_local[self.peg][0], self.peg_local[self.peg][1], 0.0])

    def nut_table(self, sim) -> tuple[np.ndarray, np.ndarray]:
        """Nut centre (3,) and rotation (3, 3) in the table frame."""
        tab = sim.table
        return tab.to_table(sim.data.xpos[self.nut]), tab.R.T @ sim.data.xmat[self.nut].reshape(3, 3)

    def axis_in_hole(self, sim) -> tuple[float, float]:
        """Where the peg axis meets the nut's mid-plane, nut frame ``(x, y)`` (metres; inf when parallel)."""
        p, R = self.nut_table(sim)
        q, n = self.peg_table(sim), np.array([0.0, 0.0, 1.0])  # the axis q + s n, table frame
        nz = R[:, 2]
        den = float(n @ nz)
        if abs(den) < 1e-6:
            return np.inf, np.inf
        s = float((p - q) @ nz) / den
        local = R.T @ (q + s * n - p)
        return float(local[0]), float(local[1])

    def on_peg(self, sim) -> bool:
        p, _ = self.nut_table(sim)
        d = p - self.peg_table(sim)
        if not (abs(d[0]) < self.ON_PEG_XY and abs(d[1]) < self.ON_PEG_XY and p[2] < self.ON_PEG_HEIGHT):
            return False
        x, y = self.axis_in_hole(sim)
        return abs(x) < self.hole_half and abs(y) < self.hole_half

    def success(self, sim) -> bool:
        return self.on_peg(sim) and not sim.touching(self.nut_geoms, self.finger_geoms)

    def supported(self, sim) -> bool:
        return touches_other(sim.data, self.nut_geoms)

    def phases(self, sim) -> dict[str, bool]:
        return {"grasped": sim.grasping(0, self.nut_geoms), "on_peg": self.on_peg(sim)}

    def metrics(self, sim) -> dict:
        p, _ = self.nut_table(sim)
        d = p - self.peg_table(sim)
        return {"nut_height": float(p[2] - self.half), "peg_offset": float(np.hypot(d[0], d[1]))}

    def peg_geom(self, sim) -> int:
        m = sim.model
        return next(g for g in range(m.ngeom) if m.geom_bodyid[g] == self.peg)


