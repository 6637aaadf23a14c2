"""What a task is: its bodies (MJCF), how it places them on the table per episode, its success check (its scripted
expert is in :mod:`sdp.experts`, which reads the task).

A task never touches the camera or the gym API: :class:`~sdp.envs.env.TiltedTableEnv` builds the scene from
:meth:`Task.xml`, draws the table tilt, calls :meth:`Task.place`, lets the objects settle, and asks :meth:`Task.success`
after every control step. Objects are placed in the *table frame* (origin at the centre of the top, ``z`` = normal).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from sdp.geometry.rotations import rot_z

__all__ = ["Task", "TaskXML", "sample_in_rect", "SINGLE_ARM_HOME", "TWO_ARM_HOMES"]

SINGLE_ARM_HOME = ((-0.12, 0.0, 0.32),)  # world frame, metres: above the near side of the table
TWO_ARM_HOMES = ((0.0, -0.24, 0.32), (0.0, 0.24, 0.32))  # arm 0 at -y, arm 1 at +y


class TaskXML(dict):
    """MJCF fragments of a task: keys ``assets``, ``table_children``, ``objects``, ``extra`` (all optional strings)."""


def sample_in_rect(rng: np.random.Generator, half: tuple[float, float], center=(0.0, 0.0)) -> np.ndarray:
    """A uniform point ``(x, y)`` of the rectangle ``center +- half`` (table frame, metres)."""
    return np.asarray(center, dtype=np.float64) + rng.uniform(-1.0, 1.0, size=2) * np.asarray(half)


class Task:
    """Base class of the tilted-table tasks.

    Class attributes:
        name: the task name used by ``make_env`` and the CLI (``"lift"``, ``"bi-lift"``, ...).
        n_arms: number of grippers ``A``.
        max_episode_steps: the step limit (control steps at 20 Hz).
        summary: one line, what the robot has to do.
        success_text: one line, the exact success check.
    """

    name: ClassVar[str] = ""
    n_arms: ClassVar[int] = 1
    max_episode_steps: ClassVar[int] = 300
    summary: ClassVar[str] = ""
    success_text: ClassVar[str] = ""

    def homes(self) -> tuple[tuple[float, float, float], ...]:
        """Home TCP positions (world frame, metres), one per arm; grippers start there, upright."""
        return SINGLE_ARM_HOME if self.n_arms == 1 else TWO_ARM_HOMES

    def workspace(self, arm: int) -> tuple[np.ndarray, np.ndarray]:
        """Box ``(lo, hi)`` (world frame, metres) the TCP of ``arm`` is kept in (the arm's reach)."""
        return np.array([-0.45, -0.45, -0.25]), np.array([0.45, 0.45, 0.6])

    def xml(self) -> TaskXML:
        """The task's MJCF fragments."""
        raise NotImplementedError

    def bind(self, sim) -> None:
        """Look up the ids the task needs once the model is compiled."""

    def place(self, sim, rng: np.random.Generator) -> dict:
        """Put the task's bodies at random poses on the table (``sim.table`` is already set); return episode facts
        (JSON-able)."""
        raise NotImplementedError

    def success(self, sim) -> bool:
        """The task's success check on the current state."""
        raise NotImplementedError

    def metrics(self, sim) -> dict:
        """Task quantities reported in ``info`` every step (floats), for logs and debugging."""
        return {}

    def supported(self, sim) -> bool:
        """Whether the task's objects touch something (not in free flight): the success rule's second condition
        (:mod:`sdp.envs.success`). Default: always (tasks whose check already needs a contact)."""
        return True

    def phases(self, sim) -> dict[str, bool]:
        """Named stages of the task reached at this step (``{"grasped": ..., "lifted": ...}``), for failure analysis:
        every episode record lists the ones seen."""
        return {}

    # ---- helpers shared by tasks -------------------------------------------------------------------------------------
    @staticmethod
    def place_free(sim, joint: str, xy, yaw: float, height: float) -> None:
        """Put a free body at table-frame ``(x, y)``, yaw ``yaw`` (radians, about the normal), centre ``height`` above
        the top."""
        tab = sim.table
        pos = tab.to_world([xy[0], xy[1], height])
        sim.set_free_pose(joint, pos, tab.rot_to_world(rot_z(yaw)))

    @staticmethod
    def height_above_table(sim, point) -> float:
        """Signed distance (metres) of a world point above the table-top plane."""
        return float(sim.table.to_table(point)[2])
