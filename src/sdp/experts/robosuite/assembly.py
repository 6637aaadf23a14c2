"""The scripted expert of ``rs-three-piece-assembly`` (:class:`~sdp.envs.robosuite.assembly.RsThreePieceAssemblyTask`):
piece 1 into the base, then piece 2 onto piece 1, each turned to its yaw and re-centred before it is let go
(:class:`_Placing`).

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

import numpy as np

from sdp.envs.robosuite import scenes
from sdp.envs.robosuite.assembly import RsThreePieceAssemblyTask, wrap_angle
from sdp.experts.base import Phase, PhaseExpert, speed_steps
from sdp.experts.primitives import hold_phase, in_hand_offset, pick_phases, wait_phases
from sdp.experts.robosuite import SETTLE_BEFORE_CLOSE
from sdp.geometry.rotations import planar_yaw, rot_z

CARRY_SECONDS = 2.4  # nominal duration of a carry


# ---- expert ------------------------------------------------------------------------------------------------------
def expert(task, sim, rng) -> PhaseExpert:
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
    travel = tall + rng.uniform(0.02, 0.03) if _in_the_way(task, sim) else low + 0.02
    first = _Placing(task, sim.table, 0, travel=travel, hover=low, release=0.004)
    hover = z.slab_height + z.ridge_height + rng.uniform(0.02, 0.03)
    second = _Placing(task, sim.table, 1, travel=hover, hover=hover, release=z.slab_height + 0.004)
    phases = []
    for k, moves, grasp_h, sym, yaw_off in ((0, first, z.slab_height + z.ridge_height - 0.017, 2, np.pi / 2),
                                            (1, second, z.slot_height + z.top_height + z.knob_half, 4, 0.0)):
        pregrasp, align, descend, close = pick_phases(sim, rng, task.pieces[k], grasp_h, symmetry=sym,
                                                      yaw_offset=yaw_off, speed=speed, align_height=0.03)
        body = task.pieces[k]
        phases += [
            pregrasp, *wait_phases(sim, [-1.0], tol=0.006), align, *wait_phases(sim, [-1.0]), descend,
            hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0], "settle"), *wait_phases(sim, [-1.0]), close,
            Phase(f"lift{k + 1}", moves.lift, speed_steps(rng, 1.2, speed), [1.0]),
            Phase(f"turn{k + 1}", moves.turn, speed_steps(rng, 1.4, speed), [1.0]),
            *wait_phases(sim, [1.0], tol=0.01),
            Phase(f"carry{k + 1}", moves.carry, speed_steps(rng, CARRY_SECONDS, speed), [1.0]),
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


def _in_the_way(task, sim) -> bool:
    """Whether piece 2 stands near the straight carry of piece 1 to the hole (its footprint within 2 cm of piece
    1's swept one): then piece 1 is carried over it, else low (lifted 16 cm beside the robot's base, the arm
    folds into its joint limits)."""
    z = scenes.ASSEMBLY
    p1, p2 = task.pose(sim, task.pieces[0])[0][:2], task.pose(sim, task.pieces[1])[0][:2]
    s = float(np.clip(((p2 - p1) @ (-p1)) / max(float(p1 @ p1), 1e-12), 0.0, 1.0))
    nearest = p1 * (1.0 - s)  # the point of the path from piece 1 to the hole's centre nearest piece 2
    return float(np.linalg.norm(p2 - nearest)) < (z.block_half + z.slab_half) * np.sqrt(2) + 0.02


class _Placing:
    """The targets of one placement of :func:`expert` (each maps the sim to ``(positions (1,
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
        return psi + wrap_angle(g - psi, period)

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
        dyaw = wrap_angle(self.yaw - planar_yaw(R))
        R_new = self.tab.R @ rot_z(dyaw) @ self.tab.R.T @ R_cmd[0]
        return (p_cmd[0] + self.tab.R @ e)[None], R_new[None]

    def lower(self, s):
        p, R = s.command
        return (p[0] + (self.release - self.hover) * self.tab.normal)[None], R[0][None]

    def retreat(self, s):
        p, R = s.command
        return (p[0] + 0.08 * self.tab.normal)[None], R[0][None]
