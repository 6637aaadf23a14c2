"""The task registry: name -> :class:`~sdp.envs.tasks.base.Task` subclass."""

from __future__ import annotations

from .base import Task
from .bilift import BiLiftTask
from .handover import HandoverTask
from .lever import LeverTask
from .lift import LiftTask
from .push import PushTask
from .stack import StackTask

__all__ = ["TASK_CLASSES", "get_task", "Task"]

TASK_CLASSES: dict[str, type[Task]] = {cls.name: cls for cls in (LiftTask, StackTask, PushTask, LeverTask, BiLiftTask,
                                                                 HandoverTask)}


def get_task(name: str) -> Task:
    """A fresh task instance by name; the error lists the known names."""
    if name not in TASK_CLASSES:
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASK_CLASSES)}")
    return TASK_CLASSES[name]()
