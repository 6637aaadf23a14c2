"""Gymnasium ids of the tasks: ``gymnasium.make("SDP/Lift-v0", tilt_deg=30)`` and so on (see :data:`GYM_IDS`)."""

from __future__ import annotations

import gymnasium as gym

from .tasks import TASK_CLASSES

__all__ = ["GYM_IDS", "register_envs"]


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("-"))


GYM_IDS: dict[str, str] = {name: f"SDP/{_camel(name)}-v0" for name in TASK_CLASSES}


def register_envs() -> None:
    """Register every task with gymnasium (idempotent); the TimeLimit is the task's step limit."""
    for name, env_id in GYM_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point="sdp.envs.env:TiltedTableEnv", kwargs={"task": name},
                     max_episode_steps=TASK_CLASSES[name].max_episode_steps)
