"""Contracts every baseline policy (diffpo, dp3, dp3-canonical, equibot, equibot-abs) meets through the shared Policy
API."""

import copy
import json

import pytest
import torch
from policy_fixtures import TINY_BASELINES, make_batch, make_obs

from sdp.policies import POLICIES, load_policy, make_policy, policy_class

D64 = torch.float64
COMMON = dict(n_points=64, horizon=8, n_action_steps=4)
TINY = TINY_BASELINES
VARIANTS = {
    "diffpo": ("diffpo", {}),
    "dp3": ("dp3", {}),
    "dp3-canonical": ("dp3", {"canonical": True}),
    "equibot": ("equibot", {}),
    "equibot-abs": ("equibot", {"relative_actions": False}),
    "equibot-sample-rms": ("equibot", {"position_scale": "rms", "prediction_type": "sample"}),
}


@pytest.mark.parametrize("name", ["diffpo", "dp3", "equibot"])
@pytest.mark.parametrize("prediction_type", ["epsilon", "sample", "v_prediction"])
def test_every_prediction_type_trains(name, prediction_type):
    torch.manual_seed(0)
    policy = make_policy(name, **COMMON, **TINY[name], prediction_type=prediction_type).to(D64)
    policy.fit_normalizer(make_batch(b=16, horizon=8))
    loss = policy.train().compute_loss(make_batch(b=4, horizon=8))
    assert torch.isfinite(loss) and loss > 0
    loss.backward()


def build(variant, arms=1, dtype=D64, **kw):
    name, extra = VARIANTS[variant]
    torch.manual_seed(0)
    policy = make_policy(name, n_arms=arms, **COMMON, **TINY[name], **extra, **kw).to(dtype)
    policy.fit_normalizer({k: v.to(dtype) for k, v in make_batch(b=16, horizon=8, arms=arms).items()})
    return policy.eval()


def train_briefly(policy, steps=3, lr=1e-2):
    arms = policy.config.n_arms
    batch = {k: v.to(policy.dtype) for k, v in make_batch(b=4, horizon=policy.config.horizon, arms=arms).items()}
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    policy.train()
    for _ in range(steps):
        opt.zero_grad()
        loss = policy.compute_loss(batch)
        loss.backward()
        opt.step()
    assert torch.isfinite(loss)
    return policy.eval()


def internal_noise(policy, b=2, seed=1):
    per_arm = 10 if policy.name in ("diffpo", "dp3") else 13
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, policy.config.horizon, policy.config.n_arms, per_arm, generator=g, dtype=policy.dtype)


def test_every_baseline_is_registered():
    for name in ("sdp", "diffpo", "dp3", "equibot"):
        assert name in POLICIES
        assert policy_class(name).name == name


@pytest.mark.parametrize("arms", [1, 2])
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_trains_and_predicts_world_frame_rotations(variant, arms):
    policy = train_briefly(build(variant, arms))
    obs = make_obs(arms=arms)
    a = policy.predict_action(obs)["action"]
    assert a.shape == (2, 8, arms, 13)
    assert torch.isfinite(a).all()
    R = a[..., 3:12].unflatten(-1, (3, 3)).transpose(-1, -2)  # columns r0 r1 r2
    eye = torch.eye(3, dtype=D64).expand_as(R)
    assert torch.allclose(R.transpose(-1, -2) @ R, eye, atol=1e-10)
    assert torch.allclose(torch.linalg.det(R), torch.ones(R.shape[:-2], dtype=D64), atol=1e-10)
    # world frame: every denoising step's clean estimate is clipped to the normalised range (clip_sample), so the
    # positions lie exactly in the region the normaliser maps to [-1, 1], expressed in each policy's own frame
    p, cur, n = a[..., :3], obs["ee_pos"][:, -1:], policy.normalizer
    if variant in ("diffpo", "dp3"):  # per-axis box of the training actions, world coordinates
        lo = n.unnormalize("action_position", -torch.ones(3 * arms, dtype=D64)).unflatten(-1, (arms, 3))
        hi = n.unnormalize("action_position", torch.ones(3 * arms, dtype=D64)).unflatten(-1, (arms, 3))
        assert ((p >= lo - 1e-9) & (p <= hi + 1e-9)).all()
        assert p.norm(dim=-1).min() > 0.1  # the box sits ~0.5 m from the world origin
    elif variant == "dp3-canonical":  # box in the current gripper frame of arm 0
        local = torch.einsum("bhaj,bji->bhai", p - cur[:, :, :1], obs["ee_rot"][:, -1, 0])  # R^T (p - e)
        lo = n.unnormalize("action_position", -torch.ones(3 * arms, dtype=D64)).unflatten(-1, (arms, 3))
        hi = n.unnormalize("action_position", torch.ones(3 * arms, dtype=D64)).unflatten(-1, (arms, 3))
        assert ((local >= lo - 1e-9) & (local <= hi + 1e-9)).all()
    else:  # |p - reference| <= s * bound: the reference is each current gripper (Rel.) or the world origin (Abs.)
        s = n.unnormalize("position", torch.ones(1, dtype=D64)) * n.bound("position")
        ref = torch.zeros_like(cur) if variant == "equibot-abs" else cur
        assert (p - ref).norm(dim=-1).max() <= s + 1e-9


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_save_load_round_trip_gives_identical_actions(variant, tmp_path):
    policy = train_briefly(build(variant))
    obs, noise = make_obs(), internal_noise(policy)
    policy.save_pretrained(tmp_path / "p")
    meta = json.loads((tmp_path / "p" / "config.json").read_text())
    assert meta["policy"] == VARIANTS[variant][0]
    loaded = load_policy(tmp_path / "p").eval()
    assert type(loaded) is type(policy) and loaded.config == policy.config and loaded.dtype == D64
    a = policy.predict_action(obs, initial_noise=noise)["action"]
    b = loaded.predict_action(obs, initial_noise=noise)["action"]
    assert torch.equal(a, b)
    assert bool(loaded.normalizer.fitted)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_compute_loss_does_not_mutate_batch(variant):
    policy = build(variant).train()
    batch = make_batch(horizon=8)
    before = copy.deepcopy(batch)
    policy.compute_loss(batch).backward()
    assert set(batch) == set(before)
    assert all(torch.equal(batch[k], before[k]) for k in batch)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_select_action_queue_in_float32(variant):
    policy = build(variant, dtype=torch.float32)
    obs = {k: v[:, -1].float() for k, v in make_obs().items()}
    policy.reset()
    first = policy.select_action(obs)
    assert first.shape == (2, 1, 13) and first.dtype == torch.float32
    assert len(policy._action_queue) == policy.config.n_action_steps - 1


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_deterministic_given_noise_and_noise_shape_checked(variant):
    policy = build(variant)
    obs, noise = make_obs(), internal_noise(policy)
    a = policy.predict_action(obs, initial_noise=noise)["action"]
    assert torch.equal(a, policy.predict_action(obs, initial_noise=noise)["action"])
    other = policy.predict_action(obs, initial_noise=internal_noise(policy, seed=2))["action"]
    assert not torch.allclose(a, other)  # the noise matters
    with pytest.raises(ValueError, match="initial_noise"):
        policy.predict_action(obs, initial_noise=noise[..., :-1])


@pytest.mark.parametrize("name", ["diffpo", "dp3", "equibot"])
def test_presets_round_trip_and_bad_fields_raise(name):
    cls = policy_class(name).config_class
    for preset in ("paper", "cpu-small"):
        cfg = cls.preset(preset, n_arms=2)
        assert cls.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match="unknown"):
        cls().with_overrides({"unet_dimz": "1"})
    with pytest.raises(ValueError, match="horizon"):
        cls(horizon=10, unet_dims=(16, 32, 64))  # 10 is not divisible by 4
    with pytest.raises(ValueError, match="sampler"):
        cls(sampler="euler")


@pytest.mark.parametrize("variant", ["diffpo", "dp3", "equibot"])
def test_bad_inputs_name_the_key(variant):
    policy = build(variant)
    obs = make_obs()
    with pytest.raises(KeyError, match="ee_rot"):
        policy.predict_action({k: v for k, v in obs.items() if k != "ee_rot"})
    with pytest.raises(ValueError, match="gripper"):
        policy.predict_action({**obs, "gripper": obs["gripper"][..., :0]})


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_roundtrip_returns_the_actions_and_binary_gripper_snaps_them(variant):
    policy = build(variant)
    batch = make_batch(b=4, horizon=8)
    obs = {k: v for k, v in batch.items() if k != "action"}
    action = batch["action"]
    assert torch.allclose(policy.roundtrip_actions(obs, action), action, atol=1e-9)
    action = action.clone()
    action[..., 12] = 0.3 * action[..., 12]  # hesitant commands: binary execution restores the ends of the range
    policy.set_inference({"binary_gripper": True})
    assert torch.allclose(policy.roundtrip_actions(obs, action)[..., 12], batch["action"][..., 12], atol=1e-9)
