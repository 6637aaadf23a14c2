"""End to end with the real SDP (cpu-small): normaliser fitted from the dataset, a few training steps, deployment."""

import math

import pytest
import torch
from _demo_files import write_demo_file

from sdp.data.dataset import DemoDataset
from sdp.policies import load_policy, make_policy
from sdp.policies.sdp import SphericalDiffusionPolicy
from sdp.training import TrainConfig, train
from sdp.training.augment import random_rotations, rotate_batch


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return write_demo_file(tmp_path_factory.mktemp("sdp") / "demos.hdf5", lengths=(20, 24), n_points=64,
                           point_noise=0.05)


def test_sdp_normaliser_from_the_dataset_is_rotation_invariant(demos):
    """Rotating every sample (scene, state, actions) leaves the fitted statistics unchanged: isotropic, no offset."""
    policy = make_policy("sdp", preset="cpu-small")
    ds = DemoDataset.for_policy(demos, policy.config, with_point_cloud=False)
    batch = ds.normalizer_batch()
    policy.fit_normalizer(batch)
    fitted = {k: v.clone() for k, v in policy.normalizer.state_dict().items()}
    B = batch["ee_pos"].shape[0]
    R = random_rotations(1, math.pi, generator=torch.Generator().manual_seed(0)).expand(B, 3, 3)
    other = make_policy("sdp", preset="cpu-small")
    other.fit_normalizer(rotate_batch(batch, R))
    for k, v in other.normalizer.state_dict().items():
        assert torch.allclose(v.float(), fitted[k].float(), rtol=1e-5), k
    assert torch.all(fitted["position__offset"] == 0) and fitted["position__scale"].numel() == 1


def test_sdp_cpu_small_trains_saves_and_drives_select_action(demos, tmp_path):
    out = tmp_path / "run"
    res = train(TrainConfig(data=[str(demos)], out=str(out), policy="sdp", preset="cpu-small", steps=3, batch_size=2,
                            policy_overrides={"num_inference_steps": "2"}, progress=False, log_every=1))
    assert len(res.losses) == 3 and all(math.isfinite(loss) for _, loss in res.losses)
    policy = load_policy(out / "policy")
    assert policy.name == "sdp" and policy.config.num_inference_steps == 2 and policy.config.n_points == 256
    ds = DemoDataset.for_policy(demos, policy.config)
    sample = ds.get_batch([5])
    policy.reset()
    for t in range(2):
        step = {k: sample[k][:, t] for k in ("point_cloud", "ee_pos", "ee_rot", "gripper")}
        action = policy.select_action(step)
        assert action.shape == (1, 1, 13) and torch.isfinite(action).all()
        R = action[0, 0, 3:12].reshape(3, 3).T
        assert torch.allclose(R.T @ R, torch.eye(3), atol=1e-4) and torch.det(R) > 0


def test_sdp_trains_with_bf16_mixed_precision(demos, tmp_path, monkeypatch):
    """``--mixed-precision bf16`` (CPU autocast here, as on a GPU): the loss runs under autocast, finite losses,
    float32 weights saved."""
    seen = []
    loss = SphericalDiffusionPolicy.compute_loss

    def recording_loss(self, batch):
        seen.append(torch.is_autocast_enabled("cpu") and torch.get_autocast_dtype("cpu") == torch.bfloat16)
        return loss(self, batch)

    monkeypatch.setattr(SphericalDiffusionPolicy, "compute_loss", recording_loss)
    out = tmp_path / "run_bf16"
    res = train(TrainConfig(data=[str(demos)], out=str(out), policy="sdp", preset="cpu-small", steps=2, batch_size=2,
                            mixed_precision="bf16", cpu=True, policy_overrides={"num_inference_steps": "2"},
                            progress=False, log_every=1))
    assert seen == [True, True]
    assert len(res.losses) == 2 and all(math.isfinite(v) for _, v in res.losses)
    policy = load_policy(out / "policy")
    assert policy.dtype == torch.float32
