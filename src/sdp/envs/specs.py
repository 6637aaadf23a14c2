"""The one shape of a task's description, for every suite: :class:`TaskSpec` (what the registry, the CLI and the runner
need without building an environment)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["TaskSpec"]


@dataclass(frozen=True)
class TaskSpec:
    """A benchmark task: its name, arms, step limit, one-line summary and success check, where its class lives
    (``task_class``: ``"module:Class"`` under ``sdp.envs``, imported when an environment is made) and, for a
    robosuite task, the robosuite environment it builds on (``robosuite_env``; None for the embedded suite).

    A *scene variant* is another task's world seen and demonstrated differently (issue 30's "a recipe that is not tied
    to one scene"): ``variant_of`` names that task (same objects, placements, success and step limit), ``observation``
    holds the environment's defaults that differ (``cameras``, ``image_size``, ``workspace``, ``colours``; keyword
    arguments of ``make_env`` override them), and ``expert_timing`` stretches every phase of the expert's motions
    (1.5: each phase takes 50 % longer)."""

    name: str
    n_arms: int
    max_episode_steps: int
    summary: str
    success_text: str
    task_class: str
    robosuite_env: str | None = None
    variant_of: str | None = None
    observation: tuple[tuple[str, Any], ...] = ()
    expert_timing: float = 1.0

    @property
    def suite(self) -> str:
        return "embedded" if self.robosuite_env is None else "robosuite"
