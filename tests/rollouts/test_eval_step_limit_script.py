"""scripts/eval_step_limit.py: the limit it sets reaches the environments, truncates there, and can be undone."""

import importlib.util
from pathlib import Path

import numpy as np

from sdp.envs import make_env


def _script():
    path = Path(__file__).resolve().parents[2] / "scripts" / "eval_step_limit.py"
    spec = importlib.util.spec_from_file_location("eval_step_limit", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_limit_reaches_the_environment_and_truncates():
    default = make_env("lift", n_points=64).max_episode_steps
    undo = _script().with_limit(3)
    try:
        env = make_env("lift", n_points=64)
        assert env.max_episode_steps == 3 != default
        obs, _ = env.reset(seed=0)
        R = obs["ee_rot"][0]  # hold the gripper where it is, open
        hold = np.concatenate([obs["ee_pos"][0], R[:, 0], R[:, 1], R[:, 2], [0.0]])[None]
        ends = [env.step(hold)[2:4] for _ in range(3)]  # (terminated, truncated) per step
        assert ends == [(False, False), (False, False), (False, True)]
    finally:
        undo()
    assert make_env("lift", n_points=64).max_episode_steps == default
