"""The scripted expert of ``rs-coffee`` (:class:`~sdp.envs.robosuite.coffee.RsCoffeeTask`): insert the pod into the
holder, then close the lid from behind (:class:`_CoffeeMoves`).

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

import numpy as np

from sdp.envs.gripper import TIP_OFFSET
from sdp.envs.robosuite import scenes
from sdp.envs.robosuite.coffee import RsCoffeeTask
from sdp.experts.base import Phase, PhaseExpert, down_rotation, speed_steps
from sdp.experts.primitives import hold_phase, in_hand_offset, pick_phases, wait_phases
from sdp.experts.robosuite import SETTLE_BEFORE_CLOSE
from sdp.geometry.rotations import planar_yaw

GRASP_BELOW_TOP = 0.012  # metres from the pod's top down to the TCP at the grasp
CARRY_CLEAR = 0.03  # metres of the pod's bottom above the holder's rim during the carry
RELEASE_IN = 0.018  # metres of the pod in the holder when the fingers let go
CARRY_SECONDS = 2.4  # nominal duration of the carry


# ---- expert ------------------------------------------------------------------------------------------------------
def expert(task, sim, rng) -> PhaseExpert:
    """Grasp the pod near its top from above, closing along the hinge's axis (the hand is thin across it, so it
    passes in front of the open lid), lift it clear of the holder, carry it over the holder, wait until it is
    still, re-centre it from its measured pose (twice), lower it ``RELEASE_IN`` into the holder and let it drop in;
    then, the fingers closed, go up, back over the open lid, down behind it, push it forward past upright and
    press it shut from above, and hold."""
    c = scenes.COFFEE
    speed = rng.uniform(0.8, 1.25)
    m = _CoffeeMoves(task, sim.table, rng)
    pod_yaw = planar_yaw(sim.table.R.T @ sim.data.xmat[task.pod].reshape(3, 3))
    pregrasp, align, descend, close = pick_phases(sim, rng, task.pod, c.pod_height - GRASP_BELOW_TOP,
                                                  symmetry=2, yaw_offset=task.MACHINE_YAW - pod_yaw,
                                                  speed=speed, align_height=0.03)
    return PhaseExpert(sim, [
        pregrasp, *wait_phases(sim, [-1.0], tol=0.006), align, *wait_phases(sim, [-1.0]), descend,
        hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0], "settle"), *wait_phases(sim, [-1.0]), close,
        Phase("lift", m.lift, speed_steps(rng, 1.0, speed), [1.0]),
        Phase("carry", m.carry, speed_steps(rng, CARRY_SECONDS, speed), [1.0]),
        *wait_phases(sim, [1.0], body=task.pod),
        Phase("centre", m.centre, speed_steps(rng, 0.4, 1.0), [1.0]), *wait_phases(sim, [1.0], body=task.pod),
        Phase("centre2", m.centre, speed_steps(rng, 0.3, 1.0), [1.0]), *wait_phases(sim, [1.0], body=task.pod),
        Phase("insert", m.insert, speed_steps(rng, 0.8, speed), [1.0], linear=True),
        *wait_phases(sim, [1.0], seconds=0.3),
        hold_phase(rng, 0.4, [-1.0], "release"),
        Phase("retreat", m.retreat, speed_steps(rng, 0.6, speed), [-1.0]),
        Phase("over", m.over_lid, speed_steps(rng, 1.0, speed), [1.0]),
        Phase("back", m.back_over_lid, speed_steps(rng, 0.8, speed), [1.0], linear=True),
        *wait_phases(sim, [1.0], tol=0.01),
        Phase("behind", m.behind_lid, speed_steps(rng, 0.6, speed), [1.0], linear=True),
        *wait_phases(sim, [1.0], tol=0.006),
        Phase("push", m.push, speed_steps(rng, 1.4, speed), [1.0], linear=True),
        Phase("press", m.press, speed_steps(rng, 1.0, speed), [1.0], linear=True),
        hold_phase(rng, 0.6, [1.0], "hold"),
        Phase("up", m.up, speed_steps(rng, 0.6, speed), [1.0]),
    ])


class _CoffeeMoves:
    """The targets of :func:`expert` after the grasp (each maps the sim to ``(positions (1, 3),
    rotations (1, 3, 3))``, world frame). Heights are the machine frame's (along the table normal); the lid targets are
    fingertip points relative to the hinge, in the machine's ``(y, z)`` plane."""

    BEHIND = -0.075  # metres of the fingertips behind the hinge before the push (the open lid reaches -0.052)

    def __init__(self, task: RsCoffeeTask, tab, rng):
        self.task, self.tab = task, tab
        self.offset = None  # the pod's centre in the TCP frame, measured before the carry
        self.push_height = rng.uniform(0.04, 0.05)  # fingertips above the hinge during the push
        self.push_to = rng.uniform(0.025, 0.035)  # TCP in front of the hinge at the end of the push
        self.press_at = rng.uniform(0.035, 0.05)  # TCP in front of the hinge while pressing

    def _rotation(self) -> np.ndarray:
        """The TCP pointing into the table, closing along the hinge's axis."""
        return down_rotation(self.tab.R, self.task.MACHINE_YAW)

    def hover_centre(self) -> np.ndarray:
        """Where the pod's centre goes over the holder before the insertion (machine frame): on the holder's axis, its
        bottom ``CARRY_CLEAR`` above the rim."""
        c = scenes.COFFEE
        return c.cup_centre + np.array([0.0, 0.0, c.cup_height - c.cup_floor + CARRY_CLEAR
                                        + c.pod_height / 2])

    def pod_target(self, s):
        """The TCP that puts the pod's centre at :meth:`hover_centre`, the hand's rotation kept."""
        R_tcp = s.command[1][0]
        p = self.tab.to_world(self.task.to_table(self.hover_centre()))
        return (p - R_tcp @ self.offset)[None], R_tcp[None]

    def lift(self, s):
        c = scenes.COFFEE
        p, R = s.command
        top = c.lid_bottom + CARRY_CLEAR + c.pod_height - GRASP_BELOW_TOP
        h = self.tab.to_table(p[0])[2]
        return (p[0] + (top - h) * self.tab.normal)[None], R[0][None]

    def carry(self, s):
        self.offset, _ = in_hand_offset(s, self.task.pod)
        return self.pod_target(s)

    def centre(self, s):
        """The command moved by the pod's remaining error over the holder's axis (table frame, at most 3 cm)."""
        p_cmd, R_cmd = s.command
        p, _ = self.task.pod_in_machine(s)
        e = self.task.machine_R() @ (self.hover_centre() - p)
        e = e * min(1.0, 0.03 / max(float(np.linalg.norm(e)), 1e-9))
        return (p_cmd[0] + self.tab.R @ e)[None], R_cmd[0][None]

    def insert(self, s):
        p, R = s.command
        drop = CARRY_CLEAR + RELEASE_IN
        return (p[0] - drop * self.tab.normal)[None], R[0][None]

    def retreat(self, s):
        p, R = s.command
        return (p[0] + 0.05 * self.tab.normal)[None], R[0][None]

    def _tcp_at(self, y: float, z: float):
        """The TCP whose fingertips are at ``(y, z)`` from the hinge in the machine's plane (``x`` of the hinge)."""
        c = scenes.COFFEE
        tips = c.hinge + np.array([0.0, y, z])
        p = self.tab.to_world(self.task.to_table(tips + np.array([0.0, 0.0, TIP_OFFSET])))
        return p[None], self._rotation()[None]

    def over_lid(self, s):
        return self._tcp_at(0.04, 0.11)

    def back_over_lid(self, s):
        return self._tcp_at(self.BEHIND, 0.11)

    def behind_lid(self, s):
        return self._tcp_at(self.BEHIND, self.push_height)

    def push(self, s):
        return self._tcp_at(self.push_to, self.push_height)

    def press(self, s):
        c = scenes.COFFEE
        return self._tcp_at(self.press_at, c.lid_half[2] - 0.004)

    def up(self, s):
        p, R = s.command
        return (p[0] + 0.06 * self.tab.normal)[None], R[0][None]
