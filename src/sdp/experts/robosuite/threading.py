"""The scripted expert of ``rs-threading`` (:class:`~sdp.envs.robosuite.threading.RsThreadingTask`): grasp the needle by
its handle, bring it onto the ring's axis behind the ring and push the tip through in re-aimed parts
(:class:`_ThreadMoves`).

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

import numpy as np

from sdp.envs.gripper import UPRIGHT
from sdp.envs.robosuite import scenes
from sdp.envs.robosuite.threading import RsThreadingTask
from sdp.experts.base import Phase, PhaseExpert, speed_steps
from sdp.experts.primitives import hold_phase, in_hand_offset, path_margin, pick_phases, turn_poses, wait_phases
from sdp.experts.robosuite import SETTLE_BEFORE_CLOSE
from sdp.geometry.rotations import axis_angle_to_matrix, planar_yaw, rot_x, rot_z

PRE_INSERT = 0.035  # metres of the tip before the mid-plane where the expert lines the needle up
INSERT = 0.065  # metres the expert pushes the needle along the axis from there
INSERT_PARTS = 4  # the insertion in parts, each re-aimed from the needle's measured pose
TURN_HEIGHT = 0.10  # metres of the TCP above the table where the needle is turned
CARRY_SECONDS = 2.4  # nominal duration of the carry to the ring
GRASP_PITCH = -0.35  # radians: the approach tilted 20 degrees about the closing axis, along the shaft


# ---- expert ------------------------------------------------------------------------------------------------------
def expert(task, sim, rng) -> PhaseExpert:
    """Grasp the handle from above (closing across the shaft), lift the needle above the ring's height, carry it,
    turned about the table normal, to a pose behind and above the ring with the shaft along the hole's axis, lower
    it onto the axis ``PRE_INSERT`` before the ring, wait for the arm, re-centre the tip from the needle's measured
    pose (twice), push it ``INSERT`` along the axis at constant speed in ``INSERT_PARTS`` parts, each re-aimed,
    and hold.

    The targets put the needle, not the gripper, where it should be: they use the needle's pose in the hand
    measured after the lift (:func:`in_hand_offset`: the grip point on the handle and any tilt of the needle in the
    fingers). The approach is tilted 20 degrees about the closing axis (``GRASP_PITCH``): straight down the
    normal, the wrist's pitch joint reached its limit at the grasp or during the carry on steep tables
    (docs/benchmark.md). Of the two sides the handle can be gripped from, the expert takes the one whose insertion
    poses leave the arm's joints farthest from their limits (:func:`_grasp_side`)."""
    speed = rng.uniform(0.8, 1.25)
    m = _ThreadMoves(task, sim.table, stage=rng.uniform(0.03, 0.05))
    pregrasp, align, descend, close = pick_phases(sim, rng, task.needle, scenes.NEEDLE.handle_half, symmetry=1,
                                                  yaw_offset=_grasp_side(task, sim, m), speed=speed,
                                                  along=scenes.NEEDLE.handle_centre, align_height=0.03,
                                                  pitch=GRASP_PITCH)
    return PhaseExpert(sim, [
        pregrasp, *wait_phases(sim, [-1.0], tol=0.006), align, *wait_phases(sim, [-1.0]), descend,
        hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0], "settle"), *wait_phases(sim, [-1.0]), close,
        Phase("lift", m.lift(TURN_HEIGHT), speed_steps(rng, 1.0, speed), [1.0]),
        *wait_phases(sim, [1.0], tol=0.01),
        Phase("turn", m.turn, speed_steps(rng, 1.6, speed), [1.0]),
        *wait_phases(sim, [1.0], tol=0.01),
        Phase("carry", m.stage_pose, speed_steps(rng, CARRY_SECONDS, speed), [1.0]),
        *wait_phases(sim, [1.0], tol=0.005),
        Phase("approach", m.pre_insert, speed_steps(rng, 0.8, speed), [1.0]),
        *wait_phases(sim, [1.0], body=task.needle),
        Phase("centre", m.centre, speed_steps(rng, 0.4, 1.0), [1.0]), *wait_phases(sim, [1.0], body=task.needle),
        Phase("centre2", m.centre, speed_steps(rng, 0.3, 1.0), [1.0]), *wait_phases(sim, [1.0], body=task.needle),
        *[ph for k in range(1, INSERT_PARTS + 1) for ph in (
            Phase(f"insert{k}", m.insert_to(PRE_INSERT - INSERT * k / INSERT_PARTS),
                  speed_steps(rng, 1.6 / INSERT_PARTS, speed), [1.0], linear=True),
            *wait_phases(sim, [1.0], seconds=0.3))],
        hold_phase(rng, 1.0, [1.0], "hold"),
    ])


def _grasp_side(task, sim, moves: _ThreadMoves) -> float:
    """The grasp's closing direction, ``+-pi/2`` from the needle's axis: the one whose path (grasp, lift, the turn
    in four parts, the carry's end, the start and end of the insertion; the needle held at the handle's centre)
    keeps the arm's joints farthest from their limits, each pose solved by damped least squares from the one
    before, as the arm moves through them. The turn is made mostly by the last joint, whose range (+-166 degrees)
    leaves room for the needle's turn on one side only when the grasp already turned it far."""
    tab = sim.table
    R_needle = tab.R.T @ sim.data.xmat[task.needle].reshape(3, 3)
    yaw = planar_yaw(R_needle)
    grasp = tab.to_table(sim.data.xpos[task.needle]) + R_needle[:, 0] * scenes.NEEDLE.handle_centre
    lifted = grasp + np.array([0.0, 0.0, TURN_HEIGHT - grasp[2]])
    best = None
    for side in (np.pi / 2, -np.pi / 2):
        R_grasp = rot_z(yaw + side) @ UPRIGHT @ rot_x(GRASP_PITCH)  # the TCP at the grasp, table frame
        moves.R_off = R_grasp.T @ R_needle
        moves.offset = moves.R_off @ np.array([-scenes.NEEDLE.handle_centre, 0.0, 0.0])
        end = [moves.tcp_for(*moves.needle_goal(before, above)) for before, above in
               ((PRE_INSERT + moves.stage, moves.stage), (PRE_INSERT, 0.0),
                (PRE_INSERT - INSERT, 0.0))]
        lift_w = tab.to_world(lifted)
        path = [(tab.to_world(grasp), tab.R @ R_grasp), *turn_poses(lift_w, tab.R @ R_grasp, end[0][1][0]),
                *((p[0], R[0]) for p, R in end)]
        margin = path_margin(sim, path)
        if best is None or margin > best[0]:
            best = (margin, side)
    moves.offset = moves.R_off = None
    return float(best[1])


class _ThreadMoves:
    """The targets of :func:`expert` after the grasp (each maps the sim to ``(positions (1, 3),
    rotations (1, 3, 3))``). ``stage``: how far above the axis (and as far further back) the carry ends."""

    def __init__(self, task: RsThreadingTask, tab, stage: float):
        self.task, self.tab, self.stage = task, tab, stage
        self.offset = self.R_off = None

    def needle_goal(self, tip_before: float, above: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Needle body pose (world) with the shaft on the hole's axis, the tip ``tip_before`` before the ring's
        mid-plane and ``above`` over the axis, the needle's ``z`` along the table normal."""
        c, a = self.task.ring_frame()
        x = -a  # the tip lies at the needle's -x
        R = np.stack([x, np.cross([0.0, 0.0, 1.0], x), [0.0, 0.0, 1.0]], axis=1)
        tip = c - a * tip_before + np.array([0.0, 0.0, above])
        centre = tip - R[:, 0] * scenes.NEEDLE.tip
        return self.tab.to_world(centre), self.tab.R @ R

    def tcp_for(self, p_needle, R_needle):
        R_tcp = R_needle @ self.R_off.T
        return (p_needle - R_tcp @ self.offset)[None], R_tcp[None]

    def lift(self, height: float):
        """The target of a lift along the table normal to ``height`` (TCP above the table)."""
        def target(s):
            p, R = s.command
            h = self.tab.to_table(p[0])[2]
            return (p[0] + (height - h) * self.tab.normal)[None], R[0][None]
        return target

    def turn(self, s):
        """The TCP in place, turned about the table normal so that the needle points along the hole's axis (the turn
        made where the arm has room, not during the carry to the ring)."""
        self.offset, self.R_off = in_hand_offset(s, self.task.needle)
        p, _ = s.command
        _, R_tcp = self.tcp_for(*self.needle_goal(PRE_INSERT))
        return p, R_tcp

    def stage_pose(self, s):
        self.offset, self.R_off = in_hand_offset(s, self.task.needle)
        return self.tcp_for(*self.needle_goal(PRE_INSERT + self.stage, self.stage))

    def pre_insert(self, s):
        return self.tcp_for(*self.needle_goal(PRE_INSERT))

    def centre(self, s, before: float | None = None):
        """The command moved by the tip's remaining error from its goal on the axis, ``before`` the ring's mid-plane
        (default ``PRE_INSERT``; table frame, at most 3 cm), and turned about the TCP by the rotation that takes the
        needle's measured axis onto the hole's (yaw and pitch)."""
        p_cmd, R_cmd = s.command
        c, a = self.task.ring_frame()
        tip, root = self.task.needle_points(s)
        goal = c - a * (PRE_INSERT if before is None else before)
        e = goal - tip
        e = e * min(1.0, 0.03 / max(float(np.linalg.norm(e)), 1e-9))
        u = (tip - root) / np.linalg.norm(tip - root)
        axis = np.cross(u, a)
        angle = float(np.arctan2(np.linalg.norm(axis), u @ a))
        fix = axis_angle_to_matrix(axis / max(float(np.linalg.norm(axis)), 1e-12) * angle)
        R = self.tab.R @ fix @ self.tab.R.T @ R_cmd[0]
        return (p_cmd[0] + self.tab.R @ e)[None], R[None]

    def insert_to(self, before: float):
        """A target of one part of the insertion: the tip to ``before`` the mid-plane, re-aimed (:meth:`centre`)."""
        return lambda s: self.centre(s, before)
