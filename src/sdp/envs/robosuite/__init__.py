"""Optional robosuite tasks on the tilted table (``pip install 'spherical-diffusion-policy[robosuite]'``).

The same protocol, seeding rule, observation and action layout as the embedded benchmark (docs/benchmark.md), on
robosuite 1.5's environments: a Panda arm on its mount beside robosuite's table, the table tilted per episode, objects
resting on the tilted top. The names (``rs-lift``, ...) join :data:`sdp.envs.TASKS` when robosuite can be imported;
otherwise :func:`unavailable` says why and how to install it.

This module imports neither robosuite nor MuJoCo: it holds what the registry and the CLI need (the task specs of
:mod:`.specs`: names, arms, step limits, success checks). The environment (:mod:`.env`), the simulator layer
(:mod:`.sim`) and the tasks (:mod:`.tasks`) import robosuite when an environment is made.
"""

from __future__ import annotations

import importlib.util

from .specs import ROBOSUITE_TASKS, RobosuiteTaskSpec

__all__ = ["RobosuiteTaskSpec", "ROBOSUITE_TASKS", "INSTALL_HINT", "available", "unavailable", "make_robosuite_env"]

INSTALL_HINT = ("pip install 'spherical-diffusion-policy[robosuite]' (numpy 1.26, so best in an environment of its "
                "own: scripts/setup.sh makes .venv-robosuite)")


def available() -> bool:
    """Whether robosuite can be found (without importing it)."""
    try:
        return importlib.util.find_spec("robosuite") is not None
    except (ImportError, ValueError):
        return False


def unavailable() -> dict[str, str]:
    """``{task: reason}`` of the robosuite tasks that cannot run here (empty when robosuite is installed)."""
    if available():
        return {}
    return {name: f"needs robosuite 1.5.2: {INSTALL_HINT}" for name in ROBOSUITE_TASKS}


def make_robosuite_env(task: str, tilt_deg: float = 0.0, n_points: int = 1024, **kwargs):
    """The environment of a robosuite task (:class:`~sdp.envs.robosuite.env.RobosuiteTiltedEnv`); raises
    ``ImportError`` with the install line when robosuite is missing."""
    if task not in ROBOSUITE_TASKS:
        raise ValueError(f"unknown robosuite task {task!r}; known: {', '.join(ROBOSUITE_TASKS)}")
    try:
        from .env import RobosuiteTiltedEnv
    except ImportError as e:
        if "robosuite" not in str(e):
            raise
        raise ImportError(f"task {task!r} needs robosuite 1.5.2 ({e}): {INSTALL_HINT}") from e
    return RobosuiteTiltedEnv(task, tilt_deg=tilt_deg, n_points=n_points, **kwargs)
