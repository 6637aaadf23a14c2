"""The embedded SE(3) benchmark: tilted-table MuJoCo tasks with scripted experts and point-cloud observations.

- :data:`TASKS`: task names (``lift``, ``stack``, ``push``, ``lever``, ``bi-lift``, ``bi-handover``).
- :func:`make_env` ``(task, tilt_deg=0, n_points=1024, ...)`` -> :class:`~sdp.envs.env.TiltedTableEnv` (a
  ``gymnasium.Env``); the same envs are registered as ``SDP/<Name>-v0`` (:data:`~sdp.envs.registration.GYM_IDS`).
- :mod:`sdp.envs.runner`: the evaluation runner; :mod:`sdp.envs.collect`: demonstration collection.

Observation and action layout: docs/interfaces.md; tasks, success checks and timings: docs/benchmark.md.
MuJoCo is imported only when an environment is made.
"""

from __future__ import annotations

from .registration import GYM_IDS, register_envs
from .tasks import TASK_CLASSES

__all__ = ["TASKS", "GYM_IDS", "make_env", "task_info", "TiltedTableEnv"]

TASKS: tuple[str, ...] = tuple(TASK_CLASSES)

register_envs()


def make_env(task: str, tilt_deg: float = 0.0, n_points: int = 1024, **kwargs):
    """A tilted-table environment: ``task`` from :data:`TASKS`, tilt level ``tilt_deg`` (degrees), ``n_points`` per
    cloud.

    Other keyword arguments go to :class:`~sdp.envs.env.TiltedTableEnv` (``point_cloud``, ``cameras``, ``image_size``,
    ``render_mode``, ``terminate_on_success``). Close it with ``env.close()``.
    """
    from .env import TiltedTableEnv

    return TiltedTableEnv(task, tilt_deg=tilt_deg, n_points=n_points, **kwargs)


def task_info(task: str) -> dict:
    """Name, arms, step limit, summary and success check of a task (no MuJoCo needed)."""
    if task not in TASK_CLASSES:
        raise ValueError(f"unknown task {task!r}; known tasks: {', '.join(TASKS)}")
    cls = TASK_CLASSES[task]
    return {"name": cls.name, "n_arms": cls.n_arms, "max_episode_steps": cls.max_episode_steps, "summary": cls.summary,
            "success": cls.success_text, "gym_id": GYM_IDS[task]}


def __getattr__(name: str):
    if name == "TiltedTableEnv":  # imports MuJoCo: only on first use
        from .env import TiltedTableEnv

        return TiltedTableEnv
    raise AttributeError(f"module 'sdp.envs' has no attribute {name!r}")
