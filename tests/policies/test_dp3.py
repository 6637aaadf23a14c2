"""DP3 and DP3-canonical: published defaults, the PointNet encoder, (non-)equivariance, and world-frame accuracy."""

import pytest
import torch
from policy_fixtures import make_batch, make_obs

from sdp.encoders.pointnet import PointNetEncoder
from sdp.policies import make_policy
from sdp.policies.dp3 import DP3Config
from sdp.policies.equivariance import OBS_TYPES, action_type
from sdp.so3 import rand_rotation
from sdp.so3.testing import equivariance_error, transform

D64 = torch.float64
TINY = dict(n_points=64, horizon=8, n_action_steps=4, encoder_channels=(16, 32), encoder_out_channels=16,
            state_mlp=(16, 16), unet_dims=(16, 32), time_channels=16, num_inference_steps=4)
SAME_NOISE = (OBS_TYPES, "scalar")  # the noise is not transformed


def build(arms=1, **kw):
    torch.manual_seed(0)
    policy = make_policy("dp3", n_arms=arms, **{**TINY, **kw}).double()
    policy.fit_normalizer(make_batch(b=16, horizon=8, arms=arms))
    return policy.eval()


def train(policy, steps=5, lr=1e-2):
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    policy.train()
    for _ in range(steps):
        opt.zero_grad()
        policy.compute_loss(make_batch(b=8, horizon=8, arms=policy.config.n_arms)).backward()
        opt.step()
    return policy.eval()


def predictor(policy):
    return lambda o, n: policy.predict_action(o, initial_noise=n)["action"]


def test_published_defaults():
    c = DP3Config()
    assert (c.sampler, c.num_inference_steps, c.num_train_timesteps, c.prediction_type) == ("ddim", 10, 100, "sample")
    assert ((c.use_rgb, c.encoder_layer_norm, c.encoder_channels, c.encoder_out_channels)
            == (False, True, (64, 128, 256), 64))
    assert c.state_mlp == (64, 64) and c.unet_dims == (512, 1024, 2048) and c.canonical is False
    assert DP3Config.preset("cpu-small").num_inference_steps == 10


def test_pointnet_is_order_invariant_with_layer_norm():
    torch.manual_seed(0)
    enc = PointNetEncoder(3, (64, 128, 256), 64).double()
    assert sum(isinstance(m, torch.nn.LayerNorm) for m in enc.modules()) == 4
    pts = torch.randn(2, 50, 3, dtype=D64)
    out = enc(pts)
    assert out.shape == (2, 64)
    assert torch.allclose(out, enc(pts[:, torch.randperm(50)]), atol=1e-12)
    with pytest.raises(ValueError, match="points"):
        enc(torch.randn(2, 50, 6, dtype=D64))


def test_xyz_only_colour_is_ignored():
    policy = build()
    obs, noise = make_obs(), torch.randn(2, 8, 1, 10, dtype=D64)
    dark = {**obs, "point_cloud": torch.cat([obs["point_cloud"][..., :3], 0 * obs["point_cloud"][..., 3:]], -1)}
    assert torch.equal(predictor(policy)(obs, noise), predictor(policy)(dark, noise))


def test_dp3_is_not_equivariant():
    policy = train(build())
    args = (make_obs(), torch.randn(2, 8, 1, 10, dtype=D64))
    rot = equivariance_error(predictor(policy), args, SAME_NOISE, action_type, translate=False)["output"]
    trans = equivariance_error(predictor(policy), args, SAME_NOISE, action_type, rotate=False)["output"]
    assert rot > 1e-2 and trans > 1e-3, (rot, trans)


@pytest.mark.parametrize("arms", [1, 2])
def test_canonical_world_actions_are_se3_equivariant_for_the_same_noise(arms):
    policy = train(build(arms, canonical=True))
    args = (make_obs(arms=arms), torch.randn(2, 8, arms, 10, dtype=D64))
    err = equivariance_error(predictor(policy), args, SAME_NOISE, action_type, trials=3)["output"]
    assert err < 1e-10, err  # measured about 1e-15: every input the network sees is invariant


def test_canonical_training_loss_is_se3_invariant():
    policy = build(canonical=True).train()
    batch = make_batch(b=8, horizon=8)
    g = torch.Generator().manual_seed(3)
    R, t = rand_rotation(dtype=D64, generator=g), torch.randn(3, generator=g, dtype=D64)
    moved = transform(batch, {**OBS_TYPES, "action": action_type}, R, t)
    torch.manual_seed(7)
    a = policy.compute_loss(batch)
    torch.manual_seed(7)
    b = policy.compute_loss(moved)
    assert torch.allclose(a, b, rtol=1e-12)
    plain = build().train()
    torch.manual_seed(7)
    c = plain.compute_loss(batch)
    torch.manual_seed(7)
    assert not torch.allclose(c, plain.compute_loss(moved), rtol=1e-3)  # the world-frame DP3 sees a new problem


def test_overfits_a_tiny_batch_to_world_frame_actions():
    torch.manual_seed(0)
    policy = make_policy("dp3", **TINY)
    batch = {k: v.float() for k, v in make_batch(b=4, horizon=8).items()}
    policy.fit_normalizer(batch)
    opt = torch.optim.AdamW(policy.parameters(), lr=3e-3)
    for step in range(150):
        torch.manual_seed(step % 8)
        loss = policy.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    policy.eval()
    obs = {k: v for k, v in batch.items() if k != "action"}
    a = policy.predict_action(obs, generator=torch.Generator().manual_seed(0))["action"]
    err = (a[..., :3] - batch["action"][..., :3]).norm(dim=-1)
    assert err.mean() < 0.03, err.mean()  # metres; the positions themselves are ~0.5 m from the world origin
    assert (a[..., 12] - batch["action"][..., 12]).abs().max() < 0.3
