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

from ..experts.base import Phase, PhaseExpert, speed_steps
from ..experts.primitives import hold_phase, in_hand_offset, pick_phases, wait_phases
from ..sim import mj_mat_to_quat
from ..success import touches_other
from . import scenes
from .tasks import SETTLE_BEFORE_CLOSE, BuiltSceneTask

__all__ = ["RsThreePieceAssemblyTask"]


def _angle(a: float, period: float = 2 * np.pi) -> float:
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
    CARRY_SECONDS = 2.4  # nominal duration of a carry (expert)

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
        dyaw = _angle(planar_yaw(R) - yaw_goal, period)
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

    # ---- expert ------------------------------------------------------------------------------------------------------
    def expert(self, sim, rng) -> PhaseExpert:
        """Piece 1 by its ridge, then piece 2 by its knob, each: grasp from above, lift clear of everything, turn
        about the normal to the nearest alignment (piece 1: the hole's sides, modulo 90 degrees; piece 2: the ridge as
        it lies, modulo 180), carry it above its goal (piece 1 high enough to pass over piece 2), lower it to just above
        the goal, wait until it is still, re-centre from its measured pose
        (twice), lower it, open, retreat along the normal. The place targets use the piece's pose in the hand
        measured before the carry (:func:`in_hand_offset`) and, for piece 2, piece 1's measured pose."""
        z = scenes.ASSEMBLY
        speed = rng.uniform(0.8, 1.25)
        tall = z.slot_height + z.top_height + 2 * z.knob_half  # piece 2 standing: 16 cm
        low = z.base_height + rng.uniform(0.02, 0.03)
        travel = tall + rng.uniform(0.02, 0.03) if self._in_the_way(sim) else low + 0.02
        first = _Placing(self, sim.table, 0, travel=travel, hover=low, release=0.004)
        hover = z.slab_height + z.ridge_height + rng.uniform(0.02, 0.03)
        second = _Placing(self, sim.table, 1, travel=hover, hover=hover, release=z.slab_height + 0.004)
        phases = []
        for k, moves, grasp_h, sym, yaw_off in ((0, first, z.slab_height + z.ridge_height - 0.017, 2, np.pi / 2),
                                                (1, second, z.slot_height + z.top_height + z.knob_half, 4, 0.0)):
            pregrasp, align, descend, close = pick_phases(sim, rng, self.pieces[k], grasp_h, symmetry=sym,
                                                          yaw_offset=yaw_off, speed=speed, align_height=0.03)
            body = self.pieces[k]
            phases += [
                pregrasp, *wait_phases(sim, [-1.0], tol=0.006), align, *wait_phases(sim, [-1.0]), descend,
                hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0], "settle"), *wait_phases(sim, [-1.0]), close,
                Phase(f"lift{k + 1}", moves.lift, speed_steps(rng, 1.2, speed), [1.0]),
                Phase(f"turn{k + 1}", moves.turn, speed_steps(rng, 1.4, speed), [1.0]),
                *wait_phases(sim, [1.0], tol=0.01),
                Phase(f"carry{k + 1}", moves.carry, speed_steps(rng, self.CARRY_SECONDS, speed), [1.0]),
                Phase(f"down{k + 1}", moves.down, speed_steps(rng, 0.8, speed), [1.0]),
                hold_phase(rng, 0.3, [1.0], "hover"), *wait_phases(sim, [1.0], body=body),
                Phase("centre", moves.centre, speed_steps(rng, 0.4, 1.0), [1.0]), *wait_phases(sim, [1.0], body=body),
                Phase("centre2", moves.centre, speed_steps(rng, 0.3, 1.0), [1.0]),
                *wait_phases(sim, [1.0], body=body),
                Phase(f"lower{k + 1}", moves.lower, speed_steps(rng, 1.0, speed), [1.0]),
                *wait_phases(sim, [1.0], seconds=0.5),
                hold_phase(rng, 0.4, [-1.0], "release"),
                Phase("retreat", moves.retreat, speed_steps(rng, 0.8, speed), [-1.0]),
            ]
        return PhaseExpert(sim, phases)

    def _in_the_way(self, sim) -> bool:
        """Whether piece 2 stands near the straight carry of piece 1 to the hole (its footprint within 2 cm of piece
        1's swept one): then piece 1 is carried over it, else low (lifted 16 cm beside the robot's base, the arm
        folds into its joint limits)."""
        z = scenes.ASSEMBLY
        p1, p2 = self.pose(sim, self.pieces[0])[0][:2], self.pose(sim, self.pieces[1])[0][:2]
        s = float(np.clip(((p2 - p1) @ (-p1)) / max(float(p1 @ p1), 1e-12), 0.0, 1.0))
        nearest = p1 * (1.0 - s)  # the point of the path from piece 1 to the hole's centre nearest piece 2
        return float(np.linalg.norm(p2 - nearest)) < (z.block_half + z.slab_half) * np.sqrt(2) + 0.02


class _Placing:
    """The targets of one placement of :meth:`RsThreePieceAssemblyTask.expert` (each maps the sim to ``(positions (1,
    3), rotations (1, 3, 3))``): piece ``k`` (0 or 1) carried with its origin ``travel`` above the table (clear of
    the other piece), lowered to ``hover`` over its goal, re-centred there and let go ``release`` above the table
    (origin heights, table frame)."""

    def __init__(self, task: RsThreePieceAssemblyTask, tab, k: int, travel: float, hover: float, release: float):
        self.task, self.tab, self.k, self.travel, self.hover, self.release = task, tab, k, travel, hover, release
        self.body = task.pieces[k]
        self.offset = self.R_off = self.yaw = None

    def goal(self, s) -> tuple[np.ndarray, float, float]:
        """Where the piece's origin goes in the table plane (3,; ``z`` = 0), its goal yaw and that yaw's period."""
        if self.k == 0:
            return np.zeros(3), 0.0, np.pi / 2
        q, Q = self.task.pose(s, self.task.pieces[0])
        return np.array([q[0], q[1], 0.0]), planar_yaw(Q), np.pi

    def choose_yaw(self, s) -> float:
        _, R = self.task.pose(s, self.body)
        _, g, period = self.goal(s)
        psi = planar_yaw(R)
        return psi + _angle(g - psi, period)

    def pose_at(self, s, height: float):
        """The TCP that puts the piece's origin ``height`` over its goal, at the chosen yaw, flat."""
        R_tcp = self.tab.R @ rot_z(self.yaw) @ self.R_off.T
        g, _, _ = self.goal(s)
        return (self.tab.to_world(g + np.array([0.0, 0.0, height])) - R_tcp @ self.offset)[None], R_tcp[None]

    def lift(self, s):
        p, R = s.command
        h = self.tab.to_table(s.data.xpos[self.body])[2]
        return (p[0] + (self.travel - h) * self.tab.normal)[None], R[0][None]

    def turn(self, s):
        self.offset, self.R_off = in_hand_offset(s, self.body)
        self.yaw = self.choose_yaw(s)
        p, _ = s.command
        return p, (self.tab.R @ rot_z(self.yaw) @ self.R_off.T)[None]

    def carry(self, s):
        self.offset, self.R_off = in_hand_offset(s, self.body)
        return self.pose_at(s, self.travel)

    def down(self, s):
        return self.pose_at(s, self.hover)

    def centre(self, s):
        """The command moved by the piece's remaining error over its goal (table frame, at most 3 cm) and turned by its
        remaining yaw error."""
        p_cmd, R_cmd = s.command
        g, _, _ = self.goal(s)
        p, R = self.task.pose(s, self.body)
        e = g + np.array([0.0, 0.0, self.hover]) - p
        e = e * min(1.0, 0.03 / max(float(np.linalg.norm(e)), 1e-9))
        self.yaw = self.choose_yaw(s)
        dyaw = _angle(self.yaw - planar_yaw(R))
        R_new = self.tab.R @ rot_z(dyaw) @ self.tab.R.T @ R_cmd[0]
        return (p_cmd[0] + self.tab.R @ e)[None], R_new[None]

    def lower(self, s):
        p, R = s.command
        return (p[0] + (self.release - self.hover) * self.tab.normal)[None], R[0][None]

    def retreat(self, s):
        p, R = s.command
        return (p[0] + 0.08 * self.tab.normal)[None], R[0][None]
