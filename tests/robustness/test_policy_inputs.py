"""Every registered policy (sdp, diffpo, dp3, equibot) checks its inputs through sdp.policies.validation and never
returns NaN: a policy that skipped the shared checks, or let a broken network's NaN through, fails here."""

import warnings

import pytest
import torch
from policy_fixtures import TINY_BASELINES, make_batch, make_obs, set_value

from sdp.policies import make_policy

COMMON = dict(n_points=32, horizon=8, n_action_steps=4)
TINY = {
    "sdp": dict(encoder_channels=(8, 16), encoder_out_channels=8, encoder_heads=2, encoder_k=8, unet_dims=(8, 16),
                time_channels=8, num_inference_steps=2, encoder_activation="gate", unet_activation="gate"),
    **{name: {**kw, "num_inference_steps": 2} for name, kw in TINY_BASELINES.items()},
}
NAMES = sorted(TINY)


def _obs(n=32, **kw):
    return {k: v.float() for k, v in make_obs(n=n, **kw).items()}


@pytest.fixture(scope="module", params=NAMES)
def policy(request):
    torch.manual_seed(0)
    p = make_policy(request.param, **COMMON, **TINY[request.param])
    p.fit_normalizer({k: v.float() for k, v in make_batch(b=8, horizon=8, n=32).items()})
    return p.eval()


CASES = [
    ("missing point_cloud", lambda o: {k: v for k, v in o.items() if k != "point_cloud"}, KeyError, "point_cloud"),
    ("missing ee_rot", lambda o: {k: v for k, v in o.items() if k != "ee_rot"}, KeyError, "ee_rot"),
    ("NaN in ee_pos", set_value("ee_pos", (0, 1, 0, 2), float("nan")), ValueError, "ee_pos"),
    ("inf in point_cloud", set_value("point_cloud", (1, 0, 5, 0), float("inf")), ValueError, "point_cloud"),
    ("NaN in gripper", set_value("gripper", (0, 0, 0, 0), float("nan")), ValueError, "gripper"),
    ("xyz only", lambda o: {**o, "point_cloud": o["point_cloud"][..., :3]}, ValueError, "point_cloud"),
    ("two arms for one", lambda o: {**o, "ee_pos": o["ee_pos"].repeat(1, 1, 2, 1)}, ValueError, "ee_pos"),
    ("reflection", lambda o: {**o, "ee_rot": -o["ee_rot"]}, ValueError, "ee_rot"),
    ("not a rotation", lambda o: {**o, "ee_rot": 2.0 * o["ee_rot"]}, ValueError, "ee_rot"),
    ("eight points", lambda o: {**o, "point_cloud": o["point_cloud"][:, :, :8]}, ValueError, "point_cloud"),
    ("integer gripper", lambda o: {**o, "gripper": (100 * o["gripper"]).long()}, TypeError, "gripper"),
    ("numpy array", lambda o: {**o, "ee_pos": o["ee_pos"].numpy()}, TypeError, "ee_pos"),
]


@pytest.mark.parametrize("case,corrupt,error,key", CASES, ids=[c[0] for c in CASES])
def test_every_policy_refuses_bad_observations(policy, case, corrupt, error, key):
    with pytest.raises(error, match=key):
        policy.predict_action(corrupt(_obs()))


def test_every_policy_refuses_bad_training_batches(policy):
    batch = {k: v.float() for k, v in make_batch(b=2, horizon=8, n=32).items()}
    bad = batch["action"].clone()
    bad[0, 3, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="'action' contains NaN"):
        policy.compute_loss({**batch, "action": bad})
    with pytest.raises(KeyError, match="action"):
        policy.compute_loss({k: v for k, v in batch.items() if k != "action"})
    assert torch.isfinite(policy.compute_loss(batch))


def test_every_policy_resamples_extra_points_and_repairs_drift_on_a_copy(policy):
    obs = _obs(n=80)
    drifted = obs["ee_rot"] + 1e-4 * torch.randn_like(obs["ee_rot"])
    before = drifted.clone()
    with pytest.warns(UserWarning) as record:
        a = policy.predict_action({**obs, "ee_rot": drifted}, generator=torch.Generator().manual_seed(0))["action"]
    text = " ".join(str(w.message) for w in record)
    assert "resampling" in text and "re-orthonormalised" in text
    assert torch.equal(drifted, before) and torch.isfinite(a).all()


def _broken(policy):
    """A copy of ``policy`` whose weights are all NaN (a diverged checkpoint)."""
    broken = make_policy(policy.name, **COMMON, **TINY[policy.name])
    broken.load_state_dict(policy.state_dict())
    with torch.no_grad():
        for p in broken.parameters():
            p.fill_(float("nan"))
    return broken.eval()


def test_every_policy_never_returns_nan(policy):
    broken = _broken(policy)
    with pytest.raises((FloatingPointError, RuntimeError)):
        broken.predict_action(_obs())
    broken.reset()
    with pytest.raises((FloatingPointError, RuntimeError)):
        broken.select_action({k: v[:, -1] for k, v in _obs().items()})


def test_every_policy_raises_floating_point_error_for_a_nan_network(policy):
    with pytest.raises(FloatingPointError, match="NaN"):
        _broken(policy).predict_action(_obs())


@pytest.mark.parametrize("seed", range(4))
def test_valid_inputs_far_from_the_training_data_give_finite_actions(policy, seed):
    g = torch.Generator().manual_seed(seed)
    scale, shift = [(0.05, 0.0), (3.0, 5.0), (0.3, -4.0), (1.0, 40.0)][seed]
    obs = _obs(n=32, b=3, seed=seed)
    obs["point_cloud"][..., :3] = obs["point_cloud"][..., :3] * scale + shift
    obs["ee_pos"] = obs["ee_pos"] * scale + shift
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # valid inputs pass without repairs
        a = policy.predict_action(obs, generator=g)["action"]
    assert a.shape == (3, 8, 1, 13) and torch.isfinite(a).all()
    R = a[..., 3:12].unflatten(-1, (3, 3)).transpose(-1, -2)
    assert torch.allclose(torch.linalg.det(R), torch.ones(R.shape[:-2]), atol=1e-4)
