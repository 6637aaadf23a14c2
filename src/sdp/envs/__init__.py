"""The embedded SE(3) benchmark: tilted-table MuJoCo tasks with scripted experts and point-cloud observations.

- :data:`TASKS`: the task names that can run here: the embedded ones (:data:`EMBEDDED_TASKS`: ``lift``, ``stack``,
  ``push``, ``lever``, ``bi-lift``, ``bi-handover``), then the robosuite ones (``rs-lift``, :mod:`sdp.envs.robosuite`)
  when robosuite is installed; :func:`unavailable_tasks` names the others and how to install what they need.
- :func:`make_env` ``(task, tilt_deg=0, n_points=1024, ...)`` -> :class:`~sdp.envs.env.TiltedTableEnv` (a
  ``gymnasium.Env``; :class:`~sdp.envs.robosuite.env.RobosuiteTiltedEnv` for a robosuite task); the same envs are
  registered as ``SDP/<Name>-v0`` (:data:`~sdp.envs.registration.GYM_IDS`).
The rollouts of these environments (the evaluation runner, demonstration collection, scripted controls, videos) are
in :mod:`sdp.rollouts`, one floor up: this package is the world only.

Observation and action layout: docs/interfaces.md; tasks, success checks and timings: docs/benchmark.md.
MuJoCo (and robosuite) are imported only when an environment is made.
"""

from __future__ import annotations

from . import robosuite as _robosuite
from .registration import GYM_IDS, register_envs
from .specs import TaskSpec
from .tasks import TASK_CLASSES, TASK_SPECS

__all__ = ["TASKS", "EMBEDDED_TASKS", "GYM_IDS", "make_env", "task_info", "task_spec", "unavailable_tasks",
           "TiltedTableEnv"]

EMBEDDED_TASKS: tuple[str, ...] = tuple(TASK_CLASSES)
TASKS: tuple[str, ...] = EMBEDDED_TASKS + (tuple(_robosuite.ROBOSUITE_TASKS) if _robosuite.available() else ())

register_envs()


def make_env(task: str, tilt_deg: float = 0.0, n_points: int = 1024, **kwargs):
    """A tilted-table environment: ``task`` from :data:`TASKS`, tilt level ``tilt_deg`` (degrees), ``n_points`` per
    cloud.

    Other keyword arguments go to :class:`~sdp.envs.env.TiltedTableEnv` (``point_cloud``, ``cameras``, ``image_size``,
    ``render_mode``, ``terminate_on_success``). Close it with ``env.close()``.
    """
    spec = task_spec(task)
    if task in _robosuite.ROBOSUITE_TASKS:
        return _robosuite.make_robosuite_env(spec.name, tilt_deg=tilt_deg, n_points=n_points, **kwargs)
    from .env import TiltedTableEnv

    return TiltedTableEnv(task, tilt_deg=tilt_deg, n_points=n_points, **kwargs)


def unavailable_tasks() -> dict[str, str]:
    """``{task: reason with the install line}`` of the known tasks that cannot run here (robosuite missing)."""
    return _robosuite.unavailable()


def task_spec(task: str) -> TaskSpec:
    """The :class:`~sdp.envs.specs.TaskSpec` of a task, embedded or robosuite (``name``, ``n_arms``,
    ``max_episode_steps``, ``summary``, ``success_text``, ``task_class``, ``suite``). Raises ``ValueError`` for an
    unknown task or one that cannot run here (with the install line)."""
    if task in TASK_SPECS:
        return TASK_SPECS[task]
    missing = unavailable_tasks()
    if task in missing:
        raise ValueError(f"task {task!r} {missing[task]}")
    if task in _robosuite.ROBOSUITE_TASKS:
        return _robosuite.ROBOSUITE_TASKS[task]
    raise ValueError(f"unknown task {task!r}; known tasks: {', '.join(TASKS)}")


def task_info(task: str) -> dict:
    """Name, arms, step limit, summary and success check of a task (no MuJoCo needed)."""
    spec = task_spec(task)
    return {"name": spec.name, "n_arms": spec.n_arms, "max_episode_steps": spec.max_episode_steps,
            "summary": spec.summary, "success": spec.success_text, "gym_id": GYM_IDS[task],
            "suite": spec.suite}


def __getattr__(name: str):
    if name == "TiltedTableEnv":  # imports MuJoCo: only on first use
        from .env import TiltedTableEnv

        return TiltedTableEnv
    raise AttributeError(f"module 'sdp.envs' has no attribute {name!r}")
