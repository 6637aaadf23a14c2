"""Every task: the expert succeeds at tilt 0 and 30, doing nothing fails, seeds reproduce the initial state."""

import numpy as np
import pytest

from sdp.envs import TASKS, make_env, task_info
from sdp.experts import make_expert

SEEDS = {0.0: 11, 30.0: 12}


@pytest.fixture(scope="module", params=TASKS)
def env(request):
    e = make_env(request.param, 30.0, point_cloud=False)
    yield e
    e.close()


def run_expert(env, seed, tilt=None):
    env.tilt_deg = tilt if tilt is not None else env.tilt_deg
    env.reset(seed=seed)
    expert = make_expert(env)
    for _ in range(env.max_episode_steps):
        obs, reward, terminated, truncated, info = env.step(expert.act())
        if terminated or truncated:
            return info, obs
    return info, obs


@pytest.mark.parametrize("tilt", [0.0, 30.0])
def test_expert_succeeds(env, tilt):
    info, _ = run_expert(env, SEEDS[tilt], tilt)
    assert info["success"], f"{env.task.name} expert failed at tilt level {tilt}: {info}"
    assert info["step"] < env.max_episode_steps
    if tilt == 30.0:
        assert abs(info["tilt_deg"]) > 1.0  # the table really was tilted


def test_doing_nothing_fails(env):
    obs, info = env.reset(seed=5)
    hold = np.concatenate([obs["ee_pos"], np.swapaxes(obs["ee_rot"], -1, -2).reshape(env.n_arms, 9),
                           -np.ones((env.n_arms, 1))], axis=1)
    steps = 0
    for _ in range(env.max_episode_steps):
        obs, reward, terminated, truncated, info = env.step(hold)
        steps += 1
        assert not info["success"] and reward == 0.0
        if truncated:
            break
    assert truncated and steps == env.max_episode_steps == task_info(env.task.name)["max_episode_steps"]


def test_seed_reproduces_initial_state(env):
    env.tilt_deg = 30.0
    o1, i1 = env.reset(seed=3)
    q1 = env.sim.data.qpos.copy()
    o2, i2 = env.reset(seed=3)
    np.testing.assert_array_equal(q1, env.sim.data.qpos)
    for k in o1:
        np.testing.assert_array_equal(o1[k], o2[k])
    assert i1["tilt_deg"] == i2["tilt_deg"]
    env.reset(seed=4)
    assert not np.allclose(q1, env.sim.data.qpos)


def test_same_seed_same_scene_in_table_frame(env):
    """The placement of episode seed s does not depend on the tilt level: only the table pose does."""
    env.tilt_deg = 0.0
    _, a = env.reset(seed=8)
    env.tilt_deg = 30.0
    _, b = env.reset(seed=8)
    keys = [k for k in a if k.endswith("_xy") or k.endswith("_yaw")]
    assert keys
    for k in keys:
        np.testing.assert_allclose(a[k], b[k])
    assert a["tilt_deg"] == 0.0 and b["tilt_deg"] != 0.0


def test_observation_layout(env):
    obs, _ = env.reset(seed=0)
    A = env.n_arms
    assert obs["ee_pos"].shape == (A, 3) and obs["ee_rot"].shape == (A, 3, 3) and obs["gripper"].shape == (A, 1)
    assert obs["point_cloud"].shape == (env.n_points, 6)
    assert all(v.dtype == np.float32 for v in obs.values())
    assert env.observation_space.contains(obs)
    # grippers start upright in the world (fingers down, closing axis along world x) and open
    for R in obs["ee_rot"]:
        np.testing.assert_allclose(R, np.diag([1.0, -1.0, -1.0]), atol=2e-3)
    np.testing.assert_allclose(obs["gripper"], 0.08, atol=2e-3)


def test_bad_actions_are_rejected(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((env.n_arms, 7)))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full((env.n_arms, 13), np.nan))


def test_unknown_task():
    with pytest.raises(ValueError, match="known tasks"):
        make_env("juggle")


def test_every_task_has_one_spec_shape_whose_class_is_the_task():
    import importlib

    from sdp.envs import TASKS, task_spec
    from sdp.envs.specs import TaskSpec

    for name in TASKS:
        spec = task_spec(name)
        assert type(spec) is TaskSpec and spec.name == name, spec
        module, cls = spec.task_class.split(":")
        task_cls = getattr(importlib.import_module(f"sdp.envs.{module}"), cls)
        assert task_cls.name == name and spec.suite == ("robosuite" if name.startswith("rs-") else "embedded")
