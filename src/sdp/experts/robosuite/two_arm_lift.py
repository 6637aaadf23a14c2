"""The scripted expert of ``rs-two-arm-lift`` (:class:`~sdp.envs.robosuite.two_arm_lift.RsTwoArmLiftTask`): both arms
grasp the pot's handle bars at once and lift it together.

``expert(task, sim, rng)`` plans it in the table frame for the current episode (:func:`sdp.experts.make_expert`).
"""

from __future__ import annotations

import numpy as np

from sdp.experts.base import Phase, PhaseExpert, down_rotation, speed_steps
from sdp.experts.primitives import hold_phase
from sdp.experts.robosuite import SETTLE_BEFORE_CLOSE
from sdp.geometry.rotations import planar_yaw


def _grasp_rotation(sim, arm: int, p: np.ndarray, yaw: float) -> np.ndarray:
    """The top-down TCP rotation closing along ``yaw`` or ``yaw + pi`` (table frame) at ``p`` whose joint solution
    (from the arm's current joints) has the larger margin to the joint limits."""
    a = sim.arms[arm]
    best, best_margin = None, -np.inf
    for y in (yaw, yaw + np.pi):
        R = down_rotation(sim.table.R, y)
        try:
            q = sim.solve_joints(arm, p, R, q0=sim.data.qpos[a.joint_qadr].copy())
        except RuntimeError:
            continue
        margin = float(np.min(np.minimum(q - a.joint_range[:, 0], a.joint_range[:, 1] - q)))
        if margin > best_margin:
            best, best_margin = R, margin
    return down_rotation(sim.table.R, yaw) if best is None else best


def expert(task, sim, rng) -> PhaseExpert:
    """Both arms at once: turn in place to the grasp rotation (closing across the bar, pointing into the table);
    move above the handle bar (7-11 cm along the table normal); descend until the TCP is at the bar's height;
    settle; close; lift both 13-16 cm along the normal together; hold. Of the bar's two closing directions each
    arm takes the one whose joint solution keeps farther from the joint limits. The plan is made from the pot's
    pose when the expert is made (after the reset)."""
    tab = sim.table
    speed = rng.uniform(0.8, 1.25)
    pre_h = rng.uniform(0.07, 0.11)
    pre_off = [np.append(rng.uniform(-0.01, 0.01, size=2), 0.0) for _ in range(2)]
    along = rng.uniform(-0.005, 0.005, size=2)  # grasp point along each bar (the fingers fit +-2.5 cm)
    grasp_dz = rng.uniform(-0.008, 0.0)
    lift = rng.uniform(0.13, 0.16)
    yaw = planar_yaw(tab.R.T @ sim.data.xmat[task.pot].reshape(3, 3))
    bars, rots = [], []
    for i in range(2):
        c = tab.to_table(sim.data.geom_xpos[task.bars[i]])
        bar_dir = tab.R.T @ sim.data.geom_xmat[task.bars[i]].reshape(3, 3)[:, 0]
        bars.append(c + along[i] * np.append(bar_dir[:2], 0.0))
        rots.append(_grasp_rotation(sim, i, tab.to_world(bars[i] + [0.0, 0.0, pre_h]), yaw + np.pi / 2))
    rots = np.stack(rots)

    def grasp_poses(height: float, offsets=((0.0, 0.0, 0.0),) * 2):
        p = np.stack([tab.to_world(bars[i] + [0.0, 0.0, height] + offsets[i]) for i in range(2)])
        return lambda s: (p, rots)

    def up(s):
        p, R = s.command
        return p + lift * tab.normal, R

    return PhaseExpert(sim, [
        Phase("turn", lambda s: (s.command[0], rots), speed_steps(rng, 0.8, speed), [-1.0, -1.0]),
        Phase("pregrasp", grasp_poses(pre_h, pre_off), speed_steps(rng, 1.6, speed), [-1.0, -1.0]),
        Phase("descend", grasp_poses(grasp_dz), speed_steps(rng, 1.2, speed), [-1.0, -1.0]),
        hold_phase(rng, SETTLE_BEFORE_CLOSE, [-1.0, -1.0], "settle"),
        Phase("close", grasp_poses(grasp_dz), speed_steps(rng, 0.5, 1.0), [1.0, 1.0]),
        Phase("lift", up, speed_steps(rng, 1.8, speed), [1.0, 1.0]),
        hold_phase(rng, 1.0, [1.0, 1.0]),
    ])
