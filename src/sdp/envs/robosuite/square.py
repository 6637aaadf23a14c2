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

from ..experts.base import Phase, PhaseExpert, speed_steps
from ..experts.primitives import hold_phase, in_hand_offset, pick_phases
from ..tasks.objects import planar_yaw
from .sim import _wxyz
from .tasks import SETTLE_BEFORE_CLOSE, RobosuiteTask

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
    centre, which a gripper still holding the handle (5.4 cm from the centre) meets, so a nut held low on the peg
    counts; here the nut has to be let go. Step limit 400 control steps (robomimic's horizon for Square).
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
        arm = sim.arms[0]
        self.finger_geoms = {g for g in range(m.ngeom) if arm._in_finger(m, int(m.geom_bodyid[g]))
                             and (m.geom_contype[g] or m.geom_conaffinity[g])}

    def place(self, sim, rng, forced: dict | None = None) -> dict:
        tab = sim.table
        for b in self.pegs:  # the pegs stand on the tilted top, at their table-frame spots (module docstring)
            sim.model.body_pos[b] = tab.to_world(self.peg_local[b])
            sim.model.body_quat[b] = _wxyz(tab.R @ _rot(self.peg_quat[b]))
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

    def metrics(self, sim) -> dict:
        p, _ = self.nut_table(sim)
        d = p - self.peg_table(sim)
        return {"nut_height": float(p[2] - self.half), "peg_offset": float(np.hypot(d[0], d[1]))}

    # ---- expert ------------------------------------------------------------------------------------------------------
    SHOULDER = (0.0, 0.0, 0.333)  # metres, the Panda's shoulder (joint 2) above its base
    WRIST = 0.206  # metres from the TCP back along the approach axis to the wrist (link 7's origin)
    Q7_LIMIT = 2.75  # radians: the last joint's range (+-2.90) with a margin

    def expert(self, sim, rng) -> PhaseExpert:
        """Grasp the handle from above (along the table normal), lift the nut clear of the peg top, carry it above the
        peg with its hole centred on the peg axis and its sides turned to the peg's, settle, re-centre from the nut's
        measured pose (twice), lower it along the peg, open, retreat.

        Of the four square alignments (4-fold symmetry) the carry takes the one that keeps the wrist nearest the
        shoulder (the handle towards the robot: on a table tilted down away from the robot the peg is at the edge of
        the Panda's reach) among those the last joint can turn to. The place targets use the nut's pose in the hand
        measured after the lift (:func:`in_hand_offset`: the offset of the grip point from the nut centre and any tilt
        of the nut in the fingers), so the nut, not the gripper, is put on the axis, flat in the table plane; the
        re-centring moves the command by the remaining error of the nut (the arm's steady-state lag). Before the
        descent to the handle, the close and the lowering the expert waits (up to 30 control steps) for the arm to
        reach its command: robosuite's OSC arm overshoots and lags by centimetres near the edges of its reach."""
        tab = sim.table
        speed = rng.uniform(0.8, 1.25)
        peg_top = float(self.peg_local[self.peg][2]) + float(sim.model.geom_size[self._peg_geom(sim)][2])
        hover = peg_top + self.half + rng.uniform(0.015, 0.03)  # nut centre above the table while carrying
        release = rng.uniform(0.03, 0.04)  # nut centre above the table when the fingers open
        held = {}

        def carry_pose(s, height: float):
            o, R_off = held["offset"], held["R_off"]
            R_tcp = tab.R @ rot_z(held["yaw"]) @ R_off.T  # the nut flat, its sides along the peg's
            goal = tab.to_world(self.peg_table(s) + np.array([0.0, 0.0, height]))
            return goal - R_tcp @ o, R_tcp

        def carry(s):
            held["offset"], held["R_off"] = in_hand_offset(s, self.nut)
            held["yaw"] = self._place_yaw(s)
            p, R = carry_pose(s, hover)
            return p[None], R[None]

        def centre(s):
            """The command shifted by the nut's remaining error (position, table frame; yaw), at most 3 cm."""
            p_cmd, R_cmd = s.command
            nut = s.data.xpos[self.nut]
            goal_nut = tab.to_world(self.peg_table(s) + np.array([0.0, 0.0, hover]))
            e = goal_nut - nut
            e = e * min(1.0, 0.03 / max(float(np.linalg.norm(e)), 1e-9))
            psi = planar_yaw(tab.R.T @ s.data.xmat[self.nut].reshape(3, 3))
            dpsi = float(np.angle(np.exp(1j * (held["yaw"] - psi) * 4)) / 4)  # square: modulo 90 degrees
            R = tab.R @ rot_z(dpsi) @ tab.R.T @ R_cmd[0]
            return (p_cmd[0] + e)[None], R[None]

        def lower(s):
            p, R = s.command
            return (p[0] + (release - hover) * tab.normal)[None], R[0][None]

        def lift(s):
            p, R = s.command
            h = tab.to_table(s.data.xpos[self.nut])[2]
            return (p[0] + (hover + 0.01 - h) * tab.normal)[None], R[0][None]

        def retreat(s):
            p, R = s.command
            return (p[0] + 0.08 * tab.normal)[None], R[0][None]

        pregrasp, descend, close = pick_phases(sim, rng, self.nut, 0.02, symmetry=2, yaw_offset=np.pi / 2,
                                               speed=speed, along=self.HANDLE)
        return PhaseExpert(sim, [
            pregrasp, *_wait(sim, [-1.0], tol=0.006), descend,
            hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0], "settle"), *_wait(sim, [-1.0]), close,
            Phase("lift", lift, speed_steps(rng, 1.2, speed), [1.0]),
            Phase("carry", carry, speed_steps(rng, 2.0, speed), [1.0]),
            hold_phase(rng, 0.4, [1.0], "hover"),
            Phase("centre", centre, speed_steps(rng, 0.4, 1.0), [1.0]),
            hold_phase(rng, 0.3, [1.0], "aim"),
            Phase("centre2", centre, speed_steps(rng, 0.3, 1.0), [1.0]),
            hold_phase(rng, 0.2, [1.0], "aim2"),
            *_wait(sim, [1.0]),
            Phase("lower", lower, speed_steps(rng, 1.0, speed), [1.0]),
            hold_phase(rng, 0.4, [-1.0], "release"),
            Phase("retreat", retreat, speed_steps(rng, 0.8, speed), [-1.0]),
        ])

    def _place_yaw(self, sim) -> float:
        """Nut yaw (table frame) for the place: of the four square alignments, the one with the wrist nearest the
        shoulder among those the last joint reaches (ties: the smaller turn)."""
        tab = sim.table
        R_nut = tab.R.T @ sim.data.xmat[self.nut].reshape(3, 3)
        psi = planar_yaw(R_nut)
        arm = sim.arms[0]
        q7 = float(sim.data.qpos[arm.joint_qadr[-1]])
        shoulder = sim.data.xpos[sim.model.body(arm.robot.robot_model.root_body).id] + np.asarray(self.SHOULDER)
        o, R_off = in_hand_offset(sim, self.nut)
        best = None
        for k in range(4):
            yaw = -np.pi + k * np.pi / 2  # the alignments -180, -90, 0, 90 degrees
            turn = float(np.angle(np.exp(1j * (yaw - psi))))
            R_tcp = tab.R @ rot_z(yaw) @ R_off.T
            tcp = tab.to_world(self.peg_table(sim) + np.array([0.0, 0.0, 0.16])) - R_tcp @ o
            wrist = tcp - self.WRIST * R_tcp[:, 2]
            reach = max(float(np.linalg.norm(wrist - shoulder)), 0.70)
            ok = abs(q7 - turn) < self.Q7_LIMIT
            cost = (not ok, round(reach, 2), abs(turn))
            if best is None or cost < best[0]:
                best = (cost, yaw)
        return float(best[1])

    def _peg_geom(self, sim) -> int:
        m = sim.model
        return next(g for g in range(m.ngeom) if m.geom_bodyid[g] == self.peg)


def _wait(sim, grip, tol: float = 0.004, seconds: float = 1.5) -> list[Phase]:
    """Holds of one step each, skipped from the first one that finds the TCP within ``tol`` metres of its command: the
    expert waits (at most ``seconds``) for the arm, whose OSC controller lags its target by centimetres near the edges
    of its reach, before it closes or lowers."""
    def arrived(s):
        return float(np.linalg.norm(s.ee_pose(0)[0] - s.command[0][0])) < tol

    return [Phase("wait", lambda s: s.command, 1, list(grip), skip=arrived) for _ in range(int(round(seconds * 20)))]


def _rot(q_wxyz) -> np.ndarray:
    import mujoco

    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(q_wxyz, dtype=np.float64))
    return R.reshape(3, 3)

