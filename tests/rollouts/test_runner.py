"""The evaluation runner: the scripted expert through the policy API succeeds, doing nothing fails, workers agree."""

import numpy as np
import pytest
import torch

from sdp.experts.policy import ExpertPolicy, HoldPolicy
from sdp.rollouts.runner import run_episodes


class RecordingHold(HoldPolicy):
    """HoldPolicy that records the batches it was called with."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.calls = []

    def predict_action(self, obs, initial_noise=None):
        self.calls.append({k: (tuple(v.shape), v.dtype) for k, v in obs.items()})
        return super().predict_action(obs)


def test_expert_policy_succeeds_with_point_clouds(tmp_path):
    res = run_episodes(ExpertPolicy(n_arms=1, n_points=256), "lift", tilts=[0, 30], episodes=3, seed=7, n_envs=2,
                   video=1, video_dir=tmp_path, progress=False)
    assert [r["tilt_deg"] for r in res["results"]] == [0.0, 30.0]
    assert all(r["success_rate"] == 1.0 and r["successes"] == 3 for r in res["results"])
    eps = res["episodes"]
    assert len(eps) == 6 and [e["seed"] for e in eps[:3]] == [7, 8, 9]
    assert all(e["success"] and 0 < e["steps"] < 200 for e in eps)
    assert all(abs(e["tilt_deg"]) > 0 for e in eps[3:]) and all(e["tilt_deg"] == 0 for e in eps[:3])
    assert len(res["videos"]) == 2 and all((tmp_path / p.split("/")[-1]).is_file() for p in res["videos"])
    assert list(tmp_path.glob("*.png")) and len(list(tmp_path.glob("*.mp4"))) == 2  # captioned MP4s beside the GIFs


def test_hold_policy_fails_and_sees_the_documented_batch():
    pol = RecordingHold(n_arms=2, n_points=64)
    res = run_episodes(pol, "bi-lift", tilts=[15], episodes=3, seed=0, n_envs=3, progress=False,
                   env_kwargs={"point_cloud": False})
    assert res["results"][0]["success_rate"] == 0.0
    assert all(e["steps"] == 300 for e in res["episodes"])
    first = pol.calls[0]
    assert first["point_cloud"] == ((3, 2, 64, 6), torch.float32)
    assert (first["ee_pos"][0] == (3, 2, 2, 3) and first["ee_rot"][0] == (3, 2, 2, 3, 3)
            and first["gripper"][0] == (3, 2, 2, 1))
    assert len(pol.calls) == int(np.ceil(300 / 8))  # n_action_steps = 8 actions per prediction


def test_worker_processes_give_the_same_episodes():
    kw = {"tilts": [30], "episodes": 2, "seed": 3, "n_envs": 2, "progress": False, "env_kwargs": {"point_cloud": False}}
    local = run_episodes(HoldPolicy(n_arms=1), "push", workers=0, **kw)
    remote = run_episodes(HoldPolicy(n_arms=1), "push", workers=2, **kw)
    assert local["episodes"] == remote["episodes"]


def test_runner_checks_the_policy():
    with pytest.raises(ValueError, match="arm"):
        run_episodes(HoldPolicy(n_arms=2), "lift", tilts=[0], episodes=1, progress=False)
    with pytest.raises(ValueError, match="horizon"):
        run_episodes(HoldPolicy(n_arms=1, horizon=4, n_action_steps=8), "lift", tilts=[0], episodes=1, progress=False)
    with pytest.raises(ValueError, match="workers"):
        run_episodes(ExpertPolicy(), "lift", tilts=[0], episodes=1, workers=2, progress=False)
