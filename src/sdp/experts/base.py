"""Scripted experts as sequences of phases: smooth (minimum-jerk) motions between TCP targets planned in the table
frame.

A :class:`Phase` names a target pose for every arm and a gripper command; its target is a callable evaluated when the
phase starts, from the state of the simulation at that moment (closed-loop re-planning: a place pose can use how the
object actually sits in the hand). Within a phase the command moves from the previous target to the new one along a
minimum-jerk profile in position and along the geodesic in rotation. After the last phase the expert holds its pose.

Actions are the environment's: ``(A, 13)`` = ``[p (3), R[:, 0], R[:, 1], R[:, 2], g]`` per arm, world frame, metres.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from sdp.envs.gripper import UPRIGHT
from sdp.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle, rot_z

__all__ = ["Phase", "PhaseExpert", "stretch", "min_jerk", "pack_action", "down_rotation", "pick_yaw", "rotation_angle",
           "speed_steps"]

Targets = tuple[np.ndarray, np.ndarray]  # positions (A, 3), rotations (A, 3, 3)


def min_jerk(s: float) -> float:
    """Minimum-jerk time scaling ``10 s^3 - 15 s^4 + 6 s^5`` of ``s`` in [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def pack_action(pos: np.ndarray, rot: np.ndarray, grip: np.ndarray) -> np.ndarray:
    """``pos (A, 3)``, ``rot (A, 3, 3)``, ``grip (A,)`` -> the env action ``(A, 13)``
    ``[p, R[:,0], R[:,1], R[:,2], g]``."""
    A = pos.shape[0]
    cols = np.swapaxes(rot, -1, -2).reshape(A, 9)  # rows of R^T are the columns of R
    return np.concatenate([pos, cols, np.asarray(grip, dtype=np.float64).reshape(A, 1)], axis=1)


def rotation_angle(R1: np.ndarray, R2: np.ndarray) -> float:
    """Geodesic angle (radians) between two rotations."""
    c = (np.trace(R1.T @ R2) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def down_rotation(table_R: np.ndarray, yaw: float) -> np.ndarray:
    """Gripper rotation pointing into the table (approach axis ``-n``) with the closing axis at ``yaw`` in the table
    plane."""
    return table_R @ rot_z(yaw) @ UPRIGHT


def pick_yaw(rng: np.random.Generator, table_R: np.ndarray, current: np.ndarray, base_yaw: float, symmetry: int,
             explore: float = 0.3, max_angle: float = np.deg2rad(110.0)) -> float:
    """Choose a grasp yaw among ``base_yaw + k 2 pi / symmetry``: the closest to ``current`` (3, 3), sometimes the next
    one.

    With probability ``explore`` the second-closest option is taken when it is within ``max_angle`` of ``current``
    (variety between demonstrations: the gripper approaches from another side).
    """
    yaws = base_yaw + 2 * np.pi * np.arange(symmetry) / symmetry
    angles = np.array([rotation_angle(current, down_rotation(table_R, y)) for y in yaws])
    order = np.argsort(angles)
    k = order[0]
    if symmetry > 1 and rng.random() < explore and angles[order[1]] < max_angle:
        k = order[1]
    return float(yaws[k])


def speed_steps(rng: np.random.Generator, seconds: float, speed: float, hz: int = 20) -> int:
    """Control steps for a motion of nominal duration ``seconds`` at speed factor ``speed``, with +-10 % jitter."""
    return max(1, int(round(seconds * hz / speed * rng.uniform(0.9, 1.1))))


@dataclass
class Phase:
    """One motion: ``target(sim) -> (pos (A, 3), rot (A, 3, 3))`` reached in ``steps`` control steps with gripper
    ``grip (A,)``."""

    name: str
    target: Callable[[object], Targets]
    steps: int
    grip: Sequence[float]
    path: Callable[[object, Targets], Callable[[float], Targets]] | None = None
    """Optional curved motion: ``path(sim, start)`` returns ``f(s) -> targets`` for ``s`` in [0, 1] (``f(0)`` =
    start)."""
    linear: bool = False
    """Constant speed instead of the minimum-jerk profile (for chained segments of one continuous motion)."""
    skip: Callable[[object], bool] | None = None
    """Optional ``skip(sim) -> bool``, asked when the phase would start: true skips the phase (no steps)."""


class PhaseExpert:
    """Runs phases one after the other; :meth:`act` returns one ``(A, 13)`` action per control step."""

    def __init__(self, sim, phases: Sequence[Phase]):
        if not phases:
            raise ValueError("an expert needs at least one phase")
        self.sim = sim
        self.phases = list(phases)
        self._k = 0  # phase index
        self._t = 0  # step within the phase
        self._start: Targets = sim.command
        self._goal: Targets | None = None
        self._curve = None
        self._grip = np.asarray(phases[0].grip, dtype=np.float64)

    @property
    def done(self) -> bool:
        """All phases have been executed."""
        return self._k >= len(self.phases)

    @property
    def phase(self) -> str:
        return self.phases[self._k].name if not self.done else "done"

    def act(self) -> np.ndarray:
        """The next action ``(A, 13)``."""
        if self._goal is None:
            while not self.done and self.phases[self._k].skip is not None and self.phases[self._k].skip(self.sim):
                self._k += 1
        if self.done:
            return pack_action(*self._start, self._grip)
        ph = self.phases[self._k]
        if self._goal is None:
            if ph.path is not None:
                self._curve = ph.path(self.sim, self._start)
                pos, rot = self._curve(1.0)
            else:
                self._curve = None
                pos, rot = ph.target(self.sim)
            self._goal = (np.asarray(pos, dtype=np.float64), np.asarray(rot, dtype=np.float64))
            self._grip = np.asarray(ph.grip, dtype=np.float64)
            R0 = self._start[1]  # rotation vectors from the start to the goal, per arm, in the start frame
            self._log = [matrix_to_axis_angle(R0[i].T @ self._goal[1][i]) for i in range(len(R0))]
        self._t += 1
        s = self._t / ph.steps if ph.linear else min_jerk(self._t / ph.steps)
        p0, R0 = self._start
        p1, R1 = self._goal
        if self._curve is not None:
            pos, rot = self._curve(s)
        else:
            pos = p0 + s * (p1 - p0)
            rot = R0 @ axis_angle_to_matrix(s * np.stack(self._log))  # (A, 3, 3)
        if self._t >= ph.steps:
            self._start, self._goal = (p1, R1), None
            self._k, self._t = self._k + 1, 0
        return pack_action(pos, rot, self._grip)


def stretch(expert: PhaseExpert, factor: float) -> PhaseExpert:
    """``expert`` with every phase taking ``factor`` times its control steps (at least one): the same motions and
    grips, slower (``factor`` > 1) or faster; call it before the first :meth:`PhaseExpert.act`."""
    if not isinstance(expert, PhaseExpert):
        raise TypeError(f"only a PhaseExpert's phases can be stretched, got {type(expert).__name__}")
    if not factor > 0:
        raise ValueError(f"factor must be > 0, got {factor}")
    for ph in expert.phases:
        ph.steps = max(1, int(round(ph.steps * factor)))
    return expert
