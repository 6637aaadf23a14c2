"""SO(2) graph attention: exactly equivariant, equals the naive per-target path, ignores invalid edges, finite
gradients."""

import torch

from sdp.encoders import SO2GraphAttention, knn
from sdp.encoders.reference import graph_attention
from sdp.so3 import num_coeffs
from sdp.so3.testing import assert_equivariant

D64 = torch.float64
L, K = 2, num_coeffs(2)


def graph(B=2, S=40, T=10, k=6, C=8):
    xyz = torch.randn(B, S, 3, dtype=D64) * 0.2
    tgt = xyz[:, :T]
    idx, valid = knn(tgt, xyz, k, torch.arange(T).expand(B, T))
    r = torch.gather(xyz, 1, idx.reshape(B, -1, 1).expand(-1, -1, 3)).reshape(B, T, k, 3) - tgt[:, :, None]
    h = torch.randn(B, S, C, K, dtype=D64)
    s_tgt = h[:, :T, :, 0]
    return h, s_tgt, r, idx, valid


def make(C=8, **kw):
    torch.manual_seed(3)
    m = SO2GraphAttention(C, L, n_heads=2, alpha_channels=4, n_rbf=8, radial_hidden=8, **kw).double()
    with torch.no_grad():  # break the symmetric initialisation so every path matters
        for p in m.parameters():
            p.add_(0.1 * torch.randn_like(p))
    return m


def test_equivariant_to_float64_precision():
    m = make()
    h, s_tgt, r, idx, valid = graph()
    errs = assert_equivariant(m, (h, s_tgt, r, idx, valid), ("sph", "scalar", "vec", None, None), "sph")
    assert errs["output"] < 1e-12


def test_batched_path_matches_naive_gather():
    for use_target in (True, False):
        m = make(use_target=use_target)
        h, s_tgt, r, idx, valid = graph()
        valid[0, 1, 2] = False  # a masked edge
        valid[1, 3] = False  # a target with no valid edge at all
        s = s_tgt if use_target else None
        out = m(h, s, r, idx, valid)
        ref = graph_attention(m, h, s, r, idx, valid)
        assert out.shape == (2, 10, 8, K)
        assert torch.allclose(out, ref, atol=1e-12), (out - ref).abs().max()
        assert torch.count_nonzero(out[1, 3, :, 1:]) == 0  # nothing arrives: only the projection's degree-0 bias


def test_mmax_truncation_matches_reference():
    m = make(mmax=1)
    h, s_tgt, r, idx, valid = graph()
    assert torch.allclose(m(h, s_tgt, r, idx, valid), graph_attention(m, h, s_tgt, r, idx, valid), atol=1e-12)
    assert_equivariant(m, (h, s_tgt, r, idx, valid), ("sph", "scalar", "vec", None, None), "sph")


def test_invalid_edges_do_not_matter_and_zero_vectors_give_finite_gradients():
    m = make()
    h, s_tgt, r, idx, valid = graph()
    valid[:, :, -1] = False
    out = m(h, s_tgt, r, idx, valid)
    r2 = r.clone()
    r2[:, :, -1] = 0.0  # zero-length (or any) vectors on invalid edges change nothing
    h2 = h.clone()
    h2[0, idx[0, 0, -1]] += 100.0  # nor does the source of an invalid edge (when it is no valid neighbour as well)
    used = idx[0, 0, :-1].tolist() + idx[0, 1:].flatten().tolist()
    h2 = h2 if idx[0, 0, -1].item() not in used else h
    out2 = m(h2, s_tgt, r2, idx, valid)
    assert torch.allclose(out, out2, atol=1e-12)
    out2.square().sum().backward()
    grads = [p.grad for p in m.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)


def test_attention_weights_sum_to_one_over_valid_neighbours():
    m = make()
    logits = torch.randn(3, 5, 4, 2, dtype=D64)
    valid = torch.rand(3, 5, 4, 1) > 0.3
    valid[0, 0] = False  # a row without any valid neighbour
    a = m._softmax(logits, valid, dim=2)
    rows = valid.any(dim=2).squeeze(-1)  # (3, 5)
    sums = a.sum(2)  # (3, 5, 2)
    assert torch.allclose(sums[rows], torch.ones_like(sums[rows])) and torch.count_nonzero(sums[~rows]) == 0
    assert torch.count_nonzero(a[~valid.expand_as(a)]) == 0


def test_scalar_input_path_equals_the_general_path_on_degree_zero_inputs():
    general = make(mmax=0)
    torch.manual_seed(3)
    scalar = SO2GraphAttention(8, L, n_heads=2, alpha_channels=4, n_rbf=8, radial_hidden=8, scalar_input=True).double()
    state = dict(general.state_dict())
    for key in ("radial.lin_out.weight", "radial.lin_out.bias"):
        state[key] = state[key][:8]  # radial weights of the degree-0 inputs; the others multiply zeros
    scalar.load_state_dict(state)
    h, s_tgt, r, idx, valid = graph()
    h[..., 1:] = 0.0  # degree 0 only, as at the first level
    out = scalar(h, s_tgt, r, idx, valid)
    assert torch.allclose(out, general(h, s_tgt, r, idx, valid), atol=1e-12)
    assert torch.allclose(out, graph_attention(scalar, h, s_tgt, r, idx, valid), atol=1e-12)
    assert out[..., 1:].abs().max() > 1e-3  # geometry creates l > 0 from scalars
    assert_equivariant(scalar, (h, s_tgt, r, idx, valid), ("sph", "scalar", "vec", None, None), "sph")
