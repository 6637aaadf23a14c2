"""Scripted experts of the benchmark's tasks, one floor above the world they act in (:mod:`sdp.envs`).

- :func:`make_expert` ``(env, seed=None)``: the scripted expert of ``env``'s current episode (a
  :class:`~sdp.experts.base.PhaseExpert`; ``expert.act()`` gives the next action ``(A, 13)``, world frame).
- :data:`EXPERT_MODULES`: task name -> the module whose ``expert(task, sim, rng)`` plans that task's motions, one
  module per task: the embedded tasks here (``lift``, ``stack``, ...), the robosuite ones in
  :mod:`sdp.experts.robosuite` (imported only when such an expert is made). A scene variant (a spec with
  ``variant_of``) has no entry: it plays its base task's expert at the spec's ``expert_timing``.
- :mod:`.base` (phases planned in the table frame and played as min-jerk motions), :mod:`.primitives` (pick, lift,
  hold, wait, turn), :mod:`.policy` (the experts behind the policy API, for the runner).

The world does not import this package: a task knows its geometry and success, its expert lives here and reads the
task's geometry.
"""

from __future__ import annotations

import importlib

import numpy as np

__all__ = ["EXPERT_MODULES", "make_expert"]

EXPERT_MODULES: dict[str, str] = {
    "lift": "sdp.experts.lift",
    "stack": "sdp.experts.stack",
    "push": "sdp.experts.push",
    "lever": "sdp.experts.lever",
    "bi-lift": "sdp.experts.bilift",
    "bi-handover": "sdp.experts.handover",
    "rs-lift": "sdp.experts.robosuite.lift",
    "rs-stack": "sdp.experts.robosuite.stack",
    "rs-square": "sdp.experts.robosuite.square",
    "rs-two-arm-lift": "sdp.experts.robosuite.two_arm_lift",
    "rs-coffee": "sdp.experts.robosuite.coffee",
    "rs-three-piece-assembly": "sdp.experts.robosuite.assembly",
    "rs-threading": "sdp.experts.robosuite.threading",
}


def make_expert(env, seed: int | None = None):
    """The scripted expert of ``env``'s current episode (call it after ``env.reset``), seeded from the episode's
    reset seed (``env.expert_seed``) unless ``seed`` is given: the same reset seed gives the same demonstration. A
    scene variant's expert is its base task's with every phase stretched by the spec's ``expert_timing``."""
    from sdp.envs import task_spec

    from .base import stretch

    name = env.task.name
    try:
        spec = task_spec(name)
    except ValueError:  # not a registered task
        spec = None
    planner = (spec.variant_of or name) if spec is not None else name
    if spec is None or planner not in EXPERT_MODULES:
        raise ValueError(f"task {name!r} has no scripted expert; experts: {', '.join(EXPERT_MODULES)}")
    module = importlib.import_module(EXPERT_MODULES[planner])
    rng = np.random.default_rng(env.expert_seed if seed is None else seed)
    timing = spec.expert_timing
    expert = module.expert(env.task, env.sim, rng)
    return expert if timing == 1.0 else stretch(expert, timing)

