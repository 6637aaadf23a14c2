"""The one shape of a task's description, for every suite: :class:`TaskSpec` (what the registry, the CLI and the runner
need without building an environment)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TaskSpec"]


@dataclass(frozen=True)
class TaskSpec:
    """A benchmark task: its name, arms, step limit, one-line summary and success check, where its class lives
    (``task_class``: ``"module:Class"`` under ``sdp.envs``, imported when an environment is made) and, for a
    robosuite task, the robosuite environment it builds on (``robosuite_env``; None for the embedded suite)."""

    name: str
    n_arms: int
    max_episode_steps: int
    summary: str
    success_text: str
    task_class: str
    robosuite_env: str | None = None

    @property
    def suite(self) -> str:
        return "embedded" if self.robosuite_env is None else "robosuite"
