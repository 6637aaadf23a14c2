"""The paper's ablations are config fields and presets: every variant builds, trains and predicts; the docs' table is
runnable."""

import re
from pathlib import Path

import pytest
import torch
from policy_fixtures import TINY_BASELINES, make_batch, make_obs

from sdp.policies import make_policy, policy_class
from sdp.policies.equivariance import assert_policy_equivariant, policy_equivariance_error
from sdp.workflows.compare import VARIANTS

D64 = torch.float64
DOCS = Path(__file__).resolve().parents[2] / "docs" / "baselines.md"
TINY = TINY_BASELINES


def tiny(name, tiny_sdp_kwargs):
    return dict(tiny_sdp_kwargs) if name == "sdp" else dict(n_points=64, horizon=8, n_action_steps=4, **TINY[name])


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_variant_trains_one_step_and_predicts(variant, tiny_sdp_kwargs):
    name, overrides = VARIANTS[variant]
    torch.manual_seed(0)
    policy = make_policy(name, **{**tiny(name, tiny_sdp_kwargs), **overrides}).double()
    for k, v in overrides.items():
        assert getattr(policy.config, k) == v
    batch = make_batch(b=4, horizon=8)
    policy.fit_normalizer(batch)
    loss = policy.compute_loss(batch)
    loss.backward()
    assert torch.isfinite(loss)
    assert all(p.grad is not None for p in policy.parameters() if p.requires_grad), "a parameter gets no gradient"
    a = policy.eval().predict_action(make_obs())["action"]
    assert a.shape == (2, 8, 1, 13) and torch.isfinite(a).all()


@pytest.mark.parametrize("lmax", [1, 3])
def test_sdp_degree_ablation_builds_with_the_default_s2_activation(lmax, tiny_sdp_kwargs):
    torch.manual_seed(0)
    policy = make_policy("sdp", lmax=lmax, **tiny_sdp_kwargs).double()
    assert policy.config.encoder_activation == "s2" and policy.config.unet_activation == "s2"
    policy.fit_normalizer(make_batch(b=8, horizon=8))
    policy.compute_loss(make_batch(b=4, horizon=8)).backward()
    err = policy_equivariance_error(policy.eval(), make_obs(), torch.randn(2, 8, 1, 13, dtype=D64))
    assert err < 1e-4, err  # the S2 grid's approximation error only


@pytest.mark.parametrize("lmax", [1, 3])
def test_sdp_degree_ablation_is_exactly_equivariant_with_the_gate(lmax, tiny_sdp_kwargs):
    torch.manual_seed(0)
    policy = make_policy("sdp", lmax=lmax, encoder_activation="gate", unet_activation="gate",
                         **tiny_sdp_kwargs).double()
    policy.fit_normalizer(make_batch(b=8, horizon=8))
    assert_policy_equivariant(policy.eval(), make_obs(), torch.randn(2, 8, 1, 13, dtype=D64), tol=1e-9)


def _doc_rows():
    """(variant, policy, {key: value}) of every row of the ablation table in docs/baselines.md."""
    rows = []
    for line in DOCS.read_text().splitlines():
        m = re.search(r"\|\s*`([a-z0-9-]+)`\s*\|\s*`--policy (\w+)((?: --set [\w=.,]+)*)`", line)
        if m:
            sets = dict(s.split("=", 1) for s in re.findall(r"--set ([\w=.,]+)", m.group(3)))
            rows.append((m.group(1), m.group(2), sets))
    return rows


def test_docs_ablation_table_names_every_variant_and_its_settings():
    rows = _doc_rows()
    assert {r[0] for r in rows} == set(VARIANTS)
    for variant, name, sets in rows:
        assert VARIANTS[variant][0] == name
        cls = policy_class(name).config_class
        cfg = cls.preset("cpu-small").with_overrides(sets)  # what `sdp train --preset cpu-small --set ...` builds
        for k, v in VARIANTS[variant][1].items():
            assert getattr(cfg, k) == v, (variant, k)
        assert set(sets) == set(VARIANTS[variant][1]), variant
