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

from sdp.geometry.rotations import planar_yaw, rot_z

from ..experts.base import Phase, PhaseExpert, speed_steps
from ..experts.primitives import hold_phase, in_hand_offset, pick_phases, wait_phases
from ..sim import mj_mat_to_quat, mj_quat_to_mat
from ..success import touches_other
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
    centre, which a gripper still holding the handle (the expert grasps it 6 cm from the centre) meets, so a nut held
    low on the peg counts; here the nut has to be let go. Step limit 400 control steps (robomimic's horizon for Square).
    """

    name = "rs-square"
    X_RANGE = (-0.115, -0.11)  # metres, nut centre, table frame (robosuite's sampler, relative to the top centre)
    Y_RANGE = (0.11, 0.225)
    ON_PEG_XY = 0.03  # robosuite's on_peg: |dx|, |dy| of nut centre and peg axis below this
    ON_PEG_HEIGHT = 0.05  # ... and the nut centre below this height above the table top
    HANDLE = 0.054  # metres from the nut centre to the centre of its handle, along the nut's x axis (square-nut.xml)
    TURN_IN_PLACE = 2.2  # radians: larger turns are made before the carry (expert)
    CARRY_SECONDS = 2.6  # nominal duration of the carry over the peg (expert)
    GRASP_ALONG = 0.060  # metres from the nut centre to the grasp point on the handle (expert)
    GRASP_HEIGHT = 0.013  # metres of the TCP above the table at the grasp, before the demo's -6 to +2 mm (expert)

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

    # ---- expert ------------------------------------------------------------------------------------------------------
    SHOULDER = (0.0, 0.0, 0.333)  # metres, the Panda's shoulder (joint 2) above its base
    WRIST = 0.206  # metres from the TCP back along the approach axis to the wrist (link 7's origin)

    def expert(self, sim, rng) -> PhaseExpert:
        """Grasp the handle from above (along the table normal), lift the nut clear of the peg top, turn it (large
        turns only), carry it above the peg with its hole centred on the peg axis and its sides turned to the peg's,
        wait until it is still, re-centre from the nut's measured pose (twice, waiting again), lower it along the peg,
        open, retreat.

        The grasp: the pre-grasp above the handle, then ``align`` 3 cm above the grasp point without the pre-grasp's
        lateral offset, then a straight descent (on a slanted descent the lagging arm landed a pad on the ring). The
        TCP ends 0.7 to 1.5 cm above the table (``GRASP_HEIGHT`` with the demo's offset), so that the finger pads (1.6
        cm tall, reaching 2 mm past the TCP) close on the lower part of the 2 cm tall handle; with the TCP at the
        handle's top edge the pads only brushed it and the nut stayed on the table. The grasp point is 6 cm from the
        nut centre (``GRASP_ALONG``; the handle's centre is at 5.4 cm), so that the open fingers, 8.7 cm apart, come
        down clear of the ring's corners.

        Of the four square alignments (4-fold symmetry) the place takes the one the arm reaches with the least joint
        motion (:meth:`_place_yaw`); a turn to it larger than ``TURN_IN_PLACE`` is made before the carry, about the
        approach axis, where the arm has room, slowly (turning up to 180 degrees during the carry drove the wrist
        into its limits at the edge of the reach; a fast turn left the arm centimetres off its command). The place
        targets use the nut's pose in the hand measured before the carry
        (:func:`in_hand_offset`: the offset of the grip point from the nut centre and any tilt of the nut in the
        fingers), so the nut, not the gripper, is put on the axis, flat in the table plane; the re-centring moves the
        command by the remaining error of the nut (the arm's steady-state lag). The carry takes ``CARRY_SECONDS``
        (nominal): robosuite's OSC arm lags a moving target by centimetres near the edges of its reach and swings past
        it when the target stops, so before the descent to the handle, the close, each re-centring and the lowering the
        expert waits (up to 30 control steps each) for the arm to reach its command and, over the peg, for the nut to
        be still (:func:`~sdp.envs.experts.primitives.wait_phases`)."""
        speed = rng.uniform(0.8, 1.25)
        peg_top = float(self.peg_local[self.peg][2]) + float(sim.model.geom_size[self._peg_geom(sim)][2])
        hover = peg_top + self.half + rng.uniform(0.015, 0.03)  # nut centre above the table while carrying
        m = _PlaceMoves(self, sim.table, hover, release=rng.uniform(0.03, 0.04))
        pregrasp, align, descend, close = pick_phases(sim, rng, self.nut, self.GRASP_HEIGHT, symmetry=2,
                                                      yaw_offset=np.pi / 2, speed=speed, along=self.GRASP_ALONG,
                                                      align_height=0.03)
        return PhaseExpert(sim, [
            pregrasp, *wait_phases(sim, [-1.0], tol=0.006), align, *wait_phases(sim, [-1.0]), descend,
            hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0], "settle"), *wait_phases(sim, [-1.0]), close,
            Phase("lift", m.lift, speed_steps(rng, 1.2, speed), [1.0]),
            Phase("turn", m.turn, speed_steps(rng, 2.0, speed), [1.0], skip=m.small_turn),
            *wait_phases(sim, [1.0], tol=0.01),
            Phase("carry", m.carry, speed_steps(rng, self.CARRY_SECONDS, speed), [1.0]),
            hold_phase(rng, 0.4, [1.0], "hover"), *wait_phases(sim, [1.0], body=self.nut),
            Phase("centre", m.centre, speed_steps(rng, 0.4, 1.0), [1.0]), *wait_phases(sim, [1.0], body=self.nut),
            Phase("centre2", m.centre, speed_steps(rng, 0.3, 1.0), [1.0]), *wait_phases(sim, [1.0], body=self.nut),
            Phase("lower", m.lower, speed_steps(rng, 1.0, speed), [1.0]),
            hold_phase(rng, 0.4, [-1.0], "release"),
            Phase("retreat", m.retreat, speed_steps(rng, 0.8, speed), [-1.0]),
        ])

    def _place_yaw(self, sim, height: float) -> float:
        """Nut yaw (table frame) for the place, of the four square alignments: the one whose carry pose (the nut centre
        ``height`` above the table on the peg axis) a damped least-squares solve from the arm's current joints reaches
        with the smallest largest joint change (turning the nut by up to 180 degrees through the OSC arm's wrist drives
        it into its limits); when the solve reaches none (the peg at the edge of the Panda's reach on a steep table),
        the one with the wrist nearest the shoulder."""
        tab = sim.table
        psi = planar_yaw(self.nut_table(sim)[1])
        arm = sim.arms[0]
        q = sim.data.qpos[arm.joint_qadr].copy()
        shoulder = sim.data.xpos[sim.model.body(arm.robot.robot_model.root_body).id] + np.asarray(self.SHOULDER)
        o, R_off = in_hand_offset(sim, self.nut)
        best = None
        for k in range(4):
            yaw = -np.pi + k * np.pi / 2  # the alignments -180, -90, 0, 90 degrees
            R_tcp = tab.R @ rot_z(yaw) @ R_off.T
            tcp = tab.to_world(self.peg_table(sim) + np.array([0.0, 0.0, height])) - R_tcp @ o
            try:
                move = float(np.abs(sim.solve_joints(0, tcp, R_tcp, q0=q) - q).max())
            except RuntimeError:
                move = np.inf
            reach = float(np.linalg.norm(tcp - self.WRIST * R_tcp[:, 2] - shoulder))
            turn = abs(float(np.angle(np.exp(1j * (yaw - psi)))))
            cost = (move, reach, turn) if np.isfinite(move) else (np.inf, round(reach, 2), turn)
            if best is None or cost < best[0]:
                best = (cost, yaw)
        return float(best[1])

    def _peg_geom(self, sim) -> int:
        m = sim.model
        return next(g for g in range(m.ngeom) if m.geom_bodyid[g] == self.peg)


class _PlaceMoves:
    """The targets of :meth:`RsSquareTask.expert` after the grasp: each method maps the sim to the command
    ``(positions (1, 3), rotations (1, 3, 3))`` of one phase. ``hover``: nut centre above the table while carrying;
    ``release``: when the fingers open. The nut's pose in the hand and the place yaw, found on the way
    (``in_hand_offset``, ``_place_yaw``), are kept here."""

    def __init__(self, task: RsSquareTask, tab, hover: float, release: float):
        self.task, self.tab, self.hover, self.release = task, tab, hover, release
        self.offset = self.R_off = self.yaw = None

    def carry_pose(self, s, height: float):
        R_tcp = self.tab.R @ rot_z(self.yaw) @ self.R_off.T  # the nut flat, its sides along the peg's
        goal = self.tab.to_world(self.task.peg_table(s) + np.array([0.0, 0.0, height]))
        return goal - R_tcp @ self.offset, R_tcp

    def small_turn(self, s) -> bool:
        """Choose the place alignment; whether the turn to it is small enough to be made during the carry."""
        self.offset, self.R_off = in_hand_offset(s, self.task.nut)
        self.yaw = self.task._place_yaw(s, self.hover)
        psi = planar_yaw(self.task.nut_table(s)[1])
        return abs(float(np.angle(np.exp(1j * (self.yaw - psi))))) < self.task.TURN_IN_PLACE

    def turn(self, s):
        """Turn the nut about the approach axis to its place alignment, the TCP in place: a turn of more than
        ``TURN_IN_PLACE`` is made here, near the robot (mostly by the last joint), not on the way to the peg at the
        edge of the arm's reach."""
        p, _ = s.command
        return p, (self.tab.R @ rot_z(self.yaw) @ self.R_off.T)[None]

    def carry(self, s):
        self.offset, self.R_off = in_hand_offset(s, self.task.nut)
        p, R = self.carry_pose(s, self.hover)
        return p[None], R[None]

    def centre(self, s):
        """The command shifted by the nut's remaining error (position, table frame; yaw), at most 3 cm."""
        p_cmd, R_cmd = s.command
        nut = s.data.xpos[self.task.nut]
        goal_nut = self.tab.to_world(self.task.peg_table(s) + np.array([0.0, 0.0, self.hover]))
        e = goal_nut - nut
        e = e * min(1.0, 0.03 / max(float(np.linalg.norm(e)), 1e-9))
        psi = planar_yaw(self.task.nut_table(s)[1])
        dpsi = float(np.angle(np.exp(1j * (self.yaw - psi) * 4)) / 4)  # square: modulo 90 degrees
        R = self.tab.R @ rot_z(dpsi) @ self.tab.R.T @ R_cmd[0]
        return (p_cmd[0] + e)[None], R[None]

    def lower(self, s):
        p, R = s.command
        return (p[0] + (self.release - self.hover) * self.tab.normal)[None], R[0][None]

    def lift(self, s):
        p, R = s.command
        h = self.tab.to_table(s.data.xpos[self.task.nut])[2]
        return (p[0] + (self.hover + 0.01 - h) * self.tab.normal)[None], R[0][None]

    def retreat(self, s):
        p, R = s.command
        return (p[0] + 0.08 * self.tab.normal)[None], R[0][None]
