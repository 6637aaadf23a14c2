"""SphericalEncoder: SE(3) equivariance (exact with the gate, bounded with the S2 grid), invariant degree 0, point-order
invariance, shapes for one and two arms, agreement with the slow reference path, gradients, presets."""

import pytest
import torch

from sdp.encoders import ENCODER_PRESETS, PRESET_N_POINTS, SphericalEncoder, encoder_preset
from sdp.encoders.reference import spherical_encoder
from sdp.so3 import rand_rotation, wigner_D
from sdp.so3.testing import assert_equivariant, equivariance_error

D64 = torch.float64
TYPES = ("point", "scalar", "point")


def small(activation="gate", **kw):
    torch.manual_seed(0)
    args = dict(lmax=2, channels=(8, 16, 16), out_channels=8, k=8, n_heads=4, activation=activation, s2_res=(10, 20),
                n_rbf=16)
    args.update(kw)
    enc = SphericalEncoder(**args).double()
    with torch.no_grad():  # move off the symmetric initialisation (gates, biases) so every path carries signal
        for p in enc.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return enc


def scene(B=2, N=128, Q=2, dtype=D64, seed=0):
    g = torch.Generator().manual_seed(seed)
    xyz = torch.randn(B, N, 3, generator=g, dtype=dtype) * torch.tensor([0.3, 0.2, 0.1], dtype=dtype)
    rgb = torch.rand(B, N, 3, generator=g, dtype=dtype)
    query = torch.randn(B, Q, 3, generator=g, dtype=dtype) * 0.1
    return xyz, rgb, query


def test_exactly_equivariant_with_gate_activation():
    enc = small("gate")
    errs = assert_equivariant(enc, scene(), TYPES, "sph", tol=1e-10)
    assert errs["output"] < 1e-10


@pytest.mark.parametrize("lmax", [0, 1, 3])
def test_other_degrees_are_equivariant_too(lmax):
    enc = small("gate", lmax=lmax, channels=(8, 16))
    out = enc(*scene())
    assert out.shape == (2, 2, 8, (lmax + 1) ** 2)
    assert_equivariant(enc, scene(), TYPES, "sph", tol=1e-10)


@pytest.mark.parametrize("activation", ["gate", "s2"])
def test_float32_error_is_at_float32_precision(activation):
    errs = assert_equivariant(small(activation).float(), scene(dtype=torch.float32), TYPES, "sph")  # tol 1e-4
    assert errs["output"] < 1e-5  # measured about 6e-7


@pytest.mark.parametrize("activation", ["s2", "separable"])
def test_s2_activation_error_is_bounded_and_shrinks_with_the_grid(activation):
    errs = {res: equivariance_error(small(activation, s2_res=res), scene(), TYPES, "sph", trials=2)["output"]
            for res in [(6, 6), (10, 20), (24, 24)]}
    # measured (s2 / separable): (6, 6) 9.0e-2 / 7.4e-2, default (10, 20) 1.8e-8 / 5.6e-9, (24, 24) 3.3e-10 / 8.5e-11;
    # over other seeds the default grid stayed below 2e-7
    assert errs[(6, 6)] > 1e-3, errs  # the grid is the one source of error ...
    assert errs[(10, 20)] < 2e-7, errs  # ... small at the default grid ...
    assert errs[(24, 24)] < 5e-9, errs  # ... and smaller on a finer one


def test_translation_alone_is_exact_and_degree_zero_is_invariant():
    enc = small("s2")
    xyz, rgb, q = scene()
    y = enc(xyz, rgb, q)
    t = torch.tensor([0.3, -1.2, 0.7], dtype=D64)
    assert torch.allclose(enc(xyz + t, rgb, q + t), y, atol=1e-12 * float(y.detach().abs().max()))
    enc = small("gate")
    y = enc(xyz, rgb, q)
    R = rand_rotation(dtype=D64)
    y_rot = enc(xyz @ R.T, rgb, q @ R.T)
    assert torch.allclose(y_rot[..., 0], y[..., 0], atol=1e-12)
    assert torch.allclose(y_rot, y @ wigner_D(R, 2).T, atol=1e-11)


def test_point_order_does_not_matter():
    enc = small("s2")
    xyz, rgb, q = scene()
    perm = torch.randperm(xyz.shape[1])
    assert torch.allclose(enc(xyz[:, perm], rgb[:, perm], q), enc(xyz, rgb, q), atol=1e-12)


@pytest.mark.parametrize("Q", [1, 2])
def test_shapes_one_and_two_arms(Q):
    enc = small("gate", out_channels=6).float()
    out = enc(*scene(B=3, Q=Q, dtype=torch.float32))
    assert out.shape == (3, Q, 6, 9) and out.dtype == torch.float32 and torch.isfinite(out).all()


def test_two_queries_are_two_independent_poolings():
    enc = small("gate")
    xyz, rgb, q = scene(Q=2)
    both = enc(xyz, rgb, q)
    assert torch.allclose(both[:, :1], enc(xyz, rgb, q[:, :1]), atol=1e-13)
    assert torch.allclose(both[:, 1:], enc(xyz, rgb, q[:, 1:]), atol=1e-13)
    assert not torch.allclose(both[:, 0], both[:, 1])


def test_fast_path_matches_reference_path():
    enc = small("s2")
    xyz, rgb, q = scene(B=2, N=64, Q=2)
    assert torch.allclose(enc(xyz, rgb, q), spherical_encoder(enc, xyz, rgb, q), atol=1e-11)


def test_colour_and_geometry_both_reach_the_output():
    enc = small("gate")
    xyz, rgb, q = scene()
    y = enc(xyz, rgb, q)
    assert (enc(xyz, rgb.flip(-1), q) - y).abs().max() > 1e-3 * y.abs().max()
    bent = xyz.clone()
    bent[..., 2] *= 2.0
    assert (enc(bent, rgb, q) - y).abs().max() > 1e-3 * y.abs().max()
    assert y[..., 1:].abs().max() > 1e-3  # degrees l > 0 carry signal (geometry enters through the edge vectors)


def test_gradients_reach_every_parameter_and_not_the_coordinates():
    enc = small("s2").float()
    xyz, rgb, q = scene(dtype=torch.float32)
    xyz.requires_grad_(True)
    rgb.requires_grad_(True)
    y = enc(xyz, rgb, q)
    (y * torch.randn_like(y)).sum().backward()
    missing = [n for n, p in enc.named_parameters()
               if p.grad is None or not torch.isfinite(p.grad).all() or p.grad.abs().max() == 0]
    assert not missing, missing
    assert torch.isfinite(rgb.grad).all() and rgb.grad.abs().max() > 0
    assert xyz.grad is None  # geometry is a constant of the graph, like the FPS / kNN choices


def test_duplicate_points_and_a_point_at_the_query_are_harmless():
    enc = small("gate")
    xyz, rgb, q = scene(B=1)
    xyz[0, 5] = xyz[0, 9]
    xyz[0, 11] = q[0, 0]
    y = enc(xyz, rgb, q)
    y.square().sum().backward()
    assert torch.isfinite(y).all()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in enc.parameters())


def test_rejects_bad_shapes_and_too_few_points():
    enc = small("gate")
    xyz, rgb, q = scene()
    with pytest.raises(ValueError, match=r"rgb must be \(B, N, 3\)"):
        enc(xyz, rgb[..., :2], q)
    with pytest.raises(ValueError, match="query"):
        enc(xyz, rgb, q[0])
    with pytest.raises(ValueError, match="too few"):
        enc(xyz[:, :6], rgb[:, :6], q)
    with pytest.raises(ValueError, match="n_heads"):
        SphericalEncoder(channels=(8, 12), n_heads=8)


@pytest.mark.parametrize("name", sorted(ENCODER_PRESETS))
def test_presets_build_and_run(name):
    enc = SphericalEncoder(**encoder_preset(name))
    n = PRESET_N_POINTS[name]
    xyz, rgb, q = scene(B=1, N=n, Q=2, dtype=torch.float32)
    with torch.no_grad():
        out = enc(xyz, rgb, q)
    assert out.shape == (1, 2, enc.out_channels, 9) and torch.isfinite(out).all()
    assert len(enc.level_sizes(n)) == len(enc.channels)
    if name == "paper":  # as published: 1024 -> 512 -> 256 -> 128 -> 64 -> the query
        assert enc.level_sizes(n) == [1024, 512, 256, 128, 64]


def test_samples_of_a_batch_do_not_mix():
    enc = small("s2")
    xyz, rgb, q = scene(B=3)
    both = enc(xyz, rgb, q)
    for b in range(3):
        assert torch.allclose(both[b:b + 1], enc(xyz[b:b + 1], rgb[b:b + 1], q[b:b + 1]), atol=1e-13)


def test_state_dict_round_trip_gives_identical_outputs():
    enc = small("s2")
    torch.manual_seed(123)
    other = SphericalEncoder(lmax=2, channels=(8, 16, 16), out_channels=8, k=8, n_heads=4, activation="s2",
                             s2_res=(10, 20), n_rbf=16).double()
    args = scene()
    assert not torch.allclose(other(*args), enc(*args))
    other.load_state_dict(enc.state_dict())
    assert torch.equal(other(*args), enc(*args))
