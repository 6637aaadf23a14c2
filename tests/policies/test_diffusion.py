"""The shared noise scheduler: forward noising, clipping of the clean-sample estimate, deterministic DDIM."""

import pytest
import torch

from sdp.policies.diffusion import NoiseScheduler, clip_pose13
from sdp.policies.equivariance import noise_type
from sdp.so3.testing import assert_equivariant

D64 = torch.float64


def test_add_noise_and_clip_prediction_are_consistent():
    s = NoiseScheduler()
    x0, eps = torch.randn(5, 16, 1, 13, dtype=D64), torch.randn(5, 16, 1, 13, dtype=D64)
    t = torch.tensor([0, 10, 50, 90, 99])
    xt = s.add_noise(x0, eps, t)
    # the clipped prediction implies exactly the clipped clean sample
    pred = s.clip_prediction(eps, xt, t, clip_pose13)
    abar = s.ddpm.alphas_cumprod.to(D64)[t].reshape(-1, 1, 1, 1)
    implied = (xt - (1 - abar).sqrt() * pred) / abar.sqrt()
    assert torch.allclose(implied, clip_pose13(x0), atol=1e-6)
    # without clipping (identity) the prediction is unchanged
    assert torch.allclose(s.clip_prediction(eps, xt, t, lambda z: z), eps, atol=1e-6)


def test_norm_clip_is_equivariant_and_bounds_every_vector():
    x = 3 * torch.randn(4, 7, 2, 13, dtype=D64)
    assert_equivariant(clip_pose13, (x,), (noise_type,), noise_type)
    y = clip_pose13(x)
    assert y[..., :12].unflatten(-1, (4, 3)).norm(dim=-1).max() <= 1 + 1e-12
    assert y[..., 12].abs().max() <= 1
    small = 0.1 * torch.randn(3, 13, dtype=D64)
    small[:, 12] = small[:, 12].clamp(-1, 1)
    assert torch.equal(clip_pose13(small), small)


def test_clipping_keeps_a_biased_denoiser_in_range():
    """A small constant error in the predicted noise explodes through the first step (abar ~ 2.4e-7) without
    clipping."""
    s = NoiseScheduler()
    noise = torch.randn(2, 16, 1, 13, dtype=D64)

    def biased(x, t):
        return torch.full_like(x, 0.05)  # the true noise is unknown to it: any bias is amplified

    for sampler in ["ddim", "ddpm"]:
        free = s.sample(biased, noise, 8 if sampler == "ddim" else 100, sampler,
                        generator=torch.Generator().manual_seed(0))
        clipped = s.sample(biased, noise, 8 if sampler == "ddim" else 100, sampler, clip=clip_pose13,
                           generator=torch.Generator().manual_seed(0))
        assert free.abs().max() > 10, sampler
        assert clipped.abs().max() < 2, sampler


def test_ddim_is_deterministic_given_the_noise():
    s = NoiseScheduler()
    noise = torch.randn(2, 8, 1, 13, dtype=D64)

    def den(x, t):
        return 0.1 * x

    a = s.sample(den, noise, 8, "ddim", clip=clip_pose13)
    b = s.sample(den, noise.clone(), 8, "ddim", clip=clip_pose13)
    assert torch.equal(a, b)


def test_norm_clip_bounds_positions_by_their_own_limit():
    x = 5 * torch.randn(4, 7, 2, 13, dtype=D64)
    assert_equivariant(lambda v: clip_pose13(v, position_max_norm=3.0), (x,), (noise_type,), noise_type)
    y = clip_pose13(x, position_max_norm=3.0)
    norms = y[..., :12].unflatten(-1, (4, 3)).norm(dim=-1)
    assert norms[..., 0].max() <= 3 + 1e-12 and norms[..., 0].max() > 1.5  # positions up to 3, not to 1
    assert norms[..., 1:].max() <= 1 + 1e-12


@pytest.mark.parametrize("kind", ["epsilon", "sample", "v_prediction"])
def test_every_prediction_type_recovers_the_clean_sample_and_clips_it(kind):
    s = NoiseScheduler(prediction_type=kind)
    x0, eps = 2 * torch.randn(6, 16, 1, 13, dtype=D64), torch.randn(6, 16, 1, 13, dtype=D64)
    t = torch.tensor([0, 10, 40, 70, 90, 99])
    xt = s.add_noise(x0, eps, t)
    target = s.target(x0, eps, t)
    abar = s.ddpm.alphas_cumprod.to(D64)[t].reshape(-1, 1, 1, 1)
    implied = {"epsilon": (xt - (1 - abar).sqrt() * target) / abar.sqrt(), "sample": target,
               "v_prediction": abar.sqrt() * xt - (1 - abar).sqrt() * target}[kind]
    assert torch.allclose(implied[1:], x0[1:], atol=1e-6) if kind == "epsilon" else torch.allclose(implied, x0)
    clipped = s.clip_prediction(target, xt, t, clip_pose13)
    implied_c = {"epsilon": (xt - (1 - abar).sqrt() * clipped) / abar.sqrt(), "sample": clipped,
                 "v_prediction": abar.sqrt() * xt - (1 - abar).sqrt() * clipped}[kind]
    assert torch.allclose(implied_c, clip_pose13(x0), atol=1e-5)


def test_min_snr_weighting_counts_each_sample_by_its_capped_snr_of_the_clean_error():
    s = NoiseScheduler(prediction_type="sample")
    x0, eps = torch.randn(2, 8, 1, 13, dtype=D64), torch.randn(2, 8, 1, 13, dtype=D64)
    t = torch.tensor([5, 95])
    pred = x0 + 0.1
    plain = s.loss(pred, x0, eps, t)
    assert torch.allclose(plain, torch.tensor(0.01, dtype=D64))
    abar = s.ddpm.alphas_cumprod.to(D64)[t]
    snr = abar / (1 - abar)
    assert torch.allclose(s.loss(pred, x0, eps, t, "min_snr", gamma=5.0), 0.01 * snr.clamp(max=5).mean())
    e = NoiseScheduler(prediction_type="epsilon")  # the same clean-sample error weighs the same for epsilon
    xt = e.add_noise(x0, eps, t)
    eps_pred = (xt - abar.sqrt().reshape(-1, 1, 1, 1) * pred) / (1 - abar).sqrt().reshape(-1, 1, 1, 1)
    assert torch.allclose(e.loss(eps_pred, x0, eps, t, "min_snr"), s.loss(pred, x0, eps, t, "min_snr"))
    with pytest.raises(ValueError, match="weighting"):
        s.loss(pred, x0, eps, t, "bogus")


@pytest.mark.parametrize("sampler, steps", [("ddim", n) for n in (1, 3, 8, 10, 100)] +
                         [("ddpm", n) for n in (1, 4, 7, 10, 100)])
def test_timesteps_are_the_steps_the_sampler_visits(sampler, steps):
    s = NoiseScheduler()
    expected = s.timesteps(steps, sampler)
    seen = []

    def den(x, t):
        assert bool((t == t[0]).all())  # one timestep for the whole batch
        seen.append(int(t[0]))
        return 0.1 * x

    s.sample(den, torch.randn(2, 4, 1, 13, dtype=D64), steps, sampler, generator=torch.Generator().manual_seed(0))
    assert tuple(seen) == expected and len(expected) == steps
    assert list(expected) == sorted(set(expected), reverse=True)  # distinct, noisiest first
    assert all(0 <= t < s.num_train_timesteps for t in expected)
    assert s.timesteps(steps, sampler) == expected  # again after sampling


def test_timesteps_leave_the_sampling_state_alone():
    s = NoiseScheduler()
    s.ddim.set_timesteps(4)
    s.ddpm.set_timesteps(5)

    def state():
        return (s.ddim.timesteps.tolist(), s.ddim.num_inference_steps, s.ddpm.timesteps.tolist(),
                s.ddpm.num_inference_steps)

    before = state()
    assert s.timesteps(8, "ddim") != tuple(before[0]) and s.timesteps(100, "ddpm") != tuple(before[2])
    assert state() == before
    with pytest.raises(ValueError, match="unknown sampler"):
        s.timesteps(8, "heun")
    with pytest.raises(ValueError, match="is sampled by"):
        s.timesteps(8, "euler")  # the flow's sampler, not this epsilon scheduler's


def test_flow_noising_target_and_clean_estimate_agree_and_clip():
    s = NoiseScheduler(prediction_type="flow")
    x0, eps = 2 * torch.randn(6, 16, 1, 13, dtype=D64), torch.randn(6, 16, 1, 13, dtype=D64)
    t = torch.tensor([0, 10, 40, 70, 90, 99])
    level = ((t + 1).to(D64) / 100).reshape(-1, 1, 1, 1)
    xt = s.add_noise(x0, eps, t)
    assert torch.allclose(xt, (1 - level) * x0 + level * eps)
    assert torch.equal(s.target(x0, eps, t), eps - x0)
    assert torch.allclose(s.clean_estimate(s.target(x0, eps, t), xt, t), x0, atol=1e-12)
    assert torch.allclose(s.prediction_from_clean(x0, xt, t), eps - x0, atol=1e-12)
    clipped = s.clip_prediction(s.target(x0, eps, t), xt, t, clip_pose13)
    assert torch.allclose(s.clean_estimate(clipped, xt, t), clip_pose13(x0), atol=1e-12)
    with pytest.raises(ValueError, match="min_snr"):
        s.loss(eps, x0, eps, t, "min_snr")


@pytest.mark.parametrize("steps", [1, 2, 3, 4, 8, 100])
def test_euler_steps_of_the_exact_flow_to_one_point_land_on_it(steps):
    """For data that is one point ``x*``, the exact velocity is ``(x - x*) / s``; each Euler step then shrinks
    ``x - x*`` by ``s_next / s``, so any number of steps ends on ``x*`` (up to rounding), visiting the trailing
    timesteps from ``s = 1``."""
    s = NoiseScheduler(prediction_type="flow")
    target = torch.randn(1, 16, 1, 13, dtype=D64)
    seen = []

    def exact(x, t):
        seen.append(int(t[0]))
        return (x - target) / s.flow_level(t, x)

    out = s.sample(exact, torch.randn(3, 16, 1, 13, dtype=D64), steps, "euler")
    assert torch.allclose(out, target.expand_as(out), atol=1e-12)
    assert tuple(seen) == s.timesteps(steps, "euler") and seen[0] == 99 and len(set(seen)) == steps


@pytest.mark.parametrize("kind, sampler", [("flow", "ddim"), ("flow", "ddpm"), ("epsilon", "euler"),
                                           ("v_prediction", "euler")])
def test_flow_and_the_diffusion_samplers_do_not_mix(kind, sampler):
    from sdp.policies import make_policy

    s = NoiseScheduler(prediction_type=kind)
    with pytest.raises(ValueError, match="is sampled by"):
        s.sample(lambda x, t: x, torch.zeros(1, 4, 1, 13), 2, sampler)
    with pytest.raises(ValueError, match=f"sampler '{sampler}' does not sample prediction_type '{kind}'"):
        make_policy("sdp", preset="cpu-small", prediction_type=kind, sampler=sampler)
