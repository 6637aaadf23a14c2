"""The shared diffusion configuration: per-policy defaults, the shared checks, JSON round trips, and SDP presets whose
encoder numbers are the encoder presets'."""

import dataclasses
import inspect
import json

import pytest

import sdp.policies.sdp as sdp_module
from sdp.encoders import PRESET_N_POINTS, SphericalEncoder, encoder_preset
from sdp.policies import policy_class
from sdp.policies.diffusion_config import DiffusionConfig
from sdp.policies.sdp import SDPConfig, SphericalDiffusionPolicy

NAMES = ["sdp", "diffpo", "dp3", "equibot"]
SHARED = ["num_train_timesteps", "beta_schedule", "prediction_type", "num_inference_steps", "sampler", "clip_sample",
          "unet_dims"]


def test_the_base_holds_the_shared_fields_and_is_valid_alone():
    own = [f.name for f in dataclasses.fields(DiffusionConfig)][-len(SHARED):]
    assert own == SHARED
    c = DiffusionConfig()
    assert (c.sampler, c.num_inference_steps, c.num_train_timesteps, c.prediction_type) == ("ddpm", 100, 100, "epsilon")


@pytest.mark.parametrize("name, sampler, steps, prediction", [("sdp", "ddim", 8, "epsilon"),
                                                              ("diffpo", "ddpm", 100, "epsilon"),
                                                              ("dp3", "ddim", 10, "sample"),
                                                              ("equibot", "ddpm", 100, "epsilon")])
def test_every_policy_keeps_its_own_defaults(name, sampler, steps, prediction):
    cls = policy_class(name).config_class
    c = cls()
    assert isinstance(c, DiffusionConfig)
    assert (c.sampler, c.num_inference_steps, c.prediction_type) == (sampler, steps, prediction)
    assert (c.num_train_timesteps, c.beta_schedule, c.clip_sample) == (100, "squaredcos_cap_v2", True)
    assert set(SHARED) <= set(c.to_dict())


@pytest.mark.parametrize("name", NAMES)
def test_shared_checks_raise_for_every_policy(name):
    cls = policy_class(name).config_class
    with pytest.raises(ValueError, match="sampler must be one of"):
        cls(sampler="heun")
    with pytest.raises(ValueError, match="sampler 'euler' does not sample prediction_type"):
        cls(sampler="euler")  # every policy's default target is a diffusion one
    assert cls(prediction_type="flow", sampler="euler").sampler == "euler"
    for steps in (0, 101):
        with pytest.raises(ValueError, match=r"num_inference_steps must be in \[1, 100\]"):
            cls(num_inference_steps=steps)
    with pytest.raises(ValueError, match="prediction_type must be one of"):
        cls(prediction_type="noise")
    with pytest.raises(ValueError, match=r"horizon=12 must be divisible by 2\*\*\(len\(unet_dims\)-1\)"):
        cls(horizon=12, n_action_steps=4, unet_dims=(16, 32, 64, 128))
    cls(horizon=12, n_action_steps=4, unet_dims=(16, 32, 64))  # 12 halves twice


@pytest.mark.parametrize("name", NAMES)
def test_config_json_round_trips_every_preset(name):
    cls = policy_class(name).config_class
    for cfg in [cls(), *(cls.preset(p) for p in cls.PRESETS)]:
        again = cls.from_dict(json.loads(json.dumps(cfg.to_dict())))
        assert again == cfg and list(again.to_dict()) == list(cfg.to_dict())


def _encoder_arguments(config: SDPConfig, monkeypatch) -> dict:
    """The keyword arguments SDP builds its encoder with (the encoder itself is not built)."""
    seen = {}

    class Built(Exception):
        pass

    def record(**kwargs):
        seen.update(kwargs)
        raise Built

    monkeypatch.setattr(sdp_module, "SphericalEncoder", record)
    with pytest.raises(Built):
        SphericalDiffusionPolicy(config)
    return seen


@pytest.mark.parametrize("config, name", [(SDPConfig(), "paper"), (SDPConfig.preset("paper"), "paper"),
                                          (SDPConfig.preset("cpu-small"), "cpu-small")])
def test_sdp_builds_the_encoder_preset_of_the_same_name(config, name, monkeypatch):
    defaults = {k: p.default for k, p in inspect.signature(SphericalEncoder).parameters.items()}
    assert {**defaults, **_encoder_arguments(config, monkeypatch)} == {**defaults, **encoder_preset(name)}
    assert config.n_points == PRESET_N_POINTS[name]


def test_sdp_presets_keep_their_own_settings():
    small = SDPConfig.preset("cpu-small")
    assert (small.unet_dims, small.time_channels, small.unet_s2_res) == ((32, 64, 128), 32, (10, 20))
    assert (small.position_scale, small.prediction_type, small.sampler, small.num_inference_steps) == (
        "rms", "v_prediction", "ddim", 8)
    assert (small.horizon, small.n_action_steps) == (32, 16)  # docs/results.md: level or ahead of 16 / 8 everywhere
    paper = SDPConfig.preset("paper")
    assert (paper.horizon, paper.n_action_steps) == (16, 8)  # published
    assert paper.n_cloud_steps == 2 and SDPConfig().n_cloud_steps == 1


@pytest.mark.parametrize("name", NAMES)
def test_set_inference_sets_the_shared_sampling_fields(name):
    from sdp.policies import make_policy

    small = {"sdp": dict(encoder_channels=(8, 16), encoder_out_channels=8, encoder_heads=2, encoder_k=8)}.get(name, {})
    policy = make_policy(name, preset="cpu-small", **small)
    before = policy.config
    policy.set_inference({"sampler": "ddpm", "num_inference_steps": "20"})
    assert (policy.config.sampler, policy.config.num_inference_steps) == ("ddpm", 20)
    assert (before.sampler, before.num_inference_steps) != ("ddpm", 20)  # a new config; the old one is not written
    if hasattr(policy.config, "jit_inference"):
        policy.set_inference({"jit_inference": False})
        assert policy.config.jit_inference is False
    else:
        with pytest.raises(ValueError, match="cannot change"):
            policy.set_inference({"jit_inference": False})
    with pytest.raises(ValueError, match="num_inference_steps must be in"):
        policy.set_inference({"num_inference_steps": 101})
