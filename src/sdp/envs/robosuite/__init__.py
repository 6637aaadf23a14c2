"""Optional robosuite tasks on the tilted table (``pip install 'spherical-diffusion-policy[robosuite]'``).

The same protocol, seeding rule, observation and action layout as the embedded benchmark (docs/benchmark.md), on
robosuite 1.5's environments: a Panda arm on its mount beside robosuite's table, the table tilted per episode, objects
resting on the tilted top. The names (``rs-lift``, ...) join :data:`sdp.envs.TASKS` when robosuite can be imported;
otherwise :func:`unavailable` says why and how to install it.

This module imports neither robosuite nor MuJoCo: it holds what the registry and the CLI need (names, arms, step
limits, success checks, chance levels). The environment (:mod:`.env`), the simulator layer (:mod:`.sim`) and the tasks
(:mod:`.tasks`) import robosuite when an environment is made.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass

__all__ = ["RobosuiteTaskSpec", "ROBOSUITE_TASKS", "INSTALL_HINT", "available", "unavailable", "make_robosuite_env"]

INSTALL_HINT = "pip install 'spherical-diffusion-policy[robosuite]'"


@dataclass(frozen=True)
class RobosuiteTaskSpec:
    """What the registry knows of a robosuite task without importing robosuite (the same fields as the embedded
    :class:`~sdp.envs.tasks.base.Task` classes)."""

    name: str
    n_arms: int
    max_episode_steps: int
    summary: str
    success_text: str
    robosuite_env: str
    task_class: str  # "module:Class" under sdp.envs.robosuite, imported when an environment is made


ROBOSUITE_TASKS: dict[str, RobosuiteTaskSpec] = {
    spec.name: spec for spec in (
        RobosuiteTaskSpec(
            name="rs-lift", n_arms=1, max_episode_steps=200, robosuite_env="Lift", task_class="tasks:RsLiftTask",
            summary="robosuite Lift: a Panda picks the 4-4.4 cm cube up off the tilted table",
            success_text="cube centre > 4 cm above the table plane, along its normal (robosuite: world height)"),
        RobosuiteTaskSpec(
            name="rs-stack", n_arms=1, max_episode_steps=300, robosuite_env="Stack", task_class="stack:RsStackTask",
            summary="robosuite Stack: a Panda puts the red 4 cm cube on the green 5 cm cube on the tilted table",
            success_text=("red centre 4.5 +- 1 cm above the green centre along the table normal, inside the green "
                          "top face, cubes touching, red not grasped (robosuite: world height, contact)")),
        RobosuiteTaskSpec(
            name="rs-square", n_arms=1, max_episode_steps=400, robosuite_env="NutAssemblySquare",
            task_class="square:RsSquareTask",
            summary="robosuite Square: a Panda picks the square nut up by its handle and drops it over the square peg",
            success_text="nut around the peg (hole on its axis, centre < 3 cm off it), < 5 cm above the table plane, "
                         "let go (robosuite: world x, y, height)"),
        RobosuiteTaskSpec(
            name="rs-two-arm-lift", n_arms=2, max_episode_steps=300, robosuite_env="TwoArmLift",
            task_class="two_arm_lift:RsTwoArmLiftTask",
            summary="robosuite TwoArmLift: two Pandas side by side lift the pot by its two handles",
            success_text="pot bottom > 10 cm above the table plane and its axis within 30 deg of the table normal "
                         "(robosuite: world height)"),
    )
}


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
