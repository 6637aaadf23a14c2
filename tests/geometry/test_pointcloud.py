"""Point-cloud operations: back-projection against analytic geometry, crop, plane removal, exact deterministic FPS."""

import numpy as np
import pytest

from sdp.geometry.pointcloud import (
    RayBackProjector,
    crop_box,
    depth_to_points,
    farthest_point_sampling,
    farthest_point_sampling_reference,
    fps_start_index,
    intrinsics_from_fovy,
    plane_distance,
    remove_plane,
    sample_points,
)
from sdp.geometry.rotations import rot_x, rot_y, rot_z


def plane_depth(K, W, H, z0):
    """Depth image of a fronto-parallel plane at distance z0 (OpenCV camera)."""
    return np.full((H, W), z0, dtype=np.float32)


def test_intrinsics_from_fovy():
    K = intrinsics_from_fovy(90.0, 640, 480)
    assert K[0, 0] == pytest.approx(240.0) and K[1, 1] == pytest.approx(240.0)
    assert K[0, 2] == 320 and K[1, 2] == 240


def test_depth_to_points_on_a_plane_and_a_tilted_plane():
    W, H = 64, 48
    K = intrinsics_from_fovy(60.0, W, H)
    pts, idx = depth_to_points(plane_depth(K, W, H, 1.5), K)
    assert pts.shape == (W * H, 3) and np.allclose(pts[:, 2], 1.5)
    # a pixel's point projects back onto that pixel's centre
    u = K[0, 0] * pts[:, 0] / pts[:, 2] + K[0, 2]
    v = K[1, 1] * pts[:, 1] / pts[:, 2] + K[1, 2]
    rows, cols = np.divmod(idx, W)
    np.testing.assert_allclose(u, cols + 0.5, atol=1e-9)
    np.testing.assert_allclose(v, rows + 0.5, atol=1e-9)
    # a camera 2 m above the world origin looking down (OpenCV: z forward = world -z): points land on z = 0
    T = np.eye(4)
    T[:3, :3] = rot_x(np.pi)
    T[:3, 3] = [0.1, -0.2, 2.0]
    world, _ = depth_to_points(plane_depth(K, W, H, 2.0), K, T)
    np.testing.assert_allclose(world[:, 2], 0.0, atol=1e-12)
    assert abs(world[:, 0].mean() - 0.1) < 0.02 and abs(world[:, 1].mean() + 0.2) < 0.02


def test_depth_to_points_drops_invalid_pixels():
    K = intrinsics_from_fovy(60.0, 4, 3)
    d = np.ones((3, 4), dtype=np.float32)
    d[0, 0], d[1, 1], d[2, 2] = np.inf, 0.0, 9.0
    pts, idx = depth_to_points(d, K, max_depth=5.0)
    assert len(pts) == 9 and 0 not in idx and 5 not in idx and 10 not in idx


def test_ray_back_projector_matches_reference():
    rng = np.random.default_rng(0)
    W, H = 40, 30
    K = intrinsics_from_fovy(45.0, W, H)
    depth = rng.uniform(0.5, 2.0, size=(H, W)).astype(np.float32)
    depth[rng.random((H, W)) < 0.2] = np.inf
    T = np.eye(4)
    T[:3, :3] = rot_z(0.3) @ rot_y(2.5)
    T[:3, 3] = [0.3, -0.5, 0.8]
    ref, ridx = depth_to_points(depth, K, T)
    proj = RayBackProjector(K, W, H)
    fast, fidx = proj.project(depth, T)
    np.testing.assert_array_equal(ridx, fidx)
    np.testing.assert_allclose(fast, ref, atol=2e-6)
    n, c = np.array([0.2, 0.1, 1.0]), np.array([0.0, 0.0, -0.4])
    above, aidx = proj.project_above_plane(depth, T, n, c, 0.01)
    keep = remove_plane(ref, n, c, 0.01)
    np.testing.assert_array_equal(aidx, ridx[keep])
    np.testing.assert_allclose(above, ref[keep], atol=2e-6)


def test_crop_box_and_plane():
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.5, 0.2]])
    assert crop_box(pts, [-0.1, -0.1, -0.1], [0.6, 0.6, 0.6]).tolist() == [True, False, True]
    F = np.eye(4)
    F[:3, :3] = rot_z(np.pi / 2)  # box frame rotated: its x axis is the world y axis
    assert crop_box(pts, [-0.1, -0.1, -0.1], [0.6, 0.2, 0.6], frame=F).tolist() == [True, False, True]
    d = plane_distance(pts, [0, 0, 2.0], [0, 0, 0.1])
    np.testing.assert_allclose(d, [-0.1, -0.1, 0.1])
    assert remove_plane(pts, [0, 0, 1], [0, 0, 0.1], 0.05).tolist() == [False, False, True]


def test_fps_matches_reference_and_is_exact():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(3000, 3))
    ref = farthest_point_sampling_reference(p, 256)
    fast = farthest_point_sampling(p, 256)
    np.testing.assert_array_equal(fast, ref)
    assert fast[0] == fps_start_index(p) == np.argmax(np.linalg.norm(p - p.mean(0), axis=1))
    # farthest-point property: each new point maximises the distance to those already chosen
    chosen = p[ref[:10]]
    d = np.min(np.linalg.norm(p[:, None] - chosen[None, :9], axis=-1), axis=1)
    assert d[ref[9]] == pytest.approx(d.max())


def test_fps_start_is_rotation_invariant():
    rng = np.random.default_rng(2)
    p = rng.normal(size=(800, 3)) * [1.0, 0.6, 0.3]
    R = rot_z(0.7) @ rot_x(1.1) @ rot_y(-0.4)
    a = farthest_point_sampling(p, 128)
    b = farthest_point_sampling(p @ R.T + [0.3, -2.0, 1.0], 128)
    np.testing.assert_array_equal(a, b)


def test_sample_points_pads_thins_and_keeps_colour():
    rng = np.random.default_rng(3)
    cloud = np.concatenate([rng.normal(size=(50, 3)), rng.random((50, 3))], axis=1)
    out = sample_points(cloud, 128)
    assert out.shape == (128, 6)
    assert {tuple(r) for r in out} == {tuple(r) for r in cloud}  # all 50 kept, repeated up to 128
    big = np.concatenate([rng.normal(size=(5000, 3)), rng.random((5000, 3))], axis=1)
    thin = sample_points(big, 256, max_candidates=1000)
    assert thin.shape == (256, 6) and len({tuple(r) for r in thin}) == 256
    rows = {tuple(r) for r in big}
    assert all(tuple(r) in rows for r in thin)
    assert np.all(sample_points(np.zeros((0, 6)), 8) == 0)


def test_fps_rejects_bad_arguments():
    with pytest.raises(ValueError):
        farthest_point_sampling(np.zeros((3, 3)), 5)
    with pytest.raises(ValueError):
        farthest_point_sampling(np.zeros((3, 3)), 2, start=7)
