"""The packed SO(2) linear map: equals its per-order reference, commutes with rotations about y, is the most general
such map, and, between edge-frame rotations, gives an SO(3)-equivariant map that ignores the roll of the frame."""

import math

import pytest
import torch

from sdp.encoders import (
    SO2Linear,
    edge_frame_wigner,
    edge_frame_wigner_reference,
    m_major_index,
    packed_degrees,
    to_edge_frame,
)
from sdp.encoders.reference import so2_linear
from sdp.so3 import edge_rotation, num_coeffs, wigner_D
from sdp.so3.testing import assert_equivariant

D64 = torch.float64


def rot_y(t):
    c, s = math.cos(t), math.sin(t)
    return torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=D64)


def pack(x, lmax, mmax):
    """Standard (E, C, K) -> packed (E, K', C)."""
    return x[:, :, m_major_index(lmax, mmax)].transpose(1, 2).contiguous()


def dense_matrix(lin, lmax):
    """The map as a (C_out K) x (C_in K) matrix on the standard layout (reference path, no radial weights)."""
    ci, K = lin.in_channels, num_coeffs(lmax)
    basis = torch.eye(ci * K, dtype=D64).reshape(ci * K, ci, K)
    y, _ = so2_linear(lin, basis)
    return y.reshape(ci * K, -1).T  # (C_out K, C_in K)


@pytest.mark.parametrize("lmax,mmax", [(1, 1), (2, 2), (2, 1), (3, 2), (2, 0)])
def test_fast_path_matches_reference(lmax, mmax):
    lin = SO2Linear(4, 3, lmax, mmax, extra_m0=5).double()
    with torch.no_grad():
        lin.bias.normal_()
    x = torch.randn(11, 4, num_coeffs(lmax), dtype=D64)
    rad = torch.randn(11, lin.radial_size, dtype=D64)
    for r in (None, rad):
        y, extra = lin(pack(x, lmax, mmax), r)
        y_ref, extra_ref = so2_linear(lin, x, r)
        assert torch.allclose(y, pack(y_ref, lmax, mmax), atol=1e-13)
        assert torch.allclose(extra, extra_ref, atol=1e-13)
    blocks, _ = lin.forward_blocks(lin.split(pack(x, lmax, mmax)), rad)
    assert [b.shape[1] for b in blocks] == lin.block_rows()


def test_packed_layout_is_order_major():
    assert m_major_index(2, 2).tolist() == [0, 2, 6, 1, 5, 3, 7, 4, 8]  # m=0 (l=0,1,2); m=-1,+1 (l=1,2); m=-2,+2
    assert packed_degrees(2, 2).tolist() == [0, 1, 2, 1, 2, 1, 2, 2, 2]
    assert m_major_index(2, 1).tolist() == [0, 2, 6, 1, 5, 3, 7]


@pytest.mark.parametrize("lmax", [1, 2, 3])
def test_commutes_with_rotations_about_y(lmax):
    lin = SO2Linear(3, 2, lmax, bias=False).double()
    M = dense_matrix(lin, lmax)
    for t in (0.3, 1.7, -2.4):
        D = wigner_D(rot_y(t), lmax)
        Din, Dout = torch.block_diag(*[D] * 3), torch.block_diag(*[D] * 2)  # channel-major (c, K) blocks
        assert torch.allclose(M @ Din, Dout @ M, atol=1e-12)


def test_is_the_most_general_map_that_commutes_with_y_rotations():
    """The dimension of the commutant of the y-rotations equals the number of free weights, and random weights span
    it."""
    lmax, ci, co = 2, 2, 2
    K = num_coeffs(lmax)
    # commutant projector: average of D_out(t) X D_in(t)^T over enough angles to be exact for orders up to 2 lmax
    ts = [2 * math.pi * j / (4 * lmax + 3) for j in range(4 * lmax + 3)]
    Ds = [wigner_D(rot_y(t), lmax) for t in ts]
    n = ci * co * K * K
    basis = torch.eye(n, dtype=D64).reshape(n, co, K, ci, K)
    proj = sum(torch.einsum("ab,nobic,dc->noaid", D, basis, D) for D in Ds) / len(Ds)  # (n, co, K, ci, K)
    dim_commutant = torch.linalg.matrix_rank(proj.reshape(n, n)).item()
    n_weights = sum(p.numel() for p in SO2Linear(ci, co, lmax, bias=False).parameters())
    assert dim_commutant == n_weights == ((lmax + 1) ** 2 + 2 * 2**2 + 2 * 1**2) * ci * co
    # dense matrices of random SO2Linear maps span the same space
    mats = torch.stack([dense_matrix(SO2Linear(ci, co, lmax, bias=False).double(), lmax).reshape(-1)
                        for _ in range(n_weights + 4)])
    assert torch.linalg.matrix_rank(mats).item() == n_weights


def edge_conv(lin, lmax, x, r, roll=0.0):
    """D(Q)^T SO2Linear(D(Q) x) for one edge per row, with the frame's roll about y changed by ``roll``."""
    Q = rot_y(roll) @ edge_rotation(r)
    P = wigner_D(Q, lmax)[..., m_major_index(lmax, lmax), :]  # packed rows
    y, _ = lin(to_edge_frame(x, P))
    return (P.transpose(-1, -2) @ y).transpose(-1, -2)  # (E, C_out, K)


def test_edge_frame_conv_is_so3_equivariant_and_roll_independent():
    lmax = 2
    lin = SO2Linear(3, 4, lmax).double()
    x, r = torch.randn(6, 3, num_coeffs(lmax), dtype=D64), torch.randn(6, 3, dtype=D64)
    assert_equivariant(lambda x, r: edge_conv(lin, lmax, x, r), (x, r), ("sph", "vec"), "sph")
    assert torch.allclose(edge_conv(lin, lmax, x, r), edge_conv(lin, lmax, x, r, roll=1.234), atol=1e-12)
    P = edge_frame_wigner(r, lmax, lmax)
    assert torch.allclose(P @ P.transpose(-1, -2), torch.eye(9, dtype=D64).expand(6, 9, 9), atol=1e-12)


def test_edge_frame_sees_the_edge_direction_at_m0_only():
    """A degree-1 feature along r has, in the edge frame, only its m = 0 (y) coefficient."""
    r = torch.randn(5, 3, dtype=D64)
    x = torch.zeros(5, 1, 9, dtype=D64)
    x[:, 0, 1:4] = r
    xe = to_edge_frame(x, edge_frame_wigner(r, 2, 2))  # (E, K', 1)
    assert torch.allclose(xe[:, 1, 0], r.norm(dim=-1), atol=1e-12)  # packed row 1 = (l=1, m=0)
    assert xe[:, [0, 2, 3, 4, 5, 6, 7, 8]].abs().max() < 1e-12


@pytest.mark.parametrize("lmax,mmax", [(0, 0), (1, 1), (1, 0), (2, 2), (2, 1), (2, 0), (3, 3)])
def test_fast_edge_wigner_matches_reference(lmax, mmax):
    r = torch.randn(3, 40, 3, dtype=D64)
    r[0, :3] = torch.tensor([[0.0, 1.0, 0.0], [0.0, -2.0, 0.0], [1e-3, 0.0, 0.0]], dtype=D64)  # poles, short edge
    fast, ref = edge_frame_wigner(r, lmax, mmax), edge_frame_wigner_reference(r, lmax, mmax)
    assert fast.shape == ref.shape == (3, 40, len(m_major_index(lmax, mmax)), num_coeffs(lmax))
    assert torch.allclose(fast, ref, atol=1e-13)
    r32 = r.float()
    assert torch.allclose(edge_frame_wigner(r32, lmax, mmax), edge_frame_wigner_reference(r32, lmax, mmax), atol=2e-6)
