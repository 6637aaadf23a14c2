import pytest
import torch
from e3nn import o3

from sdp.so3 import (
    edge_rotation,
    embed_vectors,
    rand_rotation,
    rotate_features,
    wigner_D,
    wigner_D_reference,
)
from sdp.so3.testing import assert_equivariant, equivariance_error

D64 = torch.float64


@pytest.mark.parametrize("lmax", [0, 1, 2, 3, 4])
def test_fast_wigner_matches_e3nn(lmax):
    R = rand_rotation(7, dtype=D64)
    assert torch.allclose(wigner_D(R, lmax), wigner_D_reference(R, lmax), atol=1e-12)


def test_degree_one_is_the_rotation_matrix():
    R = o3.rand_matrix(5, dtype=D64)
    D = wigner_D(R, 2)
    assert torch.allclose(D[:, 1:4, 1:4], R, atol=1e-14)
    v = torch.randn(5, 4, 3, dtype=D64)
    x = embed_vectors(v, 2)
    xr = rotate_features(x, D[:, None])
    assert torch.allclose(xr[..., 1:4], v @ R[:, None].transpose(-1, -2), atol=1e-13)
    assert torch.count_nonzero(xr[..., 4:]) == 0 and torch.count_nonzero(xr[..., 0]) == 0


def test_wigner_is_a_representation():
    R1, R2 = rand_rotation(2, dtype=D64)
    D = lambda R: wigner_D(R, 3)  # noqa: E731
    assert torch.allclose(D(R1 @ R2), D(R1) @ D(R2), atol=1e-12)
    assert torch.allclose(D(R1) @ D(R1).T, torch.eye(16, dtype=D64), atol=1e-12)


def test_rand_rotation_is_special_orthogonal_and_haar_mean_zero():
    R = rand_rotation(20000, dtype=D64, generator=torch.Generator().manual_seed(1))
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=D64).expand_as(R), atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(20000, dtype=D64), atol=1e-12)
    assert R.mean(0).abs().max() < 0.03  # the Haar mean of a rotation matrix is zero


def test_edge_rotation_maps_direction_to_y_axis():
    r = torch.randn(1000, 3, dtype=D64)
    r[:3] = torch.tensor([[1.0, 0, 0], [0, 1.0, 0], [0, 0, -2.0]], dtype=D64)
    Q = edge_rotation(r)
    y = (Q @ (r / r.norm(dim=-1, keepdim=True))[..., None])[..., 0]
    assert torch.allclose(y, torch.tensor([0.0, 1.0, 0.0], dtype=D64).expand_as(y), atol=1e-12)
    assert torch.allclose(torch.linalg.det(Q), torch.ones(1000, dtype=D64), atol=1e-12)


def test_helper_transforms_and_detects_a_broken_map():
    v = torch.randn(4, 3, dtype=D64)
    errs = assert_equivariant(lambda p: p.mean(0), (v,), ("point",), "point")
    assert errs["output"] < 1e-12
    # a per-axis scaling is not equivariant: the helper must say so and name the output
    with pytest.raises(AssertionError, match="output"):
        assert_equivariant(lambda p: p * torch.tensor([1.0, 2.0, 3.0], dtype=D64), (v,), ("vec",), "vec")
    # mean-centring is translation invariant, not equivariant, for points
    e = equivariance_error(lambda p: p - p.mean(0), (v,), ("point",), "vec")
    assert e["output"] < 1e-12
