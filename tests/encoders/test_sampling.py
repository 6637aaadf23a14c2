"""Farthest point sampling and kNN: match their loop references, nest, and commute with rotations and re-orderings."""

import pytest
import torch

from sdp.encoders import farthest_point_sampling, farthest_point_sampling_reference, gather_points, knn, knn_reference
from sdp.so3 import rand_rotation

D64 = torch.float64


def cloud(B=3, N=200, dtype=D64):
    return torch.randn(B, N, 3, dtype=dtype) * torch.tensor([0.4, 0.3, 0.1], dtype=dtype)


def test_fps_matches_reference_and_starts_farthest_from_centroid():
    xyz = cloud()
    idx = farthest_point_sampling(xyz, 50)
    assert idx.shape == (3, 50) and idx.dtype == torch.long
    assert torch.equal(idx, farthest_point_sampling_reference(xyz, 50))
    far = (xyz - xyz.mean(1, keepdim=True)).norm(dim=-1).argmax(-1)
    assert torch.equal(idx[:, 0], far)
    assert all(len(set(row.tolist())) == 50 for row in idx)  # no point picked twice


def test_fps_prefixes_are_the_samples_of_every_level():
    xyz = cloud(B=2, N=256)
    order = farthest_point_sampling(xyz, 128)
    level = gather_points(xyz, order)  # (B, 128, 3), pick order
    for m in (64, 32, 16):
        # FPS of the previous level from its first point == the prefix of the single run
        again = farthest_point_sampling_reference(level, m, start=torch.zeros(2, dtype=torch.long))
        assert torch.equal(again, torch.arange(m).expand(2, m))
        level = level[:, :m]


def test_fps_commutes_with_rotation_translation_and_permutation():
    xyz = cloud(B=2)
    picked = gather_points(xyz, farthest_point_sampling(xyz, 40))
    R, t = rand_rotation(dtype=D64), torch.randn(3, dtype=D64)
    perm = torch.randperm(xyz.shape[1])
    moved = xyz[:, perm] @ R.T + t
    picked_moved = gather_points(moved, farthest_point_sampling(moved, 40))
    assert torch.allclose(picked_moved, picked @ R.T + t, atol=1e-12)  # same points, same order


@pytest.mark.parametrize("with_self", [False, True])
def test_knn_matches_reference(with_self):
    src = cloud(B=2, N=120)
    if with_self:
        tgt_idx = farthest_point_sampling(src, 30)
        tgt = gather_points(src, tgt_idx)
    else:
        tgt_idx, tgt = None, cloud(B=2, N=30)
    idx, valid = knn(tgt, src, 16, tgt_idx)
    ridx, rvalid = knn_reference(tgt, src, 16, tgt_idx)
    assert idx.shape == (2, 30, 16)
    assert torch.equal(idx, ridx) and torch.equal(valid, rvalid) and bool(valid.all())
    if with_self:
        assert not (idx == tgt_idx[..., None]).any()  # a point is never its own neighbour


def test_knn_flags_duplicates_and_padding_invalid():
    src = cloud(B=1, N=10)
    src[0, 3] = src[0, 7]  # a duplicate point
    tgt_idx = torch.tensor([[7]])
    idx, valid = knn(src[:, [7]], src, 16, tgt_idx)
    assert idx.shape == (1, 1, 10)  # k is capped at the number of sources
    assert int(valid.sum()) == 8  # 10 sources minus the target itself minus its duplicate
    assert not valid[0, 0, (idx[0, 0] == 3)].any() and not valid[0, 0, (idx[0, 0] == 7)].any()


def test_knn_neighbour_sets_are_invariant_to_point_order_and_rigid_motion():
    src, tgt = cloud(B=2, N=100), cloud(B=2, N=20)
    idx, _ = knn(tgt, src, 8)
    perm = torch.randperm(100)
    inv = torch.argsort(perm)
    R, t = rand_rotation(dtype=D64), torch.randn(3, dtype=D64)
    idx2, _ = knn(tgt @ R.T + t, src[:, perm] @ R.T + t, 8)
    assert torch.equal(perm[idx2], idx)  # same neighbours (as original rows), same distance order
    assert torch.equal(inv[perm], torch.arange(100))
