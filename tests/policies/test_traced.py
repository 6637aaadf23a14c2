"""Traced inference (``jit_inference``, :mod:`sdp.policies._traced`) computes the eager function, and its cache follows
the weights: after a weight change, a ``load_state_dict`` or a new batch size the next call traces again."""

import copy
import logging
import pickle

import pytest
import torch
from policy_fixtures import SMALL_SDP, TINY_BASELINES, make_batch, make_obs

from sdp import SDPConfig, SphericalDiffusionPolicy
from sdp.policies import make_policy


def sdp(arms: int = 1, dtype=torch.float64, **kw) -> SphericalDiffusionPolicy:
    torch.manual_seed(0)
    p = SphericalDiffusionPolicy(SDPConfig(n_arms=arms, **{**SMALL_SDP, **kw})).to(dtype)
    with torch.no_grad():  # away from the initialisation (some layers start at exact constants)
        for q in p.parameters():
            q.add_(0.1 * torch.randn_like(q))
    p.fit_normalizer(make_batch(b=16, horizon=8, arms=arms, dtype=dtype))
    return p.eval()


def actions(p, obs, noise, jit: bool) -> torch.Tensor:
    p.set_inference({"jit_inference": jit})
    return p.predict_action(obs, initial_noise=noise)["action"]


@pytest.mark.parametrize("arms", [1, 2])
@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-12), (torch.float32, 1e-5)])
def test_sdp_traced_actions_equal_eager_actions(arms, dtype, tol):
    p = sdp(arms, dtype)
    obs = {k: v.to(dtype) for k, v in make_obs(b=2, n=64, arms=arms).items()}
    noise = torch.randn(2, 8, arms, 13, dtype=dtype, generator=torch.Generator().manual_seed(3))
    traced, eager = actions(p, obs, noise, True), actions(p, obs, noise, False)
    assert len(p._traces) == 2  # the scene part and the denoising step
    assert (traced - eager).abs().max() <= tol * eager.abs().max()


@pytest.mark.parametrize("arms", [1, 2])
def test_a_trace_recorded_on_one_observation_serves_another(arms):
    """Nothing of the tracing input may be baked into the trace (a Python number taken from a tensor would be)."""
    p = sdp(arms)
    first, second = make_obs(b=2, n=64, arms=arms, seed=0), make_obs(b=2, n=64, arms=arms, seed=5)
    noise = torch.randn(2, 8, arms, 13, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    actions(p, first, noise, True)  # traces on the first observation
    traced = actions(p, second, -noise, True)  # same signature: the same traces, new values
    assert len(p._traces) == 2
    assert torch.allclose(traced, actions(p, second, -noise, False), rtol=0, atol=1e-12)


def test_sdp_trace_follows_weight_changes_and_batch_sizes():
    p = sdp()
    obs, noise = make_obs(b=2, n=64), torch.randn(2, 8, 1, 13, dtype=torch.float64)
    before = actions(p, obs, noise, True)
    with torch.no_grad():  # an optimizer step in place: the version counters move
        for q in p.denoiser.parameters():
            q.mul_(1.05)
    after, eager = actions(p, obs, noise, True), actions(p, obs, noise, False)
    assert (after - before).abs().max() > 1e-6  # the new weights are used ...
    assert torch.allclose(after, eager, rtol=0, atol=1e-12)  # ... exactly as the eager path uses them
    q = sdp()
    q.load_state_dict(p.state_dict())
    assert torch.allclose(actions(q, obs, noise, True), eager, rtol=0, atol=1e-12)
    one = actions(p, {k: v[:1] for k, v in obs.items()}, noise[:1], True)  # another batch size: its own trace
    assert torch.allclose(one, actions(p, {k: v[:1] for k, v in obs.items()}, noise[:1], False), rtol=0, atol=1e-12)


def test_a_frozen_cache_traces_no_new_signature_and_keeps_its_traces():
    p = sdp()
    obs, noise = make_obs(b=2, n=64), torch.randn(2, 8, 1, 13, dtype=torch.float64)
    traced = actions(p, obs, noise, True)
    n = len(p._traces)
    assert n > 0
    p.freeze_traces()
    one = {k: v[:1] for k, v in obs.items()}  # a new signature: runs eagerly, traces nothing
    assert torch.allclose(actions(p, one, noise[:1], True), actions(p, one, noise[:1], False), rtol=0, atol=1e-12)
    assert len(p._traces) == n
    assert torch.equal(actions(p, obs, noise, True), traced)  # the traced signature still uses its trace
    with torch.no_grad():  # new weights invalidate the trace: eager from now on, still the new weights' actions
        for q in p.denoiser.parameters():
            q.mul_(1.05)
    assert torch.allclose(actions(p, obs, noise, True), actions(p, obs, noise, False), rtol=0, atol=1e-12)


def test_tracing_keeps_training_modes_and_copies_start_without_traces():
    p = sdp()
    p.train()
    p.encoder.eval()  # a mixed state must survive tracing
    obs = make_obs(b=1, n=64)
    actions(p, obs, torch.randn(1, 8, 1, 13, dtype=torch.float64), True)
    assert p.training and p.denoiser.training and not p.encoder.training
    assert len(p._traces) == 2
    assert len(copy.deepcopy(p)._traces) == 0
    assert len(pickle.loads(pickle.dumps(p))._traces) == 0


def test_a_failing_trace_falls_back_to_the_eager_function(monkeypatch, caplog):
    p = sdp()
    obs, noise = make_obs(b=1, n=64), torch.randn(1, 8, 1, 13, dtype=torch.float64)
    eager = actions(p, obs, noise, False)

    def broken(*args, **kwargs):
        raise RuntimeError("no tracer here")

    monkeypatch.setattr(torch.jit, "trace", broken)
    with caplog.at_level(logging.WARNING, logger="sdp.policies._traced"):
        got = actions(p, obs, noise, True)
    assert "no tracer here" in caplog.text
    assert torch.equal(got, eager)


@pytest.mark.parametrize("name", ["diffpo", "dp3"])
def test_baseline_traced_actions_equal_eager_actions(name):
    torch.manual_seed(0)
    p = make_policy(name, n_points=64, horizon=8, n_action_steps=4, **TINY_BASELINES[name]).double()
    p.fit_normalizer(make_batch(b=16, horizon=8))
    p.eval()
    obs = make_obs(b=2, n=64)
    noise = torch.randn(2, 8, 1, 10, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    traced, eager = actions(p, obs, noise, True), actions(p, obs, noise, False)
    assert len(p._traces) == 1
    assert (traced - eager).abs().max() <= 1e-12 * eager.abs().max()
    other = make_obs(b=2, n=64, seed=5)  # the trace serves other observations and noise of the same shape
    assert torch.allclose(actions(p, other, -noise, True), actions(p, other, -noise, False), rtol=0, atol=1e-12)
