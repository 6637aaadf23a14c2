"""Equivariance, shapes, dtype and gradients of every sdp.so3 layer."""

import pytest
import torch

from sdp.so3 import (
    GatedActivation,
    S2Activation,
    SeparableS2Activation,
    SO3Linear,
    SO3RMSNorm,
    SphericalConv1d,
    SphericalDownsample1d,
    SphericalFiLM,
    SphericalUpsample1d,
    TimestepEmbedding,
    block_norms,
    embed_scalars,
    num_coeffs,
    rand_rotation,
    reference,
    spherical_film,
    wigner_D,
)
from sdp.so3.testing import assert_equivariant, equivariance_error

D64 = torch.float64
L = 2
K = num_coeffs(L)


def feats(*shape):
    return torch.randn(*shape, K, dtype=D64)


@pytest.mark.parametrize("lmax", [1, 2, 3])
def test_linear_equivariant_and_matches_reference(lmax):
    m = SO3Linear(6, 5, lmax).double()
    x = torch.randn(3, 4, 6, num_coeffs(lmax), dtype=D64)
    assert_equivariant(m, (x,), ("sph",), "sph")
    assert torch.allclose(m(x), reference.so3_linear(m, x), atol=1e-12)
    assert m(x).shape == (3, 4, 5, num_coeffs(lmax))


def test_linear_bias_only_on_degree_zero():
    m = SO3Linear(3, 4, L).double()
    with torch.no_grad():
        m.bias.fill_(1.0)
    y = m(torch.zeros(2, 3, K, dtype=D64))
    assert torch.all(y[..., 0] == 1.0) and torch.count_nonzero(y[..., 1:]) == 0


def test_linear_rejects_wrong_shape_with_clear_message():
    m = SO3Linear(3, 4, L)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 9\)"):
        m(torch.randn(2, 5, K))


def test_rms_norm_equivariant_and_normalises():
    m = SO3RMSNorm(8, L).double()
    with torch.no_grad():
        m.weight.uniform_(0.5, 1.5)
        m.bias.uniform_(-1, 1)
    x = 10 * feats(2, 5, 8)
    assert_equivariant(m, (x,), ("sph",), "sph")
    plain = SO3RMSNorm(8, L, affine=False, center=False).double()
    y = plain(x)
    per_degree = torch.stack([y[..., l * l:(l + 1) ** 2].pow(2).sum(-1).mean(-1) / (2 * l + 1) for l in range(L + 1)])
    assert torch.allclose(per_degree.mean(0), torch.ones(2, 5, dtype=D64), atol=1e-4)


def test_gated_activation_is_exact():
    m = GatedActivation(6, L).double()
    with torch.no_grad():
        m.norm_weight.normal_()
        m.gate_bias.normal_()
    x = feats(3, 6)
    assert_equivariant(m, (x,), ("sph",), "sph")


def test_s2_activation_error_shrinks_with_grid_and_is_bounded():
    x = feats(64, 16)
    errs = []
    for res in [(6, 12), (8, 16), (12, 24), (16, 32), (20, 40)]:
        e = equivariance_error(S2Activation(L, res), (x,), ("sph",), "sph", trials=4)["output"]
        errs.append(e)
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    # measured (Gauss grid, unit-variance inputs): (6,12) 2.8e-3, (8,16) 2.5e-4, (12,24) 3e-6, (16,32) 4e-8
    assert errs[1] < 1e-3 and errs[3] < 1e-6 and errs[4] < 1e-8, errs
    soft = [equivariance_error(S2Activation(L, r, quadrature="soft"), (x,), ("sph",), "sph")["output"]
            for r in [(8, 16), (16, 32)]]
    assert soft[1] < soft[0] and errs[1] < soft[0], (soft, errs)


def test_s2_grid_is_exact_on_bandlimited_signals():
    # a linear "activation" on the grid reproduces the input exactly
    x = feats(4, 3)
    for q in ["gauss", "soft"]:
        m = S2Activation(L, (8, 8), act="relu", quadrature=q)
        m.act = torch.nn.Identity()
        assert torch.allclose(m(x), x, atol=1e-12)


def test_separable_activation_degree_zero_path():
    m = SeparableS2Activation(L, (16, 16))
    x = feats(5, 4)
    y = m(x)
    assert torch.allclose(y[..., 0], torch.nn.functional.silu(x[..., 0]), atol=1e-14)
    e = equivariance_error(m, (x,), ("sph",), "sph")["output"]
    assert e < 1e-3
    s = torch.randn(5, 4, dtype=D64)
    assert torch.allclose(m(x, s)[..., 0], torch.nn.functional.silu(s))


def test_sfilm_equivariant_and_degree_zero_keeps_sign():
    h, g, b = feats(2, 7, 5), feats(2, 1, 5), feats(2, 1, 5)
    assert_equivariant(spherical_film, (h, g, b), ("sph", "sph", "sph"), "sph")
    y = spherical_film(h, g, b)
    assert torch.allclose(y[..., 0], g[..., 0] * h[..., 0] + b[..., 0], atol=1e-14)
    # l > 0 follows the paper: <gamma_l, h_l> h_l / |h_l| + beta_l
    hl, gl, bl = h[..., 1:4], g[..., 1:4], b[..., 1:4]
    want = (gl * hl).sum(-1, keepdim=True) * hl / hl.norm(dim=-1, keepdim=True) + bl
    assert torch.allclose(y[..., 1:4], want, atol=1e-5)


def test_sfilm_module_split_projection():
    m = SphericalFiLM(6, 4, L).double()
    h, c1, c2 = feats(3, 10, 4), feats(3, 1, 6), feats(3, 1, 6)
    assert_equivariant(m, (h, c1), ("sph", "sph"), "sph")
    # projecting parts of the condition separately and adding gives the same result (linearity; one bias)
    whole = m(h, c1 + c2)
    parts = m.modulate(h, m.project(c1) + m.project(c2, bias=False))
    assert torch.allclose(whole, parts, atol=1e-12)


def test_sfilm_zero_feature_is_finite_and_differentiable():
    h = torch.zeros(1, 2, K, dtype=D64, requires_grad=True)
    y = spherical_film(h, feats(1, 2), feats(1, 2))
    y.sum().backward()
    assert torch.isfinite(h.grad).all()


@pytest.mark.parametrize(
    "make",
    [
        lambda: SphericalConv1d(5, 6, L, kernel_size=5),
        lambda: SphericalConv1d(5, 6, L, kernel_size=3, stride=2, padding=1),
        lambda: SphericalConv1d(5, 6, L, kernel_size=4, stride=2, padding=1, transposed=True),
        lambda: SphericalDownsample1d(5, L),
        lambda: SphericalUpsample1d(5, L),
    ],
)
def test_temporal_conv_equivariant_and_matches_reference(make):
    m = make().double()
    x = feats(3, 16, 5)
    assert_equivariant(m, (x,), ("sph",), "sph")
    assert torch.allclose(m(x), reference.spherical_conv1d(m, x), atol=1e-12)


def test_temporal_resampling_shapes():
    x = feats(2, 16, 4)
    assert SphericalDownsample1d(4, L).double()(x).shape == (2, 8, 4, K)
    assert SphericalUpsample1d(4, L).double()(x).shape == (2, 32, 4, K)
    assert SphericalConv1d(4, 7, L).double()(x).shape == (2, 16, 7, K)


def test_temporal_conv_is_time_equivariant():
    m = SphericalConv1d(3, 3, L, kernel_size=3, bias=False).double()
    x = feats(1, 12, 3)
    x[:, :3] = 0
    x[:, -3:] = 0
    y = m(x)
    ys = m(torch.roll(x, 2, dims=1))
    assert torch.allclose(torch.roll(y, 2, dims=1), ys, atol=1e-12)


def test_timestep_embedding_is_invariant_degree_zero():
    m = TimestepEmbedding(16, L).double()
    e = m(torch.tensor([0, 5, 99]))
    assert e.shape == (3, 16, K) and e.dtype == D64
    assert torch.count_nonzero(e[..., 1:]) == 0
    assert not torch.allclose(e[0], e[1])


def test_degree_zero_invariant_through_a_stack():
    lin, norm, act = SO3Linear(4, 4, L).double(), SO3RMSNorm(4, L).double(), GatedActivation(4, L).double()
    x = feats(6, 4)
    R = rand_rotation(dtype=D64)
    xr = x @ wigner_D(R, L).T
    f = lambda z: act(norm(lin(z)))  # noqa: E731
    assert torch.allclose(f(x)[..., 0], f(xr)[..., 0], atol=1e-12)
    assert torch.allclose(block_norms(f(x)), block_norms(f(xr)), atol=1e-12)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtype_follows_input(dtype):
    x = torch.randn(2, 8, 3, K, dtype=dtype)
    mods = [SO3Linear(3, 3, L), SO3RMSNorm(3, L), S2Activation(L), GatedActivation(3, L), SphericalConv1d(3, 3, L)]
    for m in mods:
        assert m.to(dtype)(x).dtype == dtype


def test_gradcheck_custom_pieces():
    torch.manual_seed(1)
    x = feats(2, 3).requires_grad_()
    g, b = feats(2, 3).requires_grad_(), feats(2, 3).requires_grad_()
    assert torch.autograd.gradcheck(spherical_film, (x, g, b))
    for m in [SO3Linear(3, 2, L), SO3RMSNorm(3, L), GatedActivation(3, L), S2Activation(L, (8, 8))]:
        m = m.double()
        assert torch.autograd.gradcheck(m, (x,)), m
    c = SphericalConv1d(3, 2, L, kernel_size=3).double()
    assert torch.autograd.gradcheck(c, (torch.randn(1, 5, 3, K, dtype=D64, requires_grad=True),))
    s = embed_scalars(torch.randn(2, 3, dtype=D64), L)
    assert torch.autograd.gradcheck(GatedActivation(3, L).double(), (s.requires_grad_(),))
