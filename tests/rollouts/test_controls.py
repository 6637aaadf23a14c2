"""Scripted controls (sdp.rollouts.controls): the chance level of a task is low, repeatable, and the controls obey the
API."""

import numpy as np
import pytest
import torch

from sdp.envs import make_env
from sdp.rollouts.controls import CONTROLS, RandomSweepPolicy, measure_chance
from sdp.rollouts.runner import run_episodes


def test_push_chance_level_is_low():
    """The sweep is the strongest control on push (measured 8 % / 6 % at tilt 0 / 30 over 50 episodes); the red-edge
    success check must keep random pushing far below a learned policy's rate."""
    res = run_episodes(RandomSweepPolicy(n_arms=1), "push", tilts=[0.0], episodes=20, n_envs=10, progress=False,
                   env_kwargs={"point_cloud": False})
    assert res["results"][0]["success_rate"] <= 0.25, res["results"]


def test_chance_levels_repeat_exactly():
    kw = dict(tilts=(15.0,), episodes=4, controls=("sweep", "walk"), n_envs=4)
    a, b = measure_chance("push", **kw), measure_chance("push", **kw)

    def outcome(r):  # everything but the wall time
        return {k: [(x["successes"], x["mean_steps"]) for x in v["results"]] for k, v in r.items()}

    assert outcome(a) == outcome(b)
    assert set(a) == {"sweep", "walk"} and a["sweep"]["results"][0]["episodes"] == 4
    assert len(a["sweep"]["episodes"]) == 4 and {"success_hold1", "phases"} <= set(a["sweep"]["episodes"][0])


@pytest.mark.parametrize("name", sorted(CONTROLS))
@pytest.mark.parametrize("arms", [1, 2])
def test_control_actions_are_valid_world_frame_poses(name, arms):
    task = "lift" if arms == 1 else "bi-lift"
    env = make_env(task, tilt_deg=30.0, point_cloud=False)
    try:
        obs, _ = env.reset(seed=3)
        policy = CONTROLS[name](n_arms=arms)
        policy.reset()
        if hasattr(policy, "attach_envs"):
            policy.attach_envs([env])
        batch = {k: torch.as_tensor(np.repeat(np.asarray(obs[k])[None, None], 2, axis=1)) for k in ("ee_pos", "ee_rot")}
        for _ in range(5):
            a = policy.predict_action(batch)["action"]
            assert a.shape == (1, policy.config.horizon, arms, 13)
            assert torch.isfinite(a).all()
            rot = a[..., 3:12].reshape(*a.shape[:-1], 3, 3).double()
            eye = torch.eye(3, dtype=torch.float64).expand_as(rot)
            assert torch.allclose(rot.transpose(-1, -2) @ rot, eye, atol=1e-5)
            assert set(a[..., 12].unique().tolist()) <= {-1.0, 0.0, 1.0}
            obs, *_ = env.step(a[0, 1].numpy())
    finally:
        env.close()
