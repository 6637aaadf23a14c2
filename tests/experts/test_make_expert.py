"""sdp.experts.make_expert: one expert module per task of the benchmark, seeded from the episode, and the old ways
to get one refused or aliased."""

import importlib
import warnings

import numpy as np
import pytest

from sdp.envs import EMBEDDED_TASKS, make_env
from sdp.envs.robosuite import ROBOSUITE_TASKS
from sdp.experts import EXPERT_MODULES, make_expert
from sdp.experts.base import PhaseExpert


def test_every_task_has_an_expert_module():
    variants = {name for name, spec in ROBOSUITE_TASKS.items() if spec.variant_of}  # their base task's expert
    assert variants and set(EXPERT_MODULES) == (set(EMBEDDED_TASKS) | set(ROBOSUITE_TASKS)) - variants
    assert all(ROBOSUITE_TASKS[name].variant_of in EXPERT_MODULES for name in variants)
    for name in EMBEDDED_TASKS:  # the robosuite modules import their task's module, which is fine without robosuite
        assert callable(importlib.import_module(EXPERT_MODULES[name]).expert), name


def test_the_world_does_not_import_the_experts():
    """envs is the world only: importing every embedded task leaves sdp.experts unimported (run in a fresh process
    so that this test module's own imports do not count)."""
    import subprocess
    import sys

    code = ("import sys, sdp.envs, sdp.envs.env, sdp.envs.tasks; "
            "assert not any(m.startswith('sdp.experts') for m in sys.modules), "
            "[m for m in sys.modules if m.startswith('sdp.experts')]")
    subprocess.run([sys.executable, "-c", code], check=True)


def _actions(env, seed, n=30, expert_seed=None):
    env.reset(seed=seed)
    expert = make_expert(env, seed=expert_seed)
    assert isinstance(expert, PhaseExpert)
    out = []
    for _ in range(n):
        out.append(expert.act())
        env.step(out[-1])
    return np.stack(out)


def test_seeded_from_the_episode():
    env = make_env("push", tilt_deg=30.0, n_points=64)
    try:
        a, b = _actions(env, 4), _actions(env, 4)
        np.testing.assert_array_equal(a, b)  # same reset seed: same demonstration
        assert not np.array_equal(_actions(env, 4, expert_seed=env.expert_seed + 1), a)  # another expert seed
        assert not np.array_equal(_actions(env, 5), a)
    finally:
        env.close()


def test_errors_name_the_way():
    env = make_env("lift", n_points=64)
    try:
        env.reset(seed=0)
        with pytest.raises(AttributeError, match=r"sdp\.experts\.make_expert\(env"):
            env.make_expert()

        class Other:
            name = "no-such-task"

        env.task, task = Other(), env.task
        with pytest.raises(ValueError, match="no-such-task.*experts: lift"):
            make_expert(env)
        env.task = task
    finally:
        env.close()


def test_old_paths_alias_the_new_modules():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        old = importlib.import_module("sdp.envs.experts.base")
        old_policy = importlib.import_module("sdp.envs.experts.policy")
    assert old is importlib.import_module("sdp.experts.base")
    assert old_policy.ExpertPolicy is importlib.import_module("sdp.experts.policy").ExpertPolicy


def test_stretch_scales_every_phase_and_keeps_the_motions():
    """A scene variant's slower expert (:func:`sdp.experts.base.stretch`): each phase takes ``factor`` times its
    steps, the path ends at the same targets, and only a PhaseExpert with a positive factor is stretched."""
    from sdp.experts.base import stretch

    env = make_env("lift", 15.0, point_cloud=False)
    try:
        ends = {}
        for factor in (1.0, 1.5):
            env.reset(seed=3)
            expert = make_expert(env)
            before = [ph.steps for ph in expert.phases]
            stretch(expert, factor)
            assert [ph.steps for ph in expert.phases] == [max(1, round(n * factor)) for n in before]
            first = [expert.act() for _ in range(expert.phases[0].steps)]
            ends[factor] = first[-1]  # the end of the first phase: its target, reached later when slower
        np.testing.assert_allclose(ends[1.0], ends[1.5], atol=1e-9)
        with pytest.raises(ValueError, match="> 0"):
            stretch(expert, 0.0)
        with pytest.raises(TypeError, match="PhaseExpert"):
            stretch(object(), 1.5)
    finally:
        env.close()
