"""The optimised SDP computes the same function as its unoptimised reference path (issue 7: fast without changing the
function).

:mod:`sdp.policies.reference` routes the encoder and the SDTU through their plain definitions (naive per-target
attention with e3nn's Wigner-D, per-level farthest point sampling, every layer's ``forward`` in the public layout) and
projects the whole SFiLM condition at every denoising step; the default path caches and batches everything it can. In
float64 the two agree to 1e-10 relative: actions, training loss and every parameter's gradient. Several environments'
observations as one batch give the same actions as one at a time.
"""

import functools

import pytest
import torch

from sdp import SDPConfig, SphericalDiffusionPolicy
from sdp.policies import reference
from sdp.so3 import rand_rotation

D64 = torch.float64
SMALL = dict(n_points=64, horizon=8, n_action_steps=4, encoder_channels=(8, 16), encoder_out_channels=8,
             encoder_heads=2, encoder_k=8, unet_dims=(8, 16), time_channels=8, num_inference_steps=4)


def observation(b: int, arms: int, seed: int = 0, n: int = 64) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    xyz = (torch.rand(b, 2, n, 3, generator=g, dtype=D64) - 0.5) * 0.3
    rgb = torch.rand(b, 2, n, 3, generator=g, dtype=D64)
    ee_pos = xyz[:, :, :arms].clone() + 0.05 * torch.randn(b, 2, arms, 3, generator=g, dtype=D64)
    ee_rot = rand_rotation(b, 1, arms, dtype=D64, generator=g).expand(b, 2, arms, 3, 3).clone()
    gripper = 0.08 * torch.rand(b, 2, arms, 1, generator=g, dtype=D64)
    return {"point_cloud": torch.cat([xyz, rgb], -1), "ee_pos": ee_pos, "ee_rot": ee_rot, "gripper": gripper}


def training_batch(b: int, arms: int, horizon: int) -> dict[str, torch.Tensor]:
    obs = observation(b, arms, seed=1)
    steps = torch.linspace(0, 1, horizon, dtype=D64)[None, :, None, None]
    pos = obs["ee_pos"][:, -1:] + steps * 0.05 * torch.randn(b, 1, arms, 3, generator=torch.Generator().manual_seed(2),
                                                              dtype=D64)
    rot = obs["ee_rot"][:, -1:].expand(b, horizon, arms, 3, 3).transpose(-1, -2).flatten(-2)
    grip = torch.where(steps > 0.5, 1.0, -1.0).expand(b, horizon, arms, 1).to(D64)
    return {**obs, "action": torch.cat([pos, rot, grip], -1)}


def policy(arms: int = 1, **kw) -> SphericalDiffusionPolicy:
    torch.manual_seed(0)
    p = SphericalDiffusionPolicy(SDPConfig(n_arms=arms, **{**SMALL, **kw})).double()
    with torch.no_grad():  # move away from the initialisation (some layers start at exact constants)
        for q in p.parameters():
            q.add_(0.1 * torch.randn_like(q))
    p.fit_normalizer(training_batch(16, arms, p.config.horizon))
    return p.eval()


def rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(((a - b).abs().max() / b.abs().max()).detach())


@pytest.mark.parametrize("arms, kw", [(1, {}), (2, {}), (1, {"unet_activation": "gate", "encoder_activation": "gate"}),
                                      (1, {"unet_activation": "separable", "sampler": "ddpm",
                                           "num_inference_steps": 5})])
def test_actions_of_the_fast_path_equal_the_reference_path(arms, kw):
    p = policy(arms, **kw)
    obs = observation(2, arms)
    noise = torch.randn(2, p.config.horizon, arms, 13, dtype=D64)
    fast = p.predict_action(obs, initial_noise=noise, generator=torch.Generator().manual_seed(5))["action"]
    ref = reference.predict_action(p, obs, initial_noise=noise, generator=torch.Generator().manual_seed(5))["action"]
    assert rel_err(fast, ref) < 1e-10, rel_err(fast, ref)


def test_training_loss_and_gradients_of_the_fast_path_equal_the_reference_path():
    p = policy(1).train()
    batch = training_batch(3, 1, p.config.horizon)
    params = [q for q in p.parameters() if q.requires_grad]
    results = []
    for loss_of in (p.compute_loss, functools.partial(reference.compute_loss, p)):
        torch.manual_seed(3)  # same noise and timesteps for both
        loss = loss_of(batch)
        results.append((loss, torch.autograd.grad(loss, params)))
    (loss, grads), (loss_ref, grads_ref) = results
    assert rel_err(loss, loss_ref) < 1e-10
    worst = max(rel_err(g, r) for g, r in zip(grads, grads_ref) if r.abs().max() > 0)
    assert worst < 1e-10, worst


def test_several_environments_as_one_batch_equal_one_at_a_time():
    p = policy(1)
    obs = observation(3, 1, seed=4)
    noise = torch.randn(3, p.config.horizon, 1, 13, dtype=D64)
    together = p.predict_action(obs, initial_noise=noise)["action"]
    for i in range(3):
        alone = p.predict_action({k: v[i: i + 1] for k, v in obs.items()}, initial_noise=noise[i: i + 1])["action"]
        assert rel_err(together[i: i + 1], alone) < 1e-10


def test_the_oracles_live_outside_the_layers_and_the_policy_api():
    """No layer carries a second, reference forward and no policy method takes a ``reference`` flag: the oracles are
    the ``reference`` modules' functions (docs/design.md section 9)."""
    import importlib
    import inspect
    import pkgutil

    import sdp
    from sdp.policies.base import Policy

    found = []
    for info in pkgutil.walk_packages(sdp.__path__, "sdp."):
        if not info.name.startswith(("sdp.so3", "sdp.encoders", "sdp.denoisers", "sdp.policies")):
            continue
        module = importlib.import_module(info.name)
        for name, cls in inspect.getmembers(module, inspect.isclass):
            if issubclass(cls, torch.nn.Module) and cls.__module__ == info.name and "forward_reference" in vars(cls):
                found.append(f"{info.name}.{name}")
            if issubclass(cls, Policy):
                for method in ("compute_loss", "predict_action"):
                    if "reference" in inspect.signature(getattr(cls, method)).parameters:
                        found.append(f"{info.name}.{name}.{method}(reference=)")
    assert not found, found
