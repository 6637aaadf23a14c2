"""SphericalDiffusionPolicy: end-to-end SE(3) equivariance, training signal, save/load, API contracts."""

import copy

import pytest
import torch
from policy_fixtures import make_batch, make_obs

from sdp import SDPConfig, SphericalDiffusionPolicy
from sdp.policies import load_policy, make_policy
from sdp.policies.equivariance import assert_policy_equivariant, policy_equivariance_error

D64 = torch.float64


def build(tiny_sdp_kwargs, arms=1, activation="gate", **kw):
    torch.manual_seed(0)
    cfg = SDPConfig(n_arms=arms, encoder_activation=activation, unet_activation=activation, **{**tiny_sdp_kwargs, **kw})
    policy = SphericalDiffusionPolicy(cfg).double().eval()
    policy.fit_normalizer(make_batch(b=16, horizon=cfg.horizon, arms=arms))
    return policy


def train_briefly(policy, steps=3):
    opt = torch.optim.Adam(policy.parameters(), lr=1e-2)
    batch = make_batch(b=4, horizon=policy.config.horizon, arms=policy.config.n_arms)
    policy.train()
    for _ in range(steps):
        opt.zero_grad()
        policy.compute_loss(batch).backward()
        opt.step()
    return policy.eval()


def noise_for(policy, b=2):
    return torch.randn(b, policy.config.horizon, policy.config.n_arms, 13, dtype=D64)


@pytest.mark.parametrize("arms", [1, 2])
@pytest.mark.parametrize("trained", [False, True])
def test_exact_se3_equivariance_with_gate_activation(tiny_sdp_kwargs, arms, trained):
    policy = build(tiny_sdp_kwargs, arms)
    if trained:
        train_briefly(policy)
    obs = make_obs(arms=arms)
    err = assert_policy_equivariant(policy, obs, noise_for(policy), tol=1e-6)
    assert err < 1e-9, err  # measured about 1e-12 in float64


@pytest.mark.parametrize("arms", [1, 2])
def test_s2_activation_equivariance_error_is_bounded(tiny_sdp_kwargs, arms):
    policy = train_briefly(build(tiny_sdp_kwargs, arms, activation="s2", encoder_s2_res=(16, 32), unet_s2_res=(16, 32)))
    err = policy_equivariance_error(policy, make_obs(arms=arms), noise_for(policy))
    assert err < 1e-5, err


def test_translation_invariance_is_exact_with_s2_grid(tiny_sdp_kwargs):
    policy = build(tiny_sdp_kwargs, 2, activation="s2", encoder_s2_res=(8, 16), unet_s2_res=(8, 16))
    err = policy_equivariance_error(policy, make_obs(arms=2), noise_for(policy), rotate=False)
    assert err < 1e-12, err


def test_absolute_action_ablation_is_rotation_equivariant_not_translation(tiny_sdp_kwargs):
    policy = build(tiny_sdp_kwargs, relative_actions=False)
    obs, noise = make_obs(), noise_for(policy)
    assert policy_equivariance_error(policy, obs, noise, translate=False) < 1e-9
    assert policy_equivariance_error(policy, obs, noise, rotate=False) > 1e-4


def test_actions_are_world_frame_rotations(tiny_sdp_kwargs):
    policy = build(tiny_sdp_kwargs, 2)
    a = policy.predict_action(make_obs(arms=2))["action"]
    assert a.shape == (2, 8, 2, 13)
    R = a[..., 3:12].unflatten(-1, (3, 3)).transpose(-1, -2)
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=D64).expand_as(R), atol=1e-10)
    assert torch.allclose(torch.linalg.det(R), torch.ones(R.shape[:-2], dtype=D64), atol=1e-10)


def test_compute_loss_does_not_mutate_batch(tiny_sdp_kwargs):
    policy = build(tiny_sdp_kwargs)
    batch = make_batch(horizon=8)
    before = copy.deepcopy(batch)
    policy.compute_loss(batch).backward()
    assert all(torch.equal(batch[k], before[k]) for k in batch)


def test_tiny_overfit_loss_falls_tenfold(tiny_sdp_kwargs):
    torch.manual_seed(0)
    cfg = SDPConfig(**{**tiny_sdp_kwargs, "encoder_activation": "gate", "unet_activation": "gate"})
    policy = SphericalDiffusionPolicy(cfg)
    batch = {k: v.float() for k, v in make_batch(b=4, horizon=8).items()}
    policy.fit_normalizer(batch)
    opt = torch.optim.AdamW(policy.parameters(), lr=3e-3)
    losses = []
    for step in range(300):
        torch.manual_seed(step % 4)  # a handful of fixed noise draws and timesteps, so the target is learnable
        loss = policy.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    first, last = sum(losses[:8]) / 8, sum(losses[-8:]) / 8
    assert last < first / 10, (first, last)


def test_save_load_round_trip_gives_identical_actions(tiny_sdp_kwargs, tmp_path):
    policy = train_briefly(build(tiny_sdp_kwargs, 2))
    obs, noise = make_obs(arms=2), noise_for(policy)
    policy.save_pretrained(tmp_path / "p")
    loaded = load_policy(tmp_path / "p").double().eval()
    assert loaded.config == policy.config
    a = policy.predict_action(obs, initial_noise=noise)["action"]
    b = loaded.predict_action(obs, initial_noise=noise)["action"]
    assert torch.equal(a, b)
    assert bool(loaded.normalizer.fitted)


def test_presets_and_config_json_round_trip():
    for name in ["paper", "cpu-small"]:
        cfg = SDPConfig.preset(name, n_arms=2)
        assert SDPConfig.from_dict(cfg.to_dict()) == cfg
    assert SDPConfig.preset("paper").unet_dims == (200, 400, 800)
    assert SDPConfig.preset("paper").encoder_channels == (16, 32, 64, 128, 256)
    with pytest.raises(ValueError, match="unknown preset"):
        SDPConfig.preset("huge")
    with pytest.raises(ValueError, match="unknown SDPConfig keys"):
        SDPConfig().with_overrides({"unet_dimz": "1"})
    assert SDPConfig().with_overrides({"unet_dims": "16,32", "sampler": "ddpm"}).unet_dims == (16, 32)


def test_make_policy_and_select_action_queue(tiny_sdp_kwargs):
    policy = make_policy("sdp", **tiny_sdp_kwargs).eval()
    policy.fit_normalizer({k: v.float() for k, v in make_batch(b=8, horizon=8).items()})
    obs = {k: v[:, -1].float() for k, v in make_obs().items()}
    policy.reset()
    first = policy.select_action(obs)
    assert first.shape == (2, 1, 13)
    assert len(policy._action_queue) == policy.config.n_action_steps - 1


def test_bad_inputs_name_the_key(tiny_sdp_kwargs):
    policy = build(tiny_sdp_kwargs)
    obs = make_obs()
    with pytest.raises(KeyError, match="ee_rot"):
        policy.predict_action({k: v for k, v in obs.items() if k != "ee_rot"})
    with pytest.raises(ValueError, match="gripper"):
        policy.predict_action({**obs, "gripper": obs["gripper"][..., :0]})
    with pytest.raises(ValueError, match="point_cloud.*NaN"):
        bad = obs["point_cloud"].clone()
        bad[0, 0, 0, 0] = float("nan")
        policy.predict_action({**obs, "point_cloud": bad})


PREDICT_THEN_TRAIN = """
import sys, torch
sys.path.insert(0, {fixtures!r})
from policy_fixtures import make_batch, make_obs
from sdp import SDPConfig, SphericalDiffusionPolicy
cfg = SDPConfig(encoder_activation="s2", unet_activation="s2", **{kwargs!r})
policy = SphericalDiffusionPolicy(cfg)
policy.fit_normalizer(make_batch(b=16, horizon=cfg.horizon, arms=1, dtype=torch.float32))
policy.eval().predict_action(make_obs(arms=1, dtype=torch.float32))  # first use of every constant cache
policy.train().compute_loss(make_batch(b=4, horizon=cfg.horizon, arms=1, dtype=torch.float32)).backward()
print("ok")
"""


def test_training_after_a_first_prediction_in_a_fresh_process(tiny_sdp_kwargs):
    """Constants cached while predicting (under inference mode) stay usable by autograd: a fresh process, so the
    process-wide caches are built by the prediction."""
    import subprocess
    import sys
    from pathlib import Path

    code = PREDICT_THEN_TRAIN.format(fixtures=str(Path(__file__).parent), kwargs=tiny_sdp_kwargs)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr[-3000:]


@pytest.mark.parametrize("arms", [1, 2])
@pytest.mark.parametrize("options", [dict(position_scale="rms"), dict(prediction_type="sample"),
                                     dict(time_gain=True),
                                     dict(prediction_type="v_prediction", loss_weighting="min_snr"),
                                     dict(position_scale="rms", prediction_type="sample", binary_gripper=True),
                                     # the cpu-small recipe
                                     dict(position_scale="rms", prediction_type="v_prediction"),
                                     # rectified flow, four Euler steps
                                     dict(position_scale="rms", prediction_type="flow", sampler="euler",
                                          num_inference_steps=4)])
def test_recipe_options_keep_exact_se3_equivariance(tiny_sdp_kwargs, arms, options):
    policy = train_briefly(build(tiny_sdp_kwargs, arms, **options))
    err = assert_policy_equivariant(policy, make_obs(arms=arms), noise_for(policy), tol=1e-6)
    assert err < 1e-9, err


def test_rms_position_scale_spreads_positions_and_clips_to_the_data_range(tiny_sdp_kwargs):
    batch = make_batch(b=16, horizon=8)
    plain, rms = build(tiny_sdp_kwargs), build(tiny_sdp_kwargs, position_scale="rms")
    s_max, s_rms = float(plain.normalizer.position__scale), float(rms.normalizer.position__scale)
    assert s_rms < s_max
    assert plain.normalizer.bound("position") == pytest.approx(1.0)
    assert rms.normalizer.bound("position") == pytest.approx(s_max / s_rms, rel=1e-6)
    x = rms._to_internal(batch["action"], batch["ee_pos"][:, -1])
    assert torch.equal(rms._clip(x)[..., :3], x[..., :3])  # the data itself is inside the clip
    far = x.clone()
    far[..., :3] *= 10
    assert rms._clip(far)[..., :3].norm(dim=-1).max() <= rms.normalizer.bound("position") + 1e-9


def test_sample_prediction_trains_towards_the_clean_chunk(tiny_sdp_kwargs):
    policy = build(tiny_sdp_kwargs, prediction_type="sample")
    assert policy.scheduler.prediction_type == "sample"
    batch = make_batch(b=4, horizon=8)
    policy.train()
    opt = torch.optim.Adam(policy.parameters(), lr=1e-2)
    first = None
    for _ in range(30):
        opt.zero_grad()
        loss = policy.compute_loss(batch)
        loss.backward()
        opt.step()
        first = first or loss.item()
    assert loss.item() < 0.5 * first


@pytest.mark.parametrize("arms", [1, 2])
def test_roundtrip_returns_the_actions_and_binary_gripper_snaps_them(tiny_sdp_kwargs, arms):
    batch = make_batch(b=4, horizon=8, arms=arms)
    obs = {k: v for k, v in batch.items() if k != "action"}
    action = batch["action"].clone()
    action[..., 12] = torch.linspace(-0.9, 0.9, action[..., 12].numel(), dtype=D64).reshape(action[..., 12].shape)
    policy = build(tiny_sdp_kwargs, arms, position_scale="rms")
    assert torch.allclose(policy.roundtrip_actions(obs, action), action, atol=1e-9)
    policy.set_inference({"binary_gripper": "true"})
    out = policy.roundtrip_actions(obs, action)
    assert torch.allclose(out[..., :12], action[..., :12], atol=1e-9)
    lo, hi = batch["action"][..., 12].min(), batch["action"][..., 12].max()  # the training range of the command
    mid = (lo + hi) / 2
    assert torch.equal(out[..., 12], torch.where(action[..., 12] > mid, hi, lo))


def test_noise_samples_encode_once_and_average_the_loss(tiny_sdp_kwargs):
    """S noise draws per window equal the loss of the batch with every window repeated S times (same random draws)."""
    batch = make_batch(b=3, horizon=8)
    many = build(tiny_sdp_kwargs, noise_samples=4)
    one = build(tiny_sdp_kwargs)
    one.load_state_dict(many.state_dict())
    calls = []
    many.encoder.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
    torch.manual_seed(5)
    a = many.compute_loss(batch)
    torch.manual_seed(5)
    b = one.compute_loss({k: v.repeat_interleave(4, dim=0) for k, v in batch.items()})
    assert calls == [3]  # the encoder saw the 3 windows once
    assert torch.allclose(a, b, atol=1e-10)


@pytest.mark.parametrize("arms", [1, 2])
def test_activation_checkpointing_gives_the_same_loss_and_gradients(tiny_sdp_kwargs, arms):
    """``activation_checkpointing`` recomputes every encoder level and SDTU residual block in the backward pass: the
    loss and every gradient equal those without it (float64, same noise draws), the blocks really ran twice, and
    sampling (no gradients) runs each once."""
    batch = make_batch(b=3, horizon=8, arms=arms)
    plain = build(tiny_sdp_kwargs, arms=arms, activation="s2").train()
    ckpt = build(tiny_sdp_kwargs, arms=arms, activation="s2", activation_checkpointing=True).train()
    ckpt.load_state_dict(plain.state_dict())
    assert ckpt.encoder.checkpoint_blocks and ckpt.denoiser.checkpoint_blocks and not plain.denoiser.checkpoint_blocks
    calls = {"plain": 0, "ckpt": 0}
    for name, policy in (("plain", plain), ("ckpt", ckpt)):
        block = policy.denoiser.res_blocks()[0]

        def counted(*args, _f=block.forward_cm, _n=name):
            calls[_n] += 1
            return _f(*args)

        block.forward_cm = counted
    grads, losses = {}, {}
    for name, policy in (("plain", plain), ("ckpt", ckpt)):
        torch.manual_seed(3)
        losses[name] = policy.compute_loss(batch)
        losses[name].backward()
        grads[name] = {k: p.grad.clone() for k, p in policy.named_parameters() if p.grad is not None}
    assert torch.equal(losses["plain"], losses["ckpt"])
    assert calls == {"plain": 1, "ckpt": 2}  # the checkpointed block ran again in the backward pass
    assert grads["plain"].keys() == grads["ckpt"].keys() and len(grads["plain"]) > 10
    for k in grads["plain"]:
        assert torch.allclose(grads["plain"][k], grads["ckpt"][k], rtol=1e-10, atol=1e-13), k
    calls.update(ckpt=0)
    ckpt.eval().set_inference({"jit_inference": False})  # eager steps, so the counter sees each one
    with torch.no_grad():
        ckpt.predict_action(make_obs(b=1, arms=arms), initial_noise=noise_for(ckpt, b=1))
    assert calls["ckpt"] == ckpt.config.num_inference_steps  # once per denoising step, nothing recomputed
