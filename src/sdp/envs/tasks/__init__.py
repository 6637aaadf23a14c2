"""The task registry: name -> :class:`~sdp.envs.tasks.base.Task` subclass, and each task's
:class:`~sdp.envs.specs.TaskSpec` (the shape the robosuite tasks' specs have too)."""

from __future__ import annotations

from ..specs import TaskSpec
from .base import Task
from .bilift import BiLiftTask
from .handover import HandoverTask
from .lever import LeverTask
from .lift import LiftTask
from .push import PushTask
from .stack import StackTask

__all__ = ["TASK_CLASSES", "TASK_SPECS", "get_task", "Task"]

TASK_CLASSES: dict[str, type[Task]] = {cls.name: cls for cls in (LiftTask, StackTask, PushTask, LeverTask, BiLiftTask,
                                                                 HandoverTask)}


TASK_SPECS: dict[str, TaskSpec] = {
    name: TaskSpec(name=name, n_arms=cls.n_arms, max_episode_steps=cls.max_episode_steps, summary=cls.summary,
                   success_text=cls.success_text, task_class=f"tasks.{cls.__module__.rsplit('.', 1)[1]}:{cls.__name__}")
    for name, cls in TASK_CLASSES.items()}


def get_task(name: str) -> Task:
    """A fresh task instance by name; the error lists the known names."""
    if name not in TASK_CLASSES:
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASK_CLASSES)}")
    return TASK_CLASSES[name]()
