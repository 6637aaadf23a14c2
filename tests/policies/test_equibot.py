"""EquiBot-style policy: vector-neuron layers, VN-PointNet, VN U-net and the whole policy are SO(3) equivariant
(float64)."""

import pytest
import torch
from policy_fixtures import make_batch, make_obs

from sdp.encoders.vn_pointnet import VNPointNetEncoder
from sdp.policies import make_policy
from sdp.policies.equibot import VNUnet1D
from sdp.policies.equibot.policy import clip_by_norm
from sdp.policies.equivariance import assert_policy_equivariant, noise_type, policy_equivariance_error
from sdp.so3.testing import assert_equivariant
from sdp.so3.vector_neurons import VNInvariant, VNLayerNorm, VNLeakyReLU, VNLinear, VNMaxPool

D64 = torch.float64
TINY = dict(n_points=64, horizon=8, n_action_steps=4, encoder_channels=(8, 16), encoder_out_channels=8, encoder_k=8,
            unet_dims=(16, 32), time_channels=16, cond_invariants=8, sampler="ddim", num_inference_steps=4)


def build(arms=1, **kw):
    torch.manual_seed(0)
    policy = make_policy("equibot", n_arms=arms, **{**TINY, **kw}).double()
    policy.fit_normalizer(make_batch(b=16, horizon=8, arms=arms))
    return policy.eval()


def train(policy, steps=5):
    opt = torch.optim.Adam(policy.parameters(), lr=1e-2)
    policy.train()
    for _ in range(steps):
        opt.zero_grad()
        policy.compute_loss(make_batch(b=8, horizon=8, arms=policy.config.n_arms)).backward()
        opt.step()
    return policy.eval()


@pytest.mark.parametrize("layer", [VNLinear(5, 7), VNLeakyReLU(5), VNLeakyReLU(5, shared=True), VNLayerNorm(5)],
                         ids=lambda m: type(m).__name__)
def test_vn_layers_are_equivariant(layer):
    v = torch.randn(2, 11, 5, 3, dtype=D64)
    layer = layer.double()
    errs = assert_equivariant(layer, (v,), ("vec",), "vec", tol=1e-12)
    assert errs["output"] < 1e-12
    out = layer(v)
    assert out.shape != v.shape or not torch.allclose(out, v)  # not trivially the identity


def test_vn_invariants_and_pooling():
    torch.manual_seed(0)
    v = torch.randn(2, 11, 5, 3, dtype=D64)
    assert_equivariant(VNInvariant(5, 4).double(), (v,), ("vec",), "scalar", tol=1e-12)
    pool = VNMaxPool(5).double()
    assert_equivariant(pool, (v,), ("vec",), "vec", tol=1e-12)
    picked = pool(v)  # every pooled vector is one of the inputs
    assert picked.shape == (2, 5, 3)
    assert ((v - picked[:, None]).norm(dim=-1).min(dim=1).values < 1e-12).all()


def test_vn_relu_removes_the_negative_part():
    torch.manual_seed(0)
    relu = VNLeakyReLU(4, negative_slope=0.0, eps=1e-12).double()
    v = torch.randn(100, 4, 3, dtype=D64)
    out, k = relu(v), relu.direction(v)
    cos = (out * k).sum(-1) / (out.norm(dim=-1) * k.norm(dim=-1))
    assert (cos >= -1e-9).all()  # nothing points against its learned direction
    assert ((out - v).norm(dim=-1) > 1e-6).any()  # and some inputs were changed


def test_vn_pointnet_is_rotation_equivariant():
    torch.manual_seed(0)
    enc = VNPointNetEncoder((8, 16, 16), 12, k=8).double()
    xyz = torch.randn(2, 40, 3, dtype=D64)
    errs = assert_equivariant(enc, (xyz,), ("vec",), "vec", tol=1e-10)
    assert errs["output"] < 1e-10
    assert torch.allclose(enc(xyz), enc(xyz[:, torch.randperm(40)]), atol=1e-12)  # a set function


def test_vn_unet_is_equivariant_and_geometry_reaches_the_scalars():
    torch.manual_seed(0)
    net = VNUnet1D(4, 1, 6, 2, dims=(8, 16), time_channels=8, cond_invariants=4).double()
    v, s = torch.randn(2, 8, 4, 3, dtype=D64), torch.randn(2, 8, 1, dtype=D64)
    t, cv, cs = torch.tensor([3, 90]), torch.randn(2, 6, 3, dtype=D64), torch.randn(2, 2, dtype=D64)
    errs = assert_equivariant(net, (v, s, t, cv, cs), ("vec", "scalar", None, "vec", "scalar"), ("vec", "scalar"),
                              tol=1e-10)
    assert max(errs.values()) < 1e-10
    _, s_out = net(v, s, t, cv, cs)
    _, s_moved = net(v * 1.5, s, t, cv, cs)  # only the vectors (trajectory geometry) change
    assert not torch.allclose(s_out, s_moved)


@pytest.mark.parametrize("arms", [1, 2])
@pytest.mark.parametrize("trained", [False, True])
@pytest.mark.parametrize("options", [{}, {"position_scale": "rms", "prediction_type": "sample"}])
def test_whole_policy_is_se3_equivariant_float64(arms, trained, options):
    policy = build(arms, **options)
    if trained:
        train(policy)
    noise = torch.randn(2, 8, arms, 13, dtype=D64)
    err = assert_policy_equivariant(policy, make_obs(arms=arms), noise, tol=1e-9)
    assert err < 1e-12, err  # measured about 1e-15: every layer is exactly equivariant


def test_absolute_actions_are_rotation_equivariant_not_translation_invariant():
    policy = train(build(relative_actions=False))
    obs, noise = make_obs(), torch.randn(2, 8, 1, 13, dtype=D64)
    assert policy_equivariance_error(policy, obs, noise, translate=False) < 1e-9
    assert policy_equivariance_error(policy, obs, noise, rotate=False) > 1e-3


def test_clip_by_norm_is_equivariant_and_bounded():
    x = 3 * torch.randn(5, 8, 2, 13, dtype=D64)
    assert_equivariant(clip_by_norm, (x,), (noise_type,), noise_type, tol=1e-12, translate=False)
    y = clip_by_norm(x)
    assert (y[..., :12].unflatten(-1, (4, 3)).norm(dim=-1) <= 1 + 1e-12).all() and y[..., 12].abs().max() <= 1
    small = 0.05 * x
    assert torch.equal(clip_by_norm(small), small)
