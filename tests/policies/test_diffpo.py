"""DiffPo-C: the 1-D conditional U-net, per-axis min-max normalisation, x0 clipping, and (correctly) no equivariance."""

import pytest
import torch
from policy_fixtures import make_batch, make_obs

from sdp.denoisers.unet1d import ConditionalUnet1D
from sdp.policies import make_policy
from sdp.policies.diffpo import DiffPoConfig, clip_prediction
from sdp.policies.diffusion import NoiseScheduler
from sdp.policies.equivariance import OBS_TYPES, action_type
from sdp.so3.testing import equivariance_error

D64 = torch.float64
TINY = dict(n_points=64, horizon=8, n_action_steps=4, encoder_channels=(16, 32), encoder_out_channels=16,
            unet_dims=(16, 32), time_channels=16, sampler="ddim", num_inference_steps=4)


def build(**kw):
    torch.manual_seed(0)
    policy = make_policy("diffpo", **{**TINY, **kw}).double()
    policy.fit_normalizer(make_batch(b=16, horizon=8))
    return policy.eval()


def test_unet_shapes_and_that_condition_and_step_matter():
    torch.manual_seed(0)
    net = ConditionalUnet1D(10, 12, down_dims=(16, 32, 64), time_channels=8).double()
    x, c = torch.randn(3, 16, 10, dtype=D64), torch.randn(3, 12, dtype=D64)
    t = torch.tensor([0, 50, 99])
    y = net(x, t, c)
    assert y.shape == x.shape
    assert not torch.allclose(y, net(x, t, c + 1.0))  # FiLM by the global condition
    assert not torch.allclose(y, net(x, t.flip(0), c))  # and by the diffusion step
    with pytest.raises(ValueError, match="divisible"):
        net(torch.randn(3, 10, 10, dtype=D64), t, c)
    with pytest.raises(ValueError, match="global_cond"):
        net(x, t, c[:, :5])


def test_unet_published_widths_are_an_option():
    net = ConditionalUnet1D(10, 276, down_dims=(256, 512, 1024), time_channels=128)
    n = sum(p.numel() for p in net.parameters())
    assert 60e6 < n < 75e6, n  # Diffusion Policy's CNN at 256/512/1024 is about 65 M parameters
    assert DiffPoConfig().unet_dims == (256, 512, 1024) and DiffPoConfig().sampler == "ddpm"
    assert DiffPoConfig().num_inference_steps == 100


def test_min_max_normalisation_is_per_axis():
    policy = build()
    batch = make_batch(b=16, horizon=8)
    assert policy.normalizer.kinds["action_position"] == ("minmax", 3)
    z = policy.normalizer.normalize("action_position", batch["action"][..., :3].flatten(-2)).reshape(-1, 3)
    assert torch.allclose(z.min(0).values, -torch.ones(3, dtype=D64))
    assert torch.allclose(z.max(0).values, torch.ones(3, dtype=D64))  # each axis reaches +-1 on its own


@pytest.mark.parametrize("trained", [False, True])
def test_is_not_equivariant(trained):
    policy = build()
    if trained:
        opt = torch.optim.Adam(policy.parameters(), lr=1e-2)
        for _ in range(5):
            opt.zero_grad()
            policy.compute_loss(make_batch(b=8, horizon=8)).backward()
            opt.step()
        policy.eval()
    obs = make_obs()
    noise = torch.randn(2, 8, 1, 10, dtype=D64)

    def predict(o, n):
        return policy.predict_action(o, initial_noise=n)["action"]

    # same noise on both sides: a non-equivariant policy has no natural action on its internal noise
    rot = equivariance_error(predict, (obs, noise), (OBS_TYPES, "scalar"), action_type, translate=False)["output"]
    trans = equivariance_error(predict, (obs, noise), (OBS_TYPES, "scalar"), action_type, rotate=False)["output"]
    assert rot > 1e-2, rot
    assert trans > 1e-3, trans


def test_colour_reaches_the_policy():
    policy = build()
    obs, noise = make_obs(), torch.randn(2, 8, 1, 10, dtype=D64)
    dark = {**obs, "point_cloud": torch.cat([obs["point_cloud"][..., :3], 0 * obs["point_cloud"][..., 3:]], -1)}
    a = policy.predict_action(obs, initial_noise=noise)["action"]
    assert not torch.allclose(a, policy.predict_action(dark, initial_noise=noise)["action"])


@pytest.mark.parametrize("prediction_type", ["epsilon", "sample"])
def test_clip_prediction_clips_the_clean_estimate_and_keeps_it_in_range(prediction_type):
    sched = NoiseScheduler(100, "squaredcos_cap_v2", prediction_type)
    g = torch.Generator().manual_seed(0)
    x0 = torch.rand(4, 8, 10, generator=g, dtype=D64) * 1.8 - 0.9  # inside [-1, 1]
    eps = torch.randn(4, 8, 10, generator=g, dtype=D64)
    t = torch.tensor([99, 70, 30, 0])
    x = sched.add_noise(x0, eps, t)
    exact = eps if prediction_type == "epsilon" else x0
    clip = lambda y: y.clamp(-1, 1)  # noqa: E731
    assert torch.allclose(clip_prediction(sched, exact, x, t, clip), exact, atol=1e-6)  # in range: unchanged
    wrong = exact + 0.05 * torch.randn(4, 8, 10, generator=g, dtype=D64)
    fixed = clip_prediction(sched, wrong, x, t, clip)
    abar = sched.ddpm.alphas_cumprod.to(D64)[t][:, None, None]
    implied = fixed if prediction_type == "sample" else (x - (1 - abar).sqrt() * fixed) / abar.sqrt()
    assert implied.abs().max() <= 1 + 1e-6
    if prediction_type == "epsilon":  # at t = 99 an unclipped epsilon error of 0.05 implies x0 far outside [-1, 1]
        raw = (x - (1 - abar).sqrt() * wrong) / abar.sqrt()
        assert raw[0].abs().max() > 10


def test_degenerate_six_d_rotation_still_gives_a_rotation():
    policy = build()
    x = torch.zeros(1, 8, 1, 10, dtype=D64)
    x[..., 3:6] = torch.tensor([1.0, -1.0, -1.0], dtype=D64)
    x[..., 6:9] = torch.tensor([1.0, -1.0, -1.0], dtype=D64)  # parallel columns (both clipped to one corner)
    zero, eye = torch.zeros(1, 3, dtype=D64), torch.eye(3, dtype=D64)[None]
    R = policy._to_world(x, zero, eye)[..., 3:12].unflatten(-1, (3, 3)).transpose(-1, -2)
    assert torch.allclose(R.transpose(-1, -2) @ R, torch.eye(3, dtype=D64).expand_as(R), atol=1e-10)
    assert torch.allclose(torch.linalg.det(R), torch.ones(R.shape[:-2], dtype=D64), atol=1e-10)
