"""The diagnostics: the oracle replays demonstrations through a policy's action path, the replay check uses the demos'
own seeds, and a wrong execution path is caught."""

import json

import pytest
import torch

from sdp.policies import make_policy
from sdp.rollouts.collect import collect_demos
from sdp.rollouts.runner import run_episodes
from sdp.workflows.diagnose import DemoOracle, diagnose_run, format_report, oracle_check, replay_check, training_demos

SMALL = dict(n_points=64, horizon=8, n_action_steps=4, encoder_channels=(8, 16), encoder_out_channels=8,
             encoder_heads=2, encoder_k=8, unet_dims=(8, 16), time_channels=8, num_inference_steps=2)


@pytest.fixture(scope="module")
def lift_demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "lift.hdf5"
    collect_demos("lift", 3, 15.0, path, seed=40, n_points=64, progress=False)
    return path


@pytest.fixture(scope="module")
def sdp_policy(lift_demos):
    from sdp.data.dataset import DemoDataset

    torch.manual_seed(0)
    policy = make_policy("sdp", **SMALL)
    policy.fit_normalizer(DemoDataset.for_policy(lift_demos, policy.config).normalizer_batch())
    return policy.eval()


def test_oracle_through_the_policy_path_succeeds_like_the_expert(lift_demos, sdp_policy):
    r = oracle_check(sdp_policy, lift_demos)
    assert r["task"] == "lift" and r["tilt_deg"] == 15.0 and r["episodes"] == 3
    assert r["successes"] == 3


def test_oracle_catches_a_wrong_execution_path(lift_demos, sdp_policy):
    """Two classic mistakes between a chunk and the robot: positions off by a constant (a frame left out) and the
    gripper command read the wrong way round. Either must make the oracle fail."""
    demos = training_demos(lift_demos)

    class OffsetOracle(DemoOracle):  # positions 4 cm off along the world x axis: the grasp misses
        def _chunks(self):
            c = super()._chunks()
            c[..., 0] += 0.04
            return c

    class InvertedGripperOracle(DemoOracle):  # open and close swapped (a gripper mapping read the wrong way round)
        def _chunks(self):
            c = super()._chunks()
            c[..., 12] *= -1
            return c

    seeds = [s for s, _ in demos]
    for cls in (OffsetOracle, InvertedGripperOracle):
        oracle = cls(sdp_policy, {s: e.action for s, e in demos})
        res = run_episodes(oracle, "lift", tilts=[15.0], episodes=3, seeds=seeds, step_api=True, progress=False)
        assert res["results"][0]["successes"] < 3, cls.__name__


def test_step_api_and_chunk_loop_give_the_same_episodes(lift_demos, sdp_policy):
    demos = training_demos(lift_demos)
    seeds = [s for s, _ in demos]
    oracle = DemoOracle(sdp_policy, {s: e.action for s, e in demos})
    a = run_episodes(oracle, "lift", tilts=[15.0], episodes=3, seeds=seeds, step_api=True, progress=False)
    b = run_episodes(oracle, "lift", tilts=[15.0], episodes=3, seeds=seeds, step_api=False, progress=False)
    assert [e["steps"] for e in a["episodes"]] == [e["steps"] for e in b["episodes"]]
    assert [e["seed"] for e in a["episodes"]] == seeds
    with pytest.raises(ValueError, match="seeds"):
        run_episodes(oracle, "lift", tilts=[15.0], episodes=2, seeds=seeds, progress=False)


def test_replay_check_and_report_of_a_run(lift_demos, sdp_policy, tmp_path):
    records = replay_check(sdp_policy, lift_demos, tilts=[0.0], episodes=2, n_envs=2)
    assert records[0]["check"] == "replay" and records[0]["episodes"] == 2
    assert [e["seed"] for e in records[0]["per_episode"]] == [s for s, _ in training_demos(lift_demos)][:2]
    run = tmp_path / "run"
    sdp_policy.save_pretrained(run / "policy")
    (run / "train_config.json").write_text(json.dumps({"data": [str(lift_demos)], "val_demos": 1}))
    (run / "offline_metrics.json").write_text(json.dumps([{"train_step": 5, "windows": 3, "position_cm": 1.5,
                                                           "rotation_deg": 2.0, "gripper_agreement": 0.9,
                                                           "loss": 0.1}]))
    report = diagnose_run(run, episodes=None, tilts=[0.0], progress=False)
    assert report["oracle"]["episodes"] == 2  # the held-out demo is not replayed
    assert json.loads((run / "diagnose.json").read_text())["oracle"]["successes"] == report["oracle"]["successes"]
    text = format_report(report)
    assert "1.50 cm" in text and "oracle" in text and "replay on the training seeds, tilt level 0" in text
    (run / "train_config.json").write_text(json.dumps({"data": [str(lift_demos)], "max_demos": 2, "val_demos": 1}))
    report = diagnose_run(run, tilts=[0.0], oracle=False, progress=False)  # trained on the first demo only
    assert [e["seed"] for e in report["replay"][0]["per_episode"]] == [training_demos(lift_demos)[0][0]]
