"""``rs-three-piece-assembly``: the paper's Three-piece assembly (MimicGen's D0 variant, built here:
:mod:`sdp.envs.robosuite.scenes`) on the tilted table: a Panda puts piece 1 into the square hole of the fixed base,
then piece 2 onto piece 1, its slot over piece 1's ridge.

The base is a static body standing on the tilted top at the table's centre (its pose written into the compiled model
per episode, as ``rs-square``'s pegs): MimicGen's base is free but weighs 8.8 kg and is fixed in place by its D0
placement.
"""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import planar_yaw, rot_z

from ..sim import mj_mat_to_quat
from ..success import touches_other
from . import scenes
from .tasks import BuiltSceneTask

__all__ = ["RsThreePieceAssemblyTask"]


def wrap_angle(a: float, period: float = 2 * np.pi) -> float:
    """``a`` wrapped into ``[-period / 2, period / 2)`` (a yaw modulo a part's symmetry)."""
    return float(np.angle(np.exp(2j * np.pi * a / period))) * period / (2 * np.pi)


class RsThreePieceAssemblyTask(BuiltSceneTask):
    """``rs-three-piece-assembly``: the base (19 cm square, 3.8 cm thick, an 11.4 cm square hole), piece 1 (a 10.2 cm
    slab with a 3.4 cm ridge, 59 g) and piece 2 (a 12 cm block with a 4 cm slot under it and a knob on top, 141 g);
    :class:`~sdp.envs.robosuite.scenes.AssemblySize`.

    Placement (table frame, the episode's stream; MimicGen's D0 ranges but one): the base at the centre of the top
    with its sides along the table's axes; each piece's centre uniform in ``x`` -22 to 14 cm, ``y`` -22 to 22 cm
    (MimicGen: +-22 cm in both; a piece beyond 14 cm is out of the Panda's reach from above on a steep table), its
    yaw 90 degrees, drawn again until no two of the three footprints overlap (MimicGen's sampler rejects overlaps too).

    Success: (1) piece 1 in the hole: its centre within ``XY_TOL`` of the hole's centre in the table plane, its
    bottom within ``Z_TOL`` of the table top, its sides within ``YAW_TOL`` of the hole's; (2) piece 2 on piece 1: its
    centre within ``XY_TOL`` of piece 1's in the table plane, its bottom within ``Z_TOL`` of the slab's top, its slot
    within ``YAW_TOL`` of the ridge (either way round); (3) no finger touches either piece. Step limit 800 control
    steps.
    """

    name = "rs-three-piece-assembly"
    X_RANGE = (-0.22, 0.14)  # metres, piece centres (MimicGen D0: +-22 cm; its far 8 cm are out of the arm's reach
    Y_RANGE = (-0.22, 0.22)  # from above on a 30 degree table)
    PIECE_YAW = np.pi / 2  # MimicGen D0
    XY_TOL = 0.01  # metres
    Z_TOL = 0.006  # metres
    YAW_TOL = np.deg2rad(6.0)

    def bind(self, sim) -> None:
        env, m = sim.env, sim.model
        self.base = int(env.obj_body_id["base"])
        self.pieces = [int(env.obj_body_id["piece_1"]), int(env.obj_body_id["piece_2"])]
        self.joints = [env.objects["piece_1"].joints[0], env.objects["piece_2"].joints[0]]
        self.piece_geoms = [{m.geom(g).id for g in env.objects[k].contact_geoms} for k in ("piece_1", "piece_2")]
        self.finger_geoms = sim.finger_geoms(0)

    def place(self, sim, rng, forced: dict | None = None) -> dict:
        tab, z = sim.table, scenes.ASSEMBLY
        sim.model.body_pos[self.base] = tab.to_world([0.0, 0.0, 0.0])
        sim.model.body_quat[self.base] = mj_mat_to_quat(tab.R)
        halves = (z.base_half, z.slab_half, z.block_half)
        while True:
            xy = [np.zeros(2), *(np.array([rng.uniform(*self.X_RANGE), rng.uniform(*self.Y_RANGE)]) for _ in range(2))]
            if all(np.any(np.abs(xy[i] - xy[j]) > halves[i] + halves[j] + 0.01)
                   for i in range(3) for j in range(i + 1, 3)):
                break
        forced = forced or {}
        facts = {}
        for k, (joint, p) in enumerate(zip(self.joints, xy[1:]), start=1):
            p = np.asarray(forced.get(f"piece{k}_xy", p), dtype=np.float64)
            yaw = float(forced.get(f"piece{k}_yaw", self.PIECE_YAW))
            sim.set_free_pose(joint, tab.to_world([p[0], p[1], 0.001]), tab.rot_to_world(rot_z(yaw)))
            facts[f"piece{k}_xy"], facts[f"piece{k}_yaw"] = p.tolist(), yaw
        return facts

    # ---- geometry (table frame) --------------------------------------------------------------------------------------
    def pose(self, sim, body: int) -> tuple[np.ndarray, np.ndarray]:
        """A body's origin (3,) and rotation (3, 3), table frame."""
        tab = sim.table
        return tab.to_table(sim.data.xpos[body]), tab.R.T @ sim.data.xmat[body].reshape(3, 3)

    def seated(self, sim, k: int) -> bool:
        """Piece ``k`` (1 or 2) where it belongs: on the table in the hole (1), on piece 1's slab over its ridge (2)."""
        z = scenes.ASSEMBLY
        p, R = self.pose(sim, self.pieces[k - 1])
        if k == 1:
            goal, yaw_goal, period = np.zeros(3), 0.0, np.pi / 2
        else:
            q, Q = self.pose(sim, self.pieces[0])
            goal, yaw_goal, period = q + Q[:, 2] * z.slab_height, planar_yaw(Q), np.pi
        d = p - goal
        dyaw = wrap_angle(planar_yaw(R) - yaw_goal, period)
        return bool(np.hypot(d[0], d[1]) < self.XY_TOL and abs(d[2]) < self.Z_TOL and abs(dyaw) < self.YAW_TOL
                    and R[2, 2] > np.cos(self.YAW_TOL))

    def success(self, sim) -> bool:
        return (self.seated(sim, 1) and self.seated(sim, 2)
                and not any(sim.touching(g, self.finger_geoms) for g in self.piece_geoms))

    def supported(self, sim) -> bool:
        return all(touches_other(sim.data, g) for g in self.piece_geoms)

    def phases(self, sim) -> dict[str, bool]:
        return {"grasped_1": sim.grasping(0, self.piece_geoms[0]), "seated_1": self.seated(sim, 1),
                "grasped_2": sim.grasping(0, self.piece_geoms[1]), "seated_2": self.seated(sim, 2)}

    def metrics(self, sim) -> dict:
        p1, _ = self.pose(sim, self.pieces[0])
        p2, _ = self.pose(sim, self.pieces[1])
        return {"piece1_offset": float(np.hypot(p1[0], p1[1])),
                "piece2_offset": float(np.hypot(*(p2 - p1)[:2]))}




