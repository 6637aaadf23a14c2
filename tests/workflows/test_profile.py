"""sdp.workflows.profile (``sdp bench --profile``): per-module calls, times and FLOPs, and nothing left behind."""

import pathlib
import sys

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "policies"))
from policy_fixtures import SMALL_SDP  # noqa: E402

from sdp.policies import make_policy  # noqa: E402
from sdp.workflows.profile import format_profile, profile_policy  # noqa: E402


def test_profile_counts_the_encoder_once_and_the_denoiser_per_step_and_cleans_up():
    torch.manual_seed(0)
    policy = make_policy("sdp", **SMALL_SDP)
    jit = policy.config.jit_inference
    tables = profile_policy(policy, train_batch=2, ddim_steps=3, repeats=1)
    chunk = {r.name: r for r in tables["chunk"]}
    assert chunk["encoder"].calls == 1 and chunk["denoiser"].calls == 3  # the encoder runs once per chunk
    assert chunk["denoiser.mid.0"].calls == 3  # layers entered through forward_cm are timed too
    total = chunk["(total)"].seconds
    assert 0 < chunk["encoder"].seconds + chunk["denoiser"].seconds <= total
    assert chunk["encoder"].gflop > 0 and chunk["(total)"].gflop >= chunk["encoder"].gflop
    train = {r.name: r for r in tables["train step"]}
    assert {"(forward)", "(backward)", "(optimiser step)", "encoder", "denoiser"} <= set(train)
    assert train["denoiser"].calls == 1
    assert abs(train["(total)"].seconds - sum(train[k].seconds for k in ("(forward)", "(backward)",
                                                                          "(optimiser step)"))) < 1e-9
    assert policy.config.jit_inference == jit  # inference settings restored
    for m in policy.modules():  # hooks and wrappers removed
        assert not m._forward_hooks and not m._forward_pre_hooks and "forward_cm" not in vars(m)
    text = format_profile(tables["chunk"], "chunk")
    assert text.splitlines()[0] == "chunk" and "  encoder" in text
