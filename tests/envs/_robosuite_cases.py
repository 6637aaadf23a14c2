"""What the robosuite task tests share: a hold action, an expert episode with its actions, the replay of those actions
from the same seed, and a short collection checked by the validator."""

import json

import h5py
import numpy as np
import pytest

from sdp.experts import make_expert


def hold_action(obs, g: float = -1.0) -> np.ndarray:
    """``(A, 13)``: stay at the observed TCP poses, gripper command ``g``."""
    return np.concatenate([obs["ee_pos"], np.swapaxes(obs["ee_rot"], -1, -2).reshape(-1, 9),
                           np.full((len(obs["ee_pos"]), 1), g)], axis=1)


def run_expert(env, seed: int) -> tuple[dict, np.ndarray]:
    """The expert's episode from ``reset(seed=seed)``: the last ``info`` and the actions ``(T, A, 13)``."""
    env.reset(seed=seed)
    expert = make_expert(env)
    actions = []
    for _ in range(env.max_episode_steps):
        actions.append(expert.act())
        _, _, terminated, truncated, info = env.step(actions[-1])
        if terminated or truncated:
            break
    return info, np.stack(actions)


def assert_replays(env, seed: int, info: dict, actions: np.ndarray, metrics: tuple[str, ...], atol: float = 1e-9):
    """The actions replayed from ``reset(seed=seed)`` succeed at the last step and not before, and end with the same
    ``metrics`` (``info`` keys) as the recorded episode."""
    env.reset(seed=seed)
    for t, a in enumerate(actions):
        _, _, _, _, replay = env.step(a)
        assert replay["success"] == (t == len(actions) - 1), t
    for k in metrics:
        assert replay[k] == pytest.approx(info[k], abs=atol), k


def check_expert_replays(env, seed: int, metrics: tuple[str, ...], steep: bool = True) -> None:
    """At tilt level 30: the expert's episode from ``seed`` succeeds before the step limit (with ``steep``, on a table
    tilted more than 15 degrees), and its actions replayed from the same reset succeed at the same last step with the
    same ``metrics`` (:func:`assert_replays`): the episode is a function of the seed and the actions alone."""
    env.tilt_deg = 30.0
    info, actions = run_expert(env, seed=seed)
    assert info["success"] and info["step"] == len(actions) < env.max_episode_steps
    assert abs(info["tilt_deg"]) > 15.0 or not steep
    assert_replays(env, seed, info, actions, metrics)


def collect_and_validate(task: str, out, n_arms: int = 1, tilt: float = 15.0, n_points: int = 64, **kwargs):
    """Collect 2 demos of ``task`` into ``out`` (``kwargs`` go to ``collect_demos``); the validator finds no problem
    and the file names the task and holds ``n_points`` points and ``7 n_arms`` action columns per frame. Returns the
    validator's report."""
    from sdp.data.validate import validate_file
    from sdp.rollouts.collect import collect_demos

    res = collect_demos(task, 2, tilt, out, seed=0, n_points=n_points, progress=False, **kwargs)
    assert res.demos == 2
    report = validate_file(out, n_arms=n_arms)
    assert not report.problems, report.problems
    with h5py.File(out, "r") as f:
        assert json.loads(f["data"].attrs["env_args"])["task"] == task
        g = f["data/demo_0"]
        assert g["obs/point_cloud"].shape[1:] == (n_points, 6) and g["actions"].shape[1] == 7 * n_arms
    return report


def train_and_evaluate(task: str, data, run_dir, tilts=(0.0, 30.0)) -> list[dict]:
    """A small DiffPo-C trained two steps on ``data``, then evaluated one episode per level of ``tilts`` through the
    runner: the pipeline after collection runs on ``task``. Returns the records."""
    from sdp.training import TrainConfig, train
    from sdp.workflows.evaluation import evaluate_run

    train(TrainConfig(data=(str(data),), out=str(run_dir), policy="diffpo", steps=2, batch_size=2, progress=False,
                      policy_overrides={"n_points": 32, "encoder_channels": (8, 16), "encoder_out_channels": 8,
                                        "unet_dims": (8, 16), "time_channels": 8, "num_inference_steps": 2}))
    records = evaluate_run(run_dir, task, tilts=tilts, episodes=1, n_envs=1, progress=False)
    assert [r["tilt_deg"] for r in records] == list(tilts) and all(r["episodes"] == 1 for r in records)
    return records


def robosuite_env(task: str, tilt: float = 30.0, **kwargs):
    """A module fixture's body: ``yield from robosuite_env(...)`` gives the environment (skips without robosuite) and
    closes it after the module."""
    from sdp.envs import make_env
    from sdp.envs.robosuite import INSTALL_HINT, available

    if not available():
        pytest.skip(f"robosuite not installed ({INSTALL_HINT})")
    e = make_env(task, tilt, **kwargs)
    yield e
    e.close()
