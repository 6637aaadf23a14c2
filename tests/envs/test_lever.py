"""The ``lever`` task: the expert turns the bar into the red sector, chance does not, forced states fail the check."""

import numpy as np
import pytest

from sdp.envs import make_env
from sdp.envs.gripper import TIP_OFFSET
from sdp.envs.tasks.lever import HOLD, POST_H, SECTOR
from sdp.experts import make_expert
from sdp.experts.base import down_rotation
from sdp.experts.lever import AIM
from sdp.rollouts.controls import RandomSweepPolicy
from sdp.rollouts.runner import run_episodes


@pytest.fixture(scope="module")
def env():
    e = make_env("lever", 0.0, point_cloud=False)
    yield e
    e.close()


def hold_action(env):
    """Hold the gripper where it is (commanded pose), fingers closed."""
    p, R = env.sim.command
    return np.concatenate([p, np.swapaxes(R, -1, -2).reshape(1, 9), np.ones((1, 1))], axis=1)


def set_angle(env, angle: float) -> None:
    sim = env.sim
    sim.data.qpos[env.task.hinge_q] = angle
    sim.data.qvel[env.task.hinge_v] = 0.0
    sim.forward()


@pytest.mark.parametrize("tilt,seeds", [(0.0, (21, 22)), (30.0, (23, 24))])
def test_expert_turns_into_sector(env, tilt, seeds):
    env.tilt_deg = tilt
    for seed in seeds:
        env.reset(seed=seed)
        expert = make_expert(env)
        for _ in range(env.max_episode_steps):
            _, _, terminated, truncated, info = env.step(expert.act())
            if terminated or truncated:
                break
        assert info["success"], info
        assert AIM[0] - 3 <= info["lever_angle_deg"] <= AIM[1] + 3
        assert not env.sim.touching(env.task.lever_geoms, env.task.gripper_geoms)


def test_random_sweep_rarely_succeeds():
    res = run_episodes(RandomSweepPolicy(), "lever", tilts=(0.0,), episodes=20, seed=100_000, n_envs=10, progress=False,
                   env_kwargs={"point_cloud": False})
    assert res["results"][0]["success_rate"] <= 0.25


def run_held(env, angle: float, steps: int) -> list[bool]:
    """Force the hinge to ``angle`` and hold the gripper still (away from the lever) for ``steps`` control steps."""
    env.tilt_deg = 0.0
    env.reset(seed=5)
    set_angle(env, angle)
    return [env.step(hold_action(env))[4]["check"] for _ in range(steps)]


def test_success_needs_sector_and_hold(env):
    n_hold = int(round(HOLD * 20))
    inside = run_held(env, float(np.mean(SECTOR)), n_hold + 5)
    assert not any(inside[:n_hold - 1]) and inside[-1]  # in the sector, let go: success only after the hold time
    for deg in (np.rad2deg(SECTOR[1]) + 8.0, np.rad2deg(SECTOR[0]) - 8.0, -75.0):  # overshot, short, the wrong way
        assert not any(run_held(env, float(np.deg2rad(deg)), n_hold + 5)), deg


def test_success_needs_letting_go(env):
    """The bar in the sector, held still in the closed gripper's fingers: never a success."""
    env.tilt_deg = 0.0
    env.reset(seed=5)
    task, sim = env.task, env.sim
    angle = float(np.mean(SECTOR))
    set_angle(env, angle)
    th = task.yaw0 + angle
    xy = task.pivot + 0.11 * np.array([np.cos(th), np.sin(th)])
    p = sim.table.to_world([xy[0], xy[1], POST_H + 0.004 + TIP_OFFSET])  # fingertips 4 mm above the bar's bottom
    R = down_rotation(sim.table.R, th + np.pi / 2)  # closing across the bar
    sim.reset_arm(0, p, R)
    sim.forward()
    act = np.concatenate([p, R.T.reshape(9), [1.0]])[None]
    touched, succ = [], []
    for _ in range(60):
        info = env.step(act)[4]
        touched.append(sim.touching(task.lever_geoms, task.gripper_geoms))
        succ.append(info["success"])
    assert all(touched[-40:]) and not any(succ)
    assert SECTOR[0] <= task.angle(sim) <= SECTOR[1]
