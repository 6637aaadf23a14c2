"""The scripted expert of ``bi-handover`` (:class:`~sdp.envs.tasks.handover.HandoverTask`): arm 0 picks the bar and
carries it to the handover point, arm 1 grasps its other half, arm 0 lets go and retreats, arm 1 carries it on.

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

import numpy as np

from sdp.envs.gripper import UPRIGHT
from sdp.envs.tasks.handover import BAR, GRASP_ALONG, HANDOVER
from sdp.experts.base import Phase, PhaseExpert, pick_yaw, speed_steps
from sdp.experts.primitives import hold_phase, in_hand_offset, lift_phase, pick_phases, tcp_for_object, with_arm
from sdp.geometry.rotations import planar_yaw, rot_z


def expert(task, sim, rng) -> PhaseExpert:
    tab = sim.table
    speed = rng.uniform(0.8, 1.2)
    # arm 0 grasps the half of the bar that is farther from arm 1 (lower world y)
    yaw = planar_yaw(tab.R.T @ sim.data.xmat[task.bar].reshape(3, 3))
    axis_w = tab.R @ np.array([np.cos(yaw), np.sin(yaw), 0.0])
    along0 = -GRASP_ALONG if axis_w[1] > 0 else GRASP_ALONG
    handover = HANDOVER + np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.01, 0.01), rng.uniform(-0.02, 0.02)])
    held = {}

    def to_handover(s):
        off, _ = in_hand_offset(s, task.bar, arm=0)
        _, R = s.command
        # turn gripper 0 upright in the world with the bar along world y (the bar lies along the gripper's y axis)
        R0 = min((rot_z(a) @ UPRIGHT for a in (0.0, np.pi)), key=lambda Rc: np.linalg.norm(Rc - R[0]))
        return with_arm(s, 0, tcp_for_object(handover, R0, off), R0)

    def grasp1(height: float):
        def target(s):
            p_bar, R_bar = s.data.xpos[task.bar], s.data.xmat[task.bar].reshape(3, 3)
            ax = R_bar[:, 0] if R_bar[1, 0] > 0 else -R_bar[:, 0]  # bar axis pointing to +y
            if "R1" not in held:
                _, R = s.command
                held["R1"] = rot_z(pick_yaw(rng, np.eye(3), R[1], np.arctan2(ax[1], ax[0]) + np.pi / 2, 2,
                                            explore=0.0)) @ UPRIGHT
            p = p_bar + GRASP_ALONG * ax + np.array([0.0, 0.0, height])
            return with_arm(s, 1, p, held["R1"])
        return target

    def retreat0(s):
        p, R = s.command
        return with_arm(s, 0, p[0] + np.array([0.0, -0.1, 0.08]), R[0])

    def carry1(s):
        p, R = s.command
        goal = p[1] + np.array([rng.uniform(-0.03, 0.03), rng.uniform(0.16, 0.2), rng.uniform(-0.04, 0.0)])
        return with_arm(s, 1, goal, R[1])

    pre1 = rng.uniform(0.07, 0.11)
    dz1 = rng.uniform(-0.004, 0.002)
    return PhaseExpert(sim, [
        *pick_phases(sim, rng, task.bar, BAR[2], symmetry=2, yaw_offset=np.pi / 2, arm=0, speed=speed,
                     along=along0),
        lift_phase(sim, rng, rng.uniform(0.06, 0.09), arm=0, seconds=0.9),
        Phase("to_handover", to_handover, speed_steps(rng, 1.8, speed), [1.0, -1.0]),
        Phase("pregrasp1", grasp1(pre1), speed_steps(rng, 1.8, speed), [1.0, -1.0]),
        Phase("descend1", grasp1(dz1), speed_steps(rng, 0.9, speed), [1.0, -1.0]),
        hold_phase(rng, 0.4, [1.0, 1.0], "close1"),
        hold_phase(rng, 0.4, [-1.0, 1.0], "release0"),
        Phase("retreat0", retreat0, speed_steps(rng, 0.9, speed), [-1.0, 1.0]),
        Phase("carry1", carry1, speed_steps(rng, 1.6, speed), [-1.0, 1.0]),
        hold_phase(rng, 0.8, [-1.0, 1.0]),
    ])
