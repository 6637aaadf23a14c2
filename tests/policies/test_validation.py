"""Bad inputs to a policy: each raises a clear error that names the key; safe repairs warn and work on a copy."""

import warnings

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from policy_fixtures import make_batch, make_obs, set_value

from sdp import SDPConfig, SphericalDiffusionPolicy
from sdp.so3 import rand_rotation

TINY = dict(n_points=32, horizon=8, n_action_steps=4, encoder_channels=(8, 16), encoder_out_channels=8, encoder_heads=2,
            encoder_k=8, unet_dims=(8, 16), time_channels=8, num_inference_steps=2, encoder_activation="gate",
            unet_activation="gate")


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    p = SphericalDiffusionPolicy(SDPConfig(**TINY)).eval()
    p.fit_normalizer({k: v.float() for k, v in make_batch(b=8, horizon=8, n=32).items()})
    return p


def obs32(**kw):
    return {k: v.float() for k, v in make_obs(n=32, **kw).items()}


def drop(key):
    return lambda o: {k: v for k, v in o.items() if k != key}


def replace(key, fn):
    return lambda o: {**o, key: fn(o[key])}


CASES = [
    ("missing point_cloud", drop("point_cloud"), KeyError, "point_cloud"),
    ("missing ee_pos", drop("ee_pos"), KeyError, "ee_pos"),
    ("missing ee_rot", drop("ee_rot"), KeyError, "ee_rot"),
    ("missing gripper", drop("gripper"), KeyError, "gripper"),
    ("xyz without rgb", replace("point_cloud", lambda x: x[..., :3]), ValueError, "point_cloud"),
    ("two arms given to a one-arm policy", replace("ee_pos", lambda x: x.repeat(1, 1, 2, 1)), ValueError, "ee_pos"),
    ("quaternion instead of matrix",
     replace("ee_rot", lambda x: x[..., 0, :].repeat_interleave(1, -1)[..., :4].contiguous()), ValueError, "ee_rot"),
    ("gripper qpos pair instead of opening", replace("gripper", lambda x: x.repeat(1, 1, 1, 2)), ValueError, "gripper"),
    ("integer tensor", replace("gripper", lambda x: (x * 100).long()), TypeError, "gripper"),
    ("numpy array", replace("ee_pos", lambda x: x.numpy()), TypeError, "ee_pos"),
    ("NaN in ee_pos", set_value("ee_pos", (0, 0, 0, 0), float("nan")), ValueError, "ee_pos"),
    ("inf in point_cloud", set_value("point_cloud", (0, 1, 3, 2), float("inf")), ValueError, "point_cloud"),
    ("NaN in gripper", set_value("gripper", (1, 1, 0, 0), float("nan")), ValueError, "gripper"),
    ("tiny point cloud", replace("point_cloud", lambda x: x[:, :, :8]), ValueError, "point_cloud"),
    ("empty point cloud", replace("point_cloud", lambda x: x[:, :, :0]), ValueError, "point_cloud"),
    ("reflection", replace("ee_rot", lambda x: x * torch.tensor([1.0, 1.0, -1.0])), ValueError, "ee_rot"),
    ("scaled rotation", replace("ee_rot", lambda x: 1.5 * x), ValueError, "ee_rot"),
    ("row-major Euler garbage", replace("ee_rot", lambda x: torch.rand_like(x)), ValueError, "ee_rot"),
    ("one history step for To=2", replace("ee_pos", lambda x: x[:, :1]), ValueError, "ee_pos"),
    ("batch sizes disagree", replace("gripper", lambda x: x[:1]), ValueError, "gripper"),
]


@pytest.mark.parametrize("name,corrupt,error,key", CASES, ids=[c[0] for c in CASES])
def test_bad_observation_raises_naming_the_key(policy, name, corrupt, error, key):
    with pytest.raises(error, match=key):
        policy.predict_action(corrupt(obs32()))


def test_not_a_dict(policy):
    with pytest.raises(TypeError, match="dict"):
        policy.predict_action([obs32()["ee_pos"]])


def test_wrong_noise_shape(policy):
    with pytest.raises(ValueError, match="initial_noise"):
        policy.predict_action(obs32(), initial_noise=torch.zeros(2, 8, 1, 12))


def test_training_batch_with_bad_action(policy):
    batch = {k: v.float() for k, v in make_batch(b=2, horizon=8, n=32).items()}
    with pytest.raises(KeyError, match="action"):
        policy.compute_loss({k: v for k, v in batch.items() if k != "action"})
    with pytest.raises(ValueError, match="action"):
        policy.compute_loss({**batch, "action": batch["action"][:, :4]})
    bad = batch["action"].clone()
    bad[..., 3:12] *= 2
    with pytest.raises(ValueError, match="action"):
        policy.compute_loss({**batch, "action": bad})


def test_select_action_missing_key(policy):
    step = {k: v[:, -1] for k, v in obs32().items() if k != "gripper"}
    policy.reset()
    with pytest.raises(KeyError, match="gripper"):
        policy.select_action(step)


def test_more_points_are_resampled_deterministically_with_a_warning(policy):
    big = {k: v.float() for k, v in make_obs(n=80).items()}
    noise = torch.randn(2, 8, 1, 13)
    with pytest.warns(UserWarning, match="resampling"):
        a = policy.predict_action(big, initial_noise=noise)["action"]
    # a shuffled copy of the same cloud gives the same actions (deterministic, order-free resampling)
    perm = torch.randperm(80)
    shuffled = {**big, "point_cloud": big["point_cloud"][:, :, perm]}
    with pytest.warns(UserWarning):
        b = policy.predict_action(shuffled, initial_noise=noise)["action"]
    assert torch.allclose(a, b, atol=1e-5)


def test_small_rotation_drift_is_repaired_on_a_copy(policy):
    obs = obs32()
    drifted = obs["ee_rot"] + 1e-3 * torch.randn_like(obs["ee_rot"])
    before = drifted.clone()
    noise = torch.randn(2, 8, 1, 13)
    with pytest.warns(UserWarning, match="re-orthonormalised"):
        a = policy.predict_action({**obs, "ee_rot": drifted}, initial_noise=noise)["action"]
    assert torch.equal(drifted, before)  # the caller's tensor is untouched
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # exact rotations pass silently
        policy.predict_action(obs, initial_noise=noise)
    assert torch.isfinite(a).all()


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(0.05, 3.0), shift=st.floats(-5.0, 5.0),
       n=st.integers(16, 64), b=st.integers(1, 3))
def test_valid_random_inputs_never_raise_and_never_give_nan(policy, seed, scale, shift, n, b):
    g = torch.Generator().manual_seed(seed)
    xyz = (torch.rand(b, 2, n, 3, generator=g) - 0.5) * scale + shift
    rgb = torch.rand(b, 2, n, 3, generator=g)
    obs = {
        "point_cloud": torch.cat([xyz, rgb], -1),
        "ee_pos": xyz[:, :, :1] + 0.01 * torch.randn(b, 2, 1, 3, generator=g),
        "ee_rot": rand_rotation(b, 2, 1, generator=g),
        "gripper": torch.rand(b, 2, 1, 1, generator=g) * 0.08,
    }
    a = policy.predict_action(obs, generator=g)["action"]
    assert a.shape == (b, 8, 1, 13) and np.isfinite(a.numpy()).all()
