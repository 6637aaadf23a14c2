"""The scripted expert of ``rs-square`` (:class:`~sdp.envs.robosuite.square.RsSquareTask`): grasp the nut's handle,
carry the nut over the peg with its sides turned to the peg's, re-centre, lower it along the peg
(:class:`_PlaceMoves`).

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

import numpy as np

from sdp.envs.robosuite.square import RsSquareTask
from sdp.experts.base import Phase, PhaseExpert, speed_steps
from sdp.experts.primitives import hold_phase, in_hand_offset, pick_phases, wait_phases
from sdp.experts.robosuite import SETTLE_BEFORE_CLOSE
from sdp.geometry.rotations import planar_yaw, rot_z

TURN_IN_PLACE = 2.2  # radians: larger turns are made before the carry
CARRY_SECONDS = 2.6  # nominal duration of the carry over the peg
GRASP_ALONG = 0.060  # metres from the nut centre to the grasp point on the handle
GRASP_HEIGHT = 0.013  # metres of the TCP above the table at the grasp, before the demo's -6 to +2 mm
SHOULDER = (0.0, 0.0, 0.333)  # metres, the Panda's shoulder (joint 2) above its base
WRIST = 0.206  # metres from the TCP back along the approach axis to the wrist (link 7's origin)


def expert(task, sim, rng) -> PhaseExpert:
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
    motion (:func:`_place_yaw`); a turn to it larger than ``TURN_IN_PLACE`` is made before the carry, about the
    approach axis, where the arm has room, slowly (turning up to 180 degrees during the carry drove the wrist
    into its limits at the edge of the reach; a fast turn left the arm centimetres off its command). The place
    targets use the nut's pose in the hand measured before the carry
    (:func:`in_hand_offset`: the offset of the grip point from the nut centre and any tilt of the nut in the
    fingers), so the nut, not the gripper, is put on the axis, flat in the table plane; the re-centring moves the
    command by the remaining error of the nut (the arm's steady-state lag). The carry takes ``CARRY_SECONDS``
    (nominal): robosuite's OSC arm lags a moving target by centimetres near the edges of its reach and swings past
    it when the target stops, so before the descent to the handle, the close, each re-centring and the lowering the
    expert waits (up to 30 control steps each) for the arm to reach its command and, over the peg, for the nut to
    be still (:func:`~sdp.experts.primitives.wait_phases`)."""
    speed = rng.uniform(0.8, 1.25)
    peg_top = float(task.peg_local[task.peg][2]) + float(sim.model.geom_size[task.peg_geom(sim)][2])
    hover = peg_top + task.half + rng.uniform(0.015, 0.03)  # nut centre above the table while carrying
    m = _PlaceMoves(task, sim.table, hover, release=rng.uniform(0.03, 0.04))
    pregrasp, align, descend, close = pick_phases(sim, rng, task.nut, GRASP_HEIGHT, symmetry=2,
                                                  yaw_offset=np.pi / 2, speed=speed, along=GRASP_ALONG,
                                                  align_height=0.03)
    return PhaseExpert(sim, [
        pregrasp, *wait_phases(sim, [-1.0], tol=0.006), align, *wait_phases(sim, [-1.0]), descend,
        hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0], "settle"), *wait_phases(sim, [-1.0]), close,
        Phase("lift", m.lift, speed_steps(rng, 1.2, speed), [1.0]),
        Phase("turn", m.turn, speed_steps(rng, 2.0, speed), [1.0], skip=m.small_turn),
        *wait_phases(sim, [1.0], tol=0.01),
        Phase("carry", m.carry, speed_steps(rng, CARRY_SECONDS, speed), [1.0]),
        hold_phase(rng, 0.4, [1.0], "hover"), *wait_phases(sim, [1.0], body=task.nut),
        Phase("centre", m.centre, speed_steps(rng, 0.4, 1.0), [1.0]), *wait_phases(sim, [1.0], body=task.nut),
        Phase("centre2", m.centre, speed_steps(rng, 0.3, 1.0), [1.0]), *wait_phases(sim, [1.0], body=task.nut),
        Phase("lower", m.lower, speed_steps(rng, 1.0, speed), [1.0]),
        hold_phase(rng, 0.4, [-1.0], "release"),
        Phase("retreat", m.retreat, speed_steps(rng, 0.8, speed), [-1.0]),
    ])


def _place_yaw(task, sim, height: float) -> float:
    """Nut yaw (table frame) for the place, of the four square alignments: the one whose carry pose (the nut centre
    ``height`` above the table on the peg axis) a damped least-squares solve from the arm's current joints reaches
    with the smallest largest joint change (turning the nut by up to 180 degrees through the OSC arm's wrist drives
    it into its limits); when the solve reaches none (the peg at the edge of the Panda's reach on a steep table),
    the one with the wrist nearest the shoulder."""
    tab = sim.table
    psi = planar_yaw(task.nut_table(sim)[1])
    arm = sim.arms[0]
    q = sim.data.qpos[arm.joint_qadr].copy()
    shoulder = sim.data.xpos[sim.model.body(arm.robot.robot_model.root_body).id] + np.asarray(SHOULDER)
    o, R_off = in_hand_offset(sim, task.nut)
    best = None
    for k in range(4):
        yaw = -np.pi + k * np.pi / 2  # the alignments -180, -90, 0, 90 degrees
        R_tcp = tab.R @ rot_z(yaw) @ R_off.T
        tcp = tab.to_world(task.peg_table(sim) + np.array([0.0, 0.0, height])) - R_tcp @ o
        try:
            move = float(np.abs(sim.solve_joints(0, tcp, R_tcp, q0=q) - q).max())
        except RuntimeError:
            move = np.inf
        reach = float(np.linalg.norm(tcp - WRIST * R_tcp[:, 2] - shoulder))
        turn = abs(float(np.angle(np.exp(1j * (yaw - psi)))))
        cost = (move, reach, turn) if np.isfinite(move) else (np.inf, round(reach, 2), turn)
        if best is None or cost < best[0]:
            best = (cost, yaw)
    return float(best[1])


class _PlaceMoves:
    """The targets of :func:`expert` after the grasp: each method maps the sim to the command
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
        self.yaw = _place_yaw(self.task, s, self.hover)
        psi = planar_yaw(self.task.nut_table(s)[1])
        return abs(float(np.angle(np.exp(1j * (self.yaw - psi))))) < TURN_IN_PLACE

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
