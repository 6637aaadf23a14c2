"""Real-time chunking (sdp.policies.guidance): the soft mask, the scheduler's clean-estimate conversions, equivariance
of the guided sampler (float64, single arm and bimanual), and that a guide pulls the chunk onto the committed plan."""

import pytest
import torch
from policy_fixtures import TINY_BASELINES, make_batch, make_obs

from sdp import SDPConfig, SphericalDiffusionPolicy
from sdp.policies import make_policy
from sdp.policies.diffusion import PREDICTION_TYPES, NoiseScheduler
from sdp.policies.equivariance import OBS_TYPES, action_type, noise_type
from sdp.policies.guidance import PrefixGuide, prefix_weights
from sdp.so3.testing import equivariance_error

D64 = torch.float64


def build_sdp(tiny_sdp_kwargs, arms=1, **kw):
    torch.manual_seed(0)
    cfg = SDPConfig(n_arms=arms, encoder_activation="gate", unet_activation="gate", **{**tiny_sdp_kwargs, **kw})
    policy = SphericalDiffusionPolicy(cfg).double().eval()
    policy.fit_normalizer(make_batch(b=16, horizon=cfg.horizon, arms=arms))
    return policy


def plan_for(policy, obs, seed=0):
    """A plausible previous plan: a training chunk for these observations (make_batch draws the same ones)."""
    batch = make_batch(b=obs["ee_pos"].shape[0], horizon=policy.config.horizon, arms=policy.config.n_arms, seed=seed)
    return batch["action"]


def noise_for(policy, b=2, width=13):
    shape = (b, policy.config.horizon, policy.config.n_arms, width)
    return torch.randn(shape, generator=torch.Generator().manual_seed(3), dtype=D64)


def test_prefix_weights_freeze_then_decay_then_stop():
    w = prefix_weights(16, 3, 9, dtype=D64)
    assert w.shape == (16,)
    assert torch.equal(w[:3], torch.ones(3, dtype=D64))
    assert torch.equal(w[9:], torch.zeros(7, dtype=D64))
    decay = w[3:9]
    assert bool((decay > 0).all() and (decay < 1).all())
    assert bool((decay[1:] < decay[:-1]).all())  # strictly decreasing over the overlap
    assert torch.equal(prefix_weights(8, 0, 0), torch.zeros(8))
    with pytest.raises(ValueError, match="frozen <= overlap"):
        prefix_weights(8, 5, 3)


@pytest.mark.parametrize("prediction_type", PREDICTION_TYPES)
def test_clean_estimate_and_prediction_from_clean_are_inverse(prediction_type):
    s = NoiseScheduler(prediction_type=prediction_type)
    g = torch.Generator().manual_seed(0)
    x, pred = torch.randn(5, 8, 13, generator=g, dtype=D64), torch.randn(5, 8, 13, generator=g, dtype=D64)
    t = torch.tensor([0, 10, 50, 90, 99])
    x0 = s.clean_estimate(pred, x, t)
    torch.testing.assert_close(s.prediction_from_clean(x0, x, t), pred, rtol=1e-9, atol=1e-9)
    # clip_prediction is the round trip through a clip: with the identity clip it returns the prediction
    torch.testing.assert_close(s.clip_prediction(pred, x, t, lambda v: v), pred, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("arms", [1, 2])
@pytest.mark.parametrize("method", ["guided", "replace"])
def test_guided_sampler_keeps_exact_se3_equivariance(tiny_sdp_kwargs, arms, method):
    policy = build_sdp(tiny_sdp_kwargs, arms)
    obs = make_obs(arms=arms)
    weights = prefix_weights(policy.config.horizon, 3, 6, dtype=D64)

    def predict(obs, noise, plan):
        guide = PrefixGuide(plan, weights, method=method)
        return policy.predict_action(obs, initial_noise=noise, guide=guide)["action"]

    errs = equivariance_error(predict, (obs, noise_for(policy), plan_for(policy, obs)),
                              (OBS_TYPES, noise_type, action_type), action_type, trials=2)
    assert errs["output"] < 1e-9, errs  # the target for the guided sampler


def _frozen_gap(policy, obs, plan, weights, method=None):
    guide = None if method is None else PrefixGuide(plan, weights, method=method)
    action = policy.predict_action(obs, initial_noise=noise_for(policy), guide=guide)["action"]
    frozen = weights == 1
    return (action[:, frozen] - plan[:, frozen]).abs().mean().item()


def test_a_guide_pulls_the_frozen_steps_onto_the_plan(tiny_sdp_kwargs):
    policy = build_sdp(tiny_sdp_kwargs)
    obs = make_obs()
    plan = plan_for(policy, obs)
    weights = prefix_weights(policy.config.horizon, 4, 6, dtype=D64)
    free = _frozen_gap(policy, obs, plan, weights)
    assert free > 1e-1  # an untrained policy does not happen to agree with the plan
    assert _frozen_gap(policy, obs, plan, weights, "replace") < 1e-6  # replaced at the last (clean) step
    # the Jacobian of an untrained denoiser is far from the identity, so the guided pull is partial at 4 steps
    # (measured: a tenth of the free gap)
    assert _frozen_gap(policy, obs, plan, weights, "guided") < 0.3 * free


@pytest.mark.parametrize("method", ["guided", "replace"])
def test_a_guide_of_zero_weight_changes_nothing(tiny_sdp_kwargs, method):
    policy = build_sdp(tiny_sdp_kwargs)
    obs = make_obs()
    noise = noise_for(policy)
    plain = policy.predict_action(obs, initial_noise=noise)["action"]
    guide = PrefixGuide(plan_for(policy, obs), torch.zeros(policy.config.horizon, dtype=D64), method=method)
    torch.testing.assert_close(policy.predict_action(obs, initial_noise=noise, guide=guide)["action"], plain,
                               rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name, width", [("diffpo", 10), ("dp3", 10), ("equibot", 13)])
def test_baselines_take_a_guide(name, width):
    torch.manual_seed(0)
    policy = make_policy(name, n_points=64, horizon=8, n_action_steps=4, **TINY_BASELINES[name]).double().eval()
    policy.fit_normalizer(make_batch(b=16, horizon=8))
    obs = make_obs()
    plan = plan_for(policy, obs)
    weights = prefix_weights(8, 4, 6, dtype=D64)
    noise = noise_for(policy, width=width)
    guide = PrefixGuide(plan, weights, method="replace")
    action = policy.predict_action(obs, initial_noise=noise, guide=guide)["action"]
    torch.testing.assert_close(action[:, :4], plan[:, :4], rtol=1e-6, atol=1e-6)
    plain = policy.predict_action(obs, initial_noise=noise)["action"]
    assert (plain[:, :4] - plan[:, :4]).abs().max() > 1e-2


@pytest.mark.parametrize("edit, message", [
    (lambda g: PrefixGuide(g.actions[:, :4], g.weights), r"guide.actions must have shape \(2, 8, 1, 13\)"),
    (lambda g: PrefixGuide(g.actions, g.weights[:5]), r"guide.weights must have shape \(8,\) or \(2, 8\)"),
    (lambda g: PrefixGuide(g.actions, g.weights * 2), r"guide.weights must lie in \[0, 1\]"),
    (lambda g: PrefixGuide(g.actions, g.weights, method="ensemble"), "guide.method must be one of"),
    (lambda g: PrefixGuide(g.actions, g.weights, max_weight=0.0), "guide.max_weight must be a positive number"),
    (lambda g: PrefixGuide(g.actions * float("nan"), g.weights), "guide.actions must be finite"),
])
def test_bad_guides_name_the_field(tiny_sdp_kwargs, edit, message):
    policy = build_sdp(tiny_sdp_kwargs)
    obs = make_obs()
    good = PrefixGuide(plan_for(policy, obs), prefix_weights(8, 2, 4, dtype=D64))
    with pytest.raises(ValueError, match=message):
        policy.predict_action(obs, guide=edit(good))
