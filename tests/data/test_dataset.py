"""DemoDataset on hand-made hdf5 files: windows, padding, conversions, several files, resampling, errors."""

import importlib.util
import pathlib

import h5py
import numpy as np
import pytest
import torch

from sdp.data.dataset import DemoDataset
from sdp.data.episodes import actions_to_layout
from sdp.data.resample import resample_point_clouds
from sdp.data.sampler import BatchStream
from sdp.data.sequence import window_starts
from sdp.geometry.rotations import axis_angle_to_matrix, rot_z

_spec = importlib.util.spec_from_file_location(
    "_demo_files", pathlib.Path(__file__).resolve().parents[1] / "training" / "_demo_files.py")
_demo_files = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_demo_files)
write_demo_file = _demo_files.write_demo_file


@pytest.fixture
def demo_file(tmp_path):
    return write_demo_file(tmp_path / "demos.hdf5", lengths=(5, 7), n_points=32)


def test_windows_and_padding_exact_values(demo_file):
    ds = DemoDataset(demo_file, n_obs_steps=2, horizon=4, n_action_steps=2)
    # demo 0 (T=5): starts -1..2; demo 1 (T=7): starts -1..4
    assert len(ds) == 4 + 6
    assert ds.starts[:4].tolist() == [[0, -1], [0, 0], [0, 1], [0, 2]]
    first = ds[0]
    assert first["ee_pos"].shape == (2, 1, 3) and first["action"].shape == (4, 1, 13)
    assert first["ee_pos"][:, 0, 0].tolist() == [0.0, 0.0]  # first observation repeated
    assert first["action"][:, 0, 0].tolist() == [0.5, 0.5, 1.5, 2.5]  # first action repeated
    last0 = ds[3]
    assert last0["ee_pos"][:, 0, 0].tolist() == [2.0, 3.0]
    assert last0["action"][:, 0, 0].tolist() == [2.5, 3.5, 4.5, 4.5]  # last action repeated once (pad_after = 1)
    # demo 1 windows never mix in demo 0 frames
    for i in range(4, 10):
        s = ds[i]
        assert torch.all(s["ee_pos"][..., 1] == 1) and torch.all(s["action"][..., 1] == 1)
    assert ds.episode_of(4) == (f"{demo_file}:data/demo_1", -1)


def test_short_episode_keeps_one_window():
    starts = window_starts([2, 30], horizon=16, pad_before=1, pad_after=7)
    assert starts[starts[:, 0] == 0].tolist() == [[0, -1]]
    assert (starts[:, 0] == 1).sum() == 30 - 16 + 7 + 1 + 1


def test_conversions_to_training_layout(demo_file):
    ds = DemoDataset(demo_file, n_obs_steps=2, horizon=4, n_action_steps=2)
    b = ds.get_batch([2])  # demo 0, start 1: observations t = 1, 2; actions t = 1..4
    assert b["point_cloud"].shape == (1, 2, 32, 6) and b["ee_rot"].shape == (1, 2, 1, 3, 3)
    assert all(v.dtype == torch.float32 for v in b.values())
    for j, t in enumerate([1, 2]):
        assert np.allclose(b["ee_rot"][0, j, 0].numpy(), rot_z(0.1 * t), atol=1e-6)
        assert b["gripper"][0, j, 0, 0].item() == pytest.approx(0.02 * t, abs=1e-7)
        assert np.all(b["point_cloud"][0, j, :, 0].numpy() == t)
    for h, t in enumerate([1, 2, 3, 4]):
        a = b["action"][0, h, 0].numpy()
        R = rot_z(0.1 * t + 0.05)
        assert np.allclose(a[:3], [t + 0.5, 0, 0])
        assert np.allclose(a[3:6], R[:, 0], atol=1e-6) and np.allclose(a[6:9], R[:, 1], atol=1e-6)
        assert np.allclose(a[9:12], R[:, 2], atol=1e-6)
        assert a[12] == (1.0 if t % 2 else -1.0)


def test_actions_to_layout_general_rotation():
    rng = np.random.default_rng(0)
    aa = rng.normal(size=(6, 3))
    acts = np.concatenate([rng.normal(size=(6, 3)), aa, rng.normal(size=(6, 1)),
                           rng.normal(size=(6, 3)), -aa, np.ones((6, 1))], -1)
    out = actions_to_layout(acts, n_arms=2)
    assert out.shape == (6, 2, 13)
    R = axis_angle_to_matrix(aa)
    M = out[:, 0, 3:12].reshape(6, 3, 3).swapaxes(-1, -2)  # columns back into a matrix
    assert np.allclose(M, R) and np.allclose(out[:, 0, :3], acts[:, :3]) and np.allclose(out[:, 0, 12], acts[:, 6])
    assert np.allclose(out[:, 1, 3:12].reshape(6, 3, 3).swapaxes(-1, -2), np.swapaxes(R, -1, -2))
    with pytest.raises(ValueError, match=r"\(T, 7\)"):
        actions_to_layout(acts, n_arms=1)


def test_two_arms_and_several_files(tmp_path):
    f1 = write_demo_file(tmp_path / "a.hdf5", lengths=(5,), n_arms=2)
    f2 = write_demo_file(tmp_path / "b.hdf5", lengths=(6, 4), n_arms=2)
    ds = DemoDataset([f1, f2], n_obs_steps=2, horizon=4, n_action_steps=2)
    assert ds.n_arms == 2 and ds.n_episodes == 3 and ds.n_frames == 15
    b = ds.get_batch(np.arange(len(ds)))
    assert b["ee_pos"].shape == (len(ds), 2, 2, 3) and b["action"].shape == (len(ds), 4, 2, 13)
    assert torch.all(b["ee_pos"][:, :, 1, 2] == 1) and torch.all(b["action"][:, :, 1, 2] == 1)  # arm index encoded
    assert ds.episode_names[1] == f"{f2}:data/demo_0"
    with pytest.raises(ValueError, match="2 arm"):
        DemoDataset([f1], n_arms=1)
    f3 = write_demo_file(tmp_path / "c.hdf5", lengths=(5,), n_arms=1)
    with pytest.raises(ValueError, match="1 arm"):
        DemoDataset([f1, f3])


@pytest.mark.parametrize("method", ["fps", "random"])
def test_point_count_resampling(tmp_path, method):
    path = write_demo_file(tmp_path / "big.hdf5", lengths=(4,), n_points=64, point_noise=0.01)
    ds = DemoDataset(path, n_points=16, horizon=4, n_action_steps=2, resample=method, seed=3)
    pc = ds.arrays["point_cloud"]
    assert pc.shape == (4, 16, 6)
    with h5py.File(path) as f:
        raw = f["data/demo_0/obs/point_cloud"][()]
    for t in range(4):  # every kept point is one of that frame's points, none twice
        idx = pc[t, :, 1].round().astype(int)
        assert len(set(idx.tolist())) == 16
        assert np.allclose(pc[t], raw[t, idx])
    again = DemoDataset(path, n_points=16, horizon=4, n_action_steps=2, resample=method, seed=3)
    assert np.array_equal(again.arrays["point_cloud"], pc)  # deterministic


def test_resampling_up_repeats_every_point():
    pts = np.random.default_rng(0).normal(size=(2, 10, 6)).astype(np.float32)
    out = resample_point_clouds(pts, 25)
    assert out.shape == (2, 25, 6)
    for t in range(2):
        assert {tuple(p) for p in out[t]} == {tuple(p) for p in pts[t]}
    assert resample_point_clouds(pts, 10) is pts
    with pytest.raises(ValueError, match="unknown point resampling"):
        resample_point_clouds(pts, 5, method="nearest")


def test_different_point_counts_need_n_points(tmp_path):
    f1 = write_demo_file(tmp_path / "a.hdf5", lengths=(5,), n_points=32)
    f2 = write_demo_file(tmp_path / "b.hdf5", lengths=(5,), n_points=16)
    with pytest.raises(ValueError, match="set n_points"):
        DemoDataset([f1, f2], horizon=4, n_action_steps=2)
    assert DemoDataset([f1, f2], horizon=4, n_action_steps=2, n_points=16).n_points == 16


@pytest.mark.parametrize("drop", ["obs/robot0_eef_quat", "obs/point_cloud", "actions"])
def test_missing_key_names_demo_and_key(tmp_path, drop):
    path = write_demo_file(tmp_path / "bad.hdf5", drop=drop)
    with pytest.raises(KeyError, match=rf"demo_0.*{drop.split('/')[-1]}"):
        DemoDataset(path)


def test_inconsistent_lengths_and_nan_are_reported(tmp_path):
    path = write_demo_file(tmp_path / "bad.hdf5", lengths=(5, 6))
    with h5py.File(path, "a") as f:
        del f["data/demo_1/obs/robot0_eef_pos"]
        f["data/demo_1/obs/robot0_eef_pos"] = np.zeros((4, 3))
    with pytest.raises(ValueError, match=r"demo_1: obs/robot0_eef_pos has 4 frames but 'actions' has 6"):
        DemoDataset(path)
    path = write_demo_file(tmp_path / "nan.hdf5", lengths=(5,))
    with h5py.File(path, "a") as f:
        f["data/demo_0/obs/robot0_gripper_qpos"][2, 0] = np.nan
    with pytest.raises(ValueError, match="demo_0/obs/robot0_gripper_qpos: contains NaN"):
        DemoDataset(path)
    path = write_demo_file(tmp_path / "shape.hdf5", lengths=(5,))
    with h5py.File(path, "a") as f:
        del f["data/demo_0/obs/point_cloud"]
        f["data/demo_0/obs/point_cloud"] = np.zeros((5, 8, 3))
    with pytest.raises(ValueError, match=r"point_cloud: expected shape \(T, N, 6\).*\(5, 8, 3\)"):
        DemoDataset(path)


def test_normalizer_batch_and_low_dim_loading(demo_file):
    ds = DemoDataset(demo_file, horizon=4, n_action_steps=2)
    nb = ds.normalizer_batch()
    assert "point_cloud" not in nb and nb["action"].shape == (len(ds), 4, 1, 13)
    sub = ds.normalizer_batch(max_windows=3, seed=1)
    assert sub["action"].shape[0] == 3
    low = DemoDataset(demo_file, horizon=4, n_action_steps=2, with_point_cloud=False)
    assert "point_cloud" not in low.get_batch([0]) and torch.equal(low.get_batch([5])["action"],
                                                                   ds.get_batch([5])["action"])


def test_isotropic_normaliser_statistics_are_rotation_invariant(demo_file):
    """Fitting an isotropic field (no offset) on a rotated dataset gives the same scale; min-max does not."""
    from sdp.policies.normalizer import Normalizer

    ds = DemoDataset(demo_file, horizon=4, n_action_steps=2)
    nb = ds.normalizer_batch()
    rel = nb["action"][..., :3] - nb["ee_pos"][:, -1:, :, :]  # gripper-relative action positions (W, H, A, 3)
    R = torch.tensor(axis_angle_to_matrix(np.array([0.3, -1.1, 0.7])), dtype=torch.float32)
    norms = {}
    for name, x in (("plain", rel), ("rotated", rel @ R.T)):
        n = Normalizer({"pos": ("isotropic", 3), "mm": ("minmax", 3)})
        n.fit({"pos": x, "mm": x})
        norms[name] = n
    a, b = norms["plain"], norms["rotated"]
    assert torch.allclose(a.pos__scale, b.pos__scale) and torch.all(a.pos__offset == 0)
    assert torch.allclose(b.normalize("pos", rel @ R.T), a.normalize("pos", rel) @ R.T, atol=1e-6)
    assert not torch.allclose(b.normalize("mm", rel @ R.T), a.normalize("mm", rel) @ R.T, atol=1e-3)


def test_batch_stream_is_a_pure_function_of_the_step():
    s = BatchStream(n_windows=10, batch_size=4, seed=5)
    first = [next(s).tolist() for _ in range(5)]  # 20 samples: exactly two epochs
    flat = sum(first, [])
    assert sorted(flat[:10]) == list(range(10)) and sorted(flat[10:]) == list(range(10))
    t = BatchStream(n_windows=10, batch_size=4, seed=5)
    t.load_state_dict({**s.state_dict(), "step": 3})
    assert next(t).tolist() == first[3]
    # two replicas of batch 2 together see what one process of batch 4 sees
    r0, r1 = (BatchStream(10, 2, seed=5, num_replicas=2, rank=r) for r in (0, 1))
    assert [*r0.indices(1), *r1.indices(1)] == first[1]
    with pytest.raises(ValueError, match="batch_size"):
        t.load_state_dict({**s.state_dict(), "batch_size": 8})
