"""The published EquiDiff / SDP point-cloud files (``*_pc_abs.hdf5``) load without conversion; the same file before
EquiDiff's conversion (robomimic's delta actions) is refused naming the conversion; 0-255 colours are divided by 255;
xyz-only clouds are refused with the reason. The files are written in the test, in the published layout
(``tests/training/_demo_files.py``: key names, dtypes, compression, attributes, the ``mask`` group)."""

import importlib.util
import json
import pathlib
import warnings

import h5py
import numpy as np
import pytest
import torch

from sdp.cli import main
from sdp.data.dataset import DemoDataset
from sdp.data.validate import validate_file
from sdp.geometry.rotations import axis_angle_to_matrix, quat_to_matrix

_spec = importlib.util.spec_from_file_location(
    "_demo_files", pathlib.Path(__file__).resolve().parents[1] / "training" / "_demo_files.py")
_demo_files = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_demo_files)
write_published_file = _demo_files.write_published_file

KW = dict(n_obs_steps=2, horizon=8, n_action_steps=4)


@pytest.fixture(scope="module")
def published(tmp_path_factory):
    return write_published_file(tmp_path_factory.mktemp("pub") / "stack_d1_pc_abs.hdf5")


def test_the_layout_is_the_published_one(published):
    with h5py.File(published, "r") as f:
        assert f["data/demo_0/obs/point_cloud"].shape == (12, 1024, 6)
        assert f["data/demo_0/obs/point_cloud"].dtype == np.float64
        assert f["data/demo_0/obs/point_cloud"].compression == "gzip"
        assert f["data/demo_0/actions"].dtype == np.float64 and f["data/demo_0/actions"].shape == (12, 7)
        assert f["data/demo_0/obs/voxels"].shape == (12, 4, 64, 64, 64)
        assert json.loads(f["data"].attrs["env_args"])["env_kwargs"]["controller_configs"]["control_delta"] is True
        assert "mask" in f and int(f["data/demo_0"].attrs["num_samples"]) == 12


def test_published_file_validates_clean(published, capsys):
    report = validate_file(published)
    assert report.ok and not report.warnings, (report.problems, report.warnings)
    s = report.summary
    assert s["demos"] == 3 and s["points"] == [1024] and s["arms"] == 1 and s["control_delta"] is True
    assert s["quaternions"]["convention"] == "(x, y, z, w)" and s["quaternions"]["strong_votes"] == 3
    assert 0.0 <= s["ranges"]["rgb"][0][0] and s["ranges"]["rgb"][1][0] <= 1.0
    assert main(["validate", str(published)]) == 0
    assert f"{published}: OK" in capsys.readouterr().out


@pytest.mark.parametrize("cache", ["off", "auto"])
def test_published_file_loads_in_the_training_layout(published, cache):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = DemoDataset(published, cache=cache, **KW)
    assert ds.n_episodes == 3 and ds.n_arms == 1 and ds.n_points == 1024 and ds.n_frames == 36
    b = ds.get_batch(np.arange(len(ds)))
    assert b["point_cloud"].shape == (len(ds), 2, 1024, 6) and b["action"].shape == (len(ds), 8, 1, 13)
    with h5py.File(published, "r") as f:
        pc = f["data/demo_1/obs/point_cloud"][()]
        q = f["data/demo_1/obs/robot0_eef_quat"][()]
        a = f["data/demo_1/actions"][()]
        qpos = f["data/demo_1/obs/robot0_gripper_qpos"][()]
    first = ds.offsets[1]
    assert np.array_equal(ds.arrays["point_cloud"][first: first + 9], pc.astype(np.float32))
    assert np.allclose(ds.arrays["ee_rot"][first: first + 9, 0], quat_to_matrix(q), atol=1e-6)
    assert np.allclose(ds.arrays["ee_rot"][first, 0, :, 2], [0, 0, -1], atol=1e-6)  # the gripper points down
    act = ds.arrays["action"][first: first + 9, 0]
    assert np.allclose(act[:, :3], a[:, :3], atol=1e-6) and np.array_equal(act[:, 12], a[:, 6].astype(np.float32))
    R = axis_angle_to_matrix(a[:, 3:6])
    assert np.allclose(act[:, 3:12].reshape(-1, 3, 3).transpose(0, 2, 1), R, atol=1e-6)
    assert np.allclose(ds.arrays["gripper"][first: first + 9, 0, 0], qpos[:, 0] - qpos[:, 1], atol=1e-7)


def test_delta_actions_are_refused_naming_the_conversion(tmp_path):
    path = write_published_file(tmp_path / "stack_d1_pc.hdf5", delta=True)
    with pytest.raises(ValueError) as info:
        DemoDataset(path, **KW)
    msg = str(info.value)
    for needle in (f"{path}:data/demo_0/actions", "found delta actions", "robomimic_dataset_conversion.py",
                   "control_delta = true", "*_pc_abs.hdf5"):
        assert needle in msg, needle
    report = validate_file(path)
    assert len(report.problems) == 3 and all("found delta actions" in p for p in report.problems)
    assert main(["validate", str(path)]) == 1
    with pytest.raises(ValueError, match="found delta actions"):
        DemoDataset(path, cache=tmp_path / "c", **KW)


def test_colours_in_0_255_are_divided_by_255(tmp_path, published):
    path = write_published_file(tmp_path / "rgb255.hdf5", rgb_255=True)
    with pytest.warns(UserWarning, match=r"demo_0/obs/point_cloud: rgb stored in 0-255 \(in 3 of 3 demos\)"):
        ds = DemoDataset(path, **KW)
    ref = DemoDataset(published, **KW)
    pc, ref_pc = ds.arrays["point_cloud"], ref.arrays["point_cloud"]
    assert np.array_equal(pc[..., :3], ref_pc[..., :3])
    assert pc[..., 3:].max() <= 1.0 and np.abs(pc[..., 3:] - np.clip(ref_pc[..., 3:], 0, 1)).max() <= 0.5 / 255 + 1e-6
    report = validate_file(path)
    assert report.ok and any("0-255 colours, divided by 255 on loading" in w for w in report.warnings)
    b = ds.get_batch([0])
    assert torch.all(b["point_cloud"][..., 3:] <= 1.0)


def test_xyz_only_clouds_are_refused_with_the_reason(tmp_path):
    path = write_published_file(tmp_path / "xyz.hdf5", xyz_only=True, lengths=(5, 6))
    with pytest.raises(ValueError, match=r"demo_0/obs/point_cloud: expected shape \(T, N, 6\) xyz \+ rgb, got "
                                         r"\(5, 1024, 3\); xyz without rgb"):
        DemoDataset(path, **KW)
    assert any("xyz without rgb" in p for p in validate_file(path).problems)
    assert DemoDataset(path, with_point_cloud=False, **KW).n_frames == 11  # the low-dimensional part still loads
