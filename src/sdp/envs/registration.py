"""Gymnasium ids of the tasks: ``gymnasium.make("SDP/Lift-v0", tilt_deg=30)`` and so on (see :data:`GYM_IDS`;
``SDP/RsLift-v0`` for ``rs-lift`` when robosuite is installed)."""

from __future__ import annotations

import gymnasium as gym

from .robosuite import ROBOSUITE_TASKS, available
from .tasks import TASK_CLASSES

__all__ = ["GYM_IDS", "register_envs"]

# name -> (entry point, step limit) of every task that can run here (robosuite's only when it is installed)
_ENTRIES: dict[str, tuple[str, int]] = {name: ("sdp.envs.env:TiltedTableEnv", cls.max_episode_steps)
                                        for name, cls in TASK_CLASSES.items()}
if available():
    _ENTRIES.update({name: ("sdp.envs.robosuite.env:RobosuiteTiltedEnv", spec.max_episode_steps)
                     for name, spec in ROBOSUITE_TASKS.items()})


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("-"))


GYM_IDS: dict[str, str] = {name: f"SDP/{_camel(name)}-v0" for name in _ENTRIES}


def register_envs() -> None:
    """Register every task with gymnasium (idempotent); the TimeLimit is the task's step limit."""
    for name, env_id in GYM_IDS.items():
        if env_id in gym.registry:
            continue
        entry, steps = _ENTRIES[name]
        gym.register(id=env_id, entry_point=entry, kwargs={"task": name}, max_episode_steps=steps)
