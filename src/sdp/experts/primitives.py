"""Motion primitives shared by the experts: top-down grasps, lifts along the table normal, holds."""

from __future__ import annotations

import numpy as np

from sdp.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle, planar_yaw, rot_x

from .base import Phase, down_rotation, pick_yaw, speed_steps

__all__ = ["pick_phases", "lift_phase", "with_arm", "grip_for", "hold_phase", "in_hand_offset", "tcp_for_object",
           "wait_phases", "path_margin", "turn_poses"]


def pick_phases(sim, rng, body: int, half_height: float, symmetry: int, yaw_offset: float = 0.0, arm: int = 0,
                speed: float | None = None, along: float = 0.0, other_grip: float = -1.0,
                align_height: float | None = None, pitch: float = 0.0) -> list[Phase]:
    """Phases of a top-down grasp of ``body`` (resting on the table): pre-grasp above it, descend, close.

    The grasp yaw is one of the ``symmetry`` equivalent closing directions of the object (``yaw_offset`` from its x
    axis), the one closest to the current gripper rotation or sometimes the next; the pre-grasp height (7-13 cm), a
    small lateral offset of the pre-grasp and the speed vary between demonstrations. ``along`` moves the grasp point
    along the object's planar x axis (metres). With several arms, the other arms hold their poses with gripper command
    ``other_grip``. ``align_height`` (metres above the grasp point) adds an ``align`` phase after the pre-grasp, which
    takes out the pre-grasp's lateral offset there, so that the descent is straight along the normal (a lagging arm
    on a slanted descent lands short of the grasp point): ``[pregrasp, align, descend, close]``. ``pitch`` (radians)
    tilts the approach about the closing axis (``0``: along the table normal).
    """
    speed = rng.uniform(0.8, 1.25) if speed is None else speed
    tab = sim.table
    pre_h = rng.uniform(0.07, 0.13)
    pre_off = np.append(rng.uniform(-0.015, 0.015, size=2), 0.0)
    grasp_dz = rng.uniform(-0.006, 0.002)
    choice = {}

    def grasp_pose(height: float, offset=(0.0, 0.0, 0.0)):
        def target(s):
            p_obj = tab.to_table(s.data.xpos[body])
            R_obj = tab.R.T @ s.data.xmat[body].reshape(3, 3)
            obj_yaw = planar_yaw(R_obj)
            if "yaw" not in choice:
                _, R_cur = s.command
                choice["yaw"] = pick_yaw(rng, tab.R, R_cur[arm], obj_yaw + yaw_offset, symmetry)
            shift = along * np.array([np.cos(obj_yaw), np.sin(obj_yaw), 0.0])
            p = tab.to_world(np.array([p_obj[0], p_obj[1], half_height + height]) + np.asarray(offset) + shift)
            return with_arm(s, arm, p, down_rotation(tab.R, choice["yaw"]) @ rot_x(pitch))
        return target

    open_ = grip_for(sim, arm, -1.0, other_grip)
    align = ([] if align_height is None
             else [Phase("align", grasp_pose(grasp_dz + align_height), speed_steps(rng, 0.6, speed), open_)])
    return [
        Phase("pregrasp", grasp_pose(pre_h, pre_off), speed_steps(rng, 1.6, speed), open_),
        *align,
        Phase("descend", grasp_pose(grasp_dz), speed_steps(rng, 1.0, speed), open_),
        Phase("close", grasp_pose(grasp_dz), speed_steps(rng, 0.4, 1.0), grip_for(sim, arm, 1.0, other_grip)),
    ]


def with_arm(sim, arm: int, pos, rot):
    """All arms' targets: ``arm`` goes to ``pos (3,)``, ``rot (3, 3)``, the others keep their current commands."""
    p, R = sim.command
    p[arm], R[arm] = pos, rot
    return p, R


def grip_for(sim, arm: int, g: float, other: float = -1.0) -> list[float]:
    """Gripper commands (A,): ``g`` for ``arm``, ``other`` for the other arms."""
    cmd = [other] * sim.n_arms
    cmd[arm] = g
    return cmd


def lift_phase(sim, rng, height: float, arm: int = 0, seconds: float = 1.3, other_grip: float = -1.0) -> Phase:
    """Move the TCP ``height`` metres up along the table normal, gripper closed."""
    tab = sim.table

    def target(s):
        p, R = s.command
        return with_arm(s, arm, p[arm] + height * tab.normal, R[arm])

    return Phase("lift", target, speed_steps(rng, seconds, rng.uniform(0.8, 1.2)), grip_for(sim, arm, 1.0, other_grip))


def hold_phase(rng, seconds: float, grip, name: str = "hold") -> Phase:
    """Stay at the current command for ``seconds`` with gripper commands ``grip (A,)``."""
    return Phase(name, lambda s: s.command, speed_steps(rng, seconds, 1.0), list(grip))


def in_hand_offset(sim, body: int, arm: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Pose of ``body`` in the commanded TCP frame of ``arm``: offset (3,) and rotation (3, 3)."""
    p, R = sim.command
    return R[arm].T @ (sim.data.xpos[body] - p[arm]), R[arm].T @ sim.data.xmat[body].reshape(3, 3)


def tcp_for_object(obj_pos: np.ndarray, tcp_rot: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """TCP position that puts an object held at ``offset`` (TCP frame) at ``obj_pos`` with the TCP at ``tcp_rot``."""
    return obj_pos - tcp_rot @ offset


def wait_phases(sim, grip, tol: float = 0.004, seconds: float = 1.5, body: int | None = None,
                speed: float = 0.01, arm: int = 0) -> list[Phase]:
    """Holds of one step each, skipped from the first one that finds the TCP within ``tol`` metres of its command (and,
    with ``body``, that body moving slower than ``speed`` m/s between two control steps): the expert waits (at most
    ``seconds``) for the arm, whose OSC controller lags its target by centimetres near the edges of its reach and
    swings past it at the end of a long carry, before it closes or lowers."""
    last = {}

    def arrived(s):
        near = float(np.linalg.norm(s.ee_pose(arm)[0] - s.command[0][arm])) < tol
        if body is None:
            return near
        p, p0 = s.data.xpos[body].copy(), last.get("p")
        last["p"] = p
        return near and p0 is not None and float(np.linalg.norm(p - p0)) * 20 < speed

    return [Phase("wait", lambda s: s.command, 1, list(grip), skip=arrived) for _ in range(int(round(seconds * 20)))]


def path_margin(sim, poses, arm: int = 0) -> float:
    """The smallest distance (radians) of the arm's joints to their limits along ``poses`` (a sequence of TCP
    ``(position (3,), rotation (3, 3))``, world frame), each pose solved by damped least squares from the solution of
    the one before, starting at the arm's current joints, as the arm would move through them; ``-inf`` when one is
    not reached. The experts choose among equivalent grasps by it: on a steep table one of them drives the wrist into
    its limits."""
    ref = sim.arms[arm]
    q, margin = sim.data.qpos[ref.joint_qadr].copy(), np.inf
    for p, R in poses:
        try:
            q = sim.solve_joints(arm, p, R, q0=q)
        except RuntimeError:
            return -np.inf
        margin = min(margin, float(np.min([q - ref.joint_range[:, 0], ref.joint_range[:, 1] - q])))
    return margin


def turn_poses(p, R_from, R_to, parts: int = 4) -> list:
    """TCP poses at ``p`` along the geodesic from rotation ``R_from`` to ``R_to`` (``parts + 1`` of them, both ends
    included): a turn in place as :class:`~sdp.experts.base.PhaseExpert` makes it."""
    w = matrix_to_axis_angle(R_from.T @ R_to)
    return [(p, R_from @ axis_angle_to_matrix(w * k / parts)) for k in range(parts + 1)]
