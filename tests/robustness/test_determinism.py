"""Determinism: the same seeds give the same demos (byte for byte), the same training curve and weights on the CPU
(in this process and in another one), and the same evaluation episodes whatever ran before in the process."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import torch
from _demo_files import write_demo_file
from policy_fixtures import make_batch
from safetensors.torch import load_file
from test_kill_collection import _assert_same_demos

from sdp.data.demos import list_demos, read_demo
from sdp.policies import make_policy
from sdp.rollouts.collect import collect_demos
from sdp.rollouts.records import evaluate_policy
from sdp.training import TrainConfig, train

TRAIN_TESTS = pathlib.Path(__file__).resolve().parent.parent / "training"
SDP_TINY = dict(n_points=32, horizon=8, n_action_steps=4, encoder_channels=(8, 16), encoder_out_channels=8,
                encoder_heads=2, encoder_k=8, unet_dims=(8, 16), time_channels=8, num_inference_steps=2)


def test_same_seed_same_demos_byte_for_byte(collected_lift, tmp_path):
    again = tmp_path / "again.hdf5"
    collect_demos("lift", 3, 15.0, again, seed=0, n_points=64, progress=False)
    _assert_same_demos(again, collected_lift)  # arrays and attributes (a readable failure) ...
    assert again.read_bytes() == collected_lift.read_bytes()  # ... and the whole file
    # a demo is a function of its seed, not of its place in the collection: seed 1 starts with seed 0's second demo
    shifted = tmp_path / "seed1.hdf5"
    collect_demos("lift", 1, 15.0, shifted, seed=1, n_points=64, progress=False)
    a, b, first = read_demo(shifted, "demo_0"), read_demo(collected_lift, "demo_1"), read_demo(collected_lift, "demo_0")
    np.testing.assert_array_equal(a["obs"]["point_cloud"], b["obs"]["point_cloud"])
    np.testing.assert_array_equal(a["actions"], b["actions"])
    assert a["actions"].shape != first["actions"].shape or not np.array_equal(a["actions"], first["actions"])
    assert list_demos(shifted) == ["demo_0"]


@pytest.fixture(scope="module")
def sdp_demos(tmp_path_factory):
    return write_demo_file(tmp_path_factory.mktemp("sdp") / "demos.hdf5", lengths=(12, 15), n_points=32)


def _sdp_config(demos, out, seed=0):
    return TrainConfig(data=[str(demos)], out=str(out), policy="sdp", policy_overrides=SDP_TINY, steps=6, batch_size=4,
                       lr=1e-3, checkpoint_every=3, log_every=3, seed=seed, progress=False)


def test_same_seed_same_training_curve_and_weights(sdp_demos, tmp_path):
    """Two runs of the SDP model (cpu, one thread), here and in a subprocess: identical losses and weights."""
    a = train(_sdp_config(sdp_demos, tmp_path / "a"))
    b = train(_sdp_config(sdp_demos, tmp_path / "b"))
    assert [x for _, x in a.losses] == [x for _, x in b.losses]
    for k, v in a.policy.state_dict().items():
        assert torch.equal(v, b.policy.state_dict()[k]), k
    # another process (its own hash seed, import order, allocator), through the CLI
    sets = [f"{k}={','.join(map(str, v)) if isinstance(v, tuple) else v}" for k, v in SDP_TINY.items()]
    cmd = [sys.executable, str(TRAIN_TESTS / "_run_cli.py"), "train", "--data", str(sdp_demos),
           "--out", str(tmp_path / "c"), "--policy", "sdp", "--steps", "6", "--batch-size", "4", "--lr", "1e-3",
           "--checkpoint-every", "3", "--log-every", "3", "--seed", "0",
           "--no-progress"] + [x for s in sets for x in ("--set", s)]
    done = subprocess.run(cmd, env={"PYTHONPATH": str(TRAIN_TESTS), **_env()}, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads((tmp_path / "c" / "train_config.json").read_text())["policy"] == "sdp"
    c = load_file(str(tmp_path / "c" / "policy" / "model.safetensors"))
    ema = load_file(str(tmp_path / "a" / "policy" / "model.safetensors"))
    assert c.keys() == ema.keys()
    for k in c:
        assert torch.equal(c[k], ema[k]), k
    # and the seed matters (the comparison above can fail)
    d = train(_sdp_config(sdp_demos, tmp_path / "d", seed=1))
    assert [x for _, x in d.losses] != [x for _, x in a.losses]


def _env():
    import os

    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


class _Recorder:
    """Drives a policy for the runner and keeps every action chunk it returned."""

    def __init__(self, policy):
        self.policy, self.config, self.chunks = policy, policy.config, []

    def reset(self):
        self.policy.reset()

    def predict_action(self, obs):
        out = self.policy.predict_action(obs)
        self.chunks.append(out["action"].clone())
        return out


@pytest.fixture(scope="module")
def sdp_policy():
    torch.manual_seed(0)
    policy = make_policy("sdp", **SDP_TINY)
    policy.fit_normalizer({k: v.float() for k, v in make_batch(b=8, horizon=8, n=32).items()})
    return policy.eval()


EVAL = dict(task="lift", tilts=[15.0], episodes=1, seed=100_000, n_envs=1, progress=False,
            env_kwargs={"image_size": (64, 48)})


def test_same_seed_same_evaluation_whatever_ran_before(sdp_policy):
    runs = []
    for prior in (1, 2):
        torch.manual_seed(prior)  # another state of the global generator before the evaluation
        torch.randn(7)
        rec = _Recorder(sdp_policy)
        records = evaluate_policy(rec, **EVAL)
        after = torch.randn(1)
        runs.append(([{k: v for k, v in r.items() if k != "wall_s"} for r in records], rec.chunks, after))
    (r1, c1, after1), (r2, c2, after2) = runs
    assert r1 == r2 and len(r1[0]["per_episode"]) == 1  # identical per-episode records
    assert len(c1) == len(c2) > 1 and all(torch.equal(x, y) for x, y in zip(c1, c2))  # ... and identical actions
    assert not torch.equal(after1, after2)  # the caller's generator state is restored, not reset
    # the limit behind that seeding: the bare runner (sdp.rollouts.runner.run_episodes) draws the policy's noise from
    # torch's global generator as it finds it, so it repeats evaluate_policy only from the same generator state
    from sdp.rollouts.runner import run_episodes

    torch.manual_seed(1)
    bare = _Recorder(sdp_policy)
    run_episodes(bare, **EVAL)
    assert not torch.equal(bare.chunks[0], c1[0])
