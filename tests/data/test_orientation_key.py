"""Observed against commanded gripper frames: robosuite writes ``robot0_eef_quat`` for its hand body, a constant
quarter turn about the approach axis from the grip site its controller tracks (``robot0_eef_quat_site``). The
validator reports a constant offset as harmless and names the other key, warns when the offset is not constant, and
the loader, the cache and training read another key by option."""

import importlib.util
import pathlib
import re
import shutil

import h5py
import numpy as np
import pytest

from sdp.cli import main
from sdp.data.dataset import DemoDataset
from sdp.data.episodes import load_episodes
from sdp.data.validate import describe_offset, orientation_offset, validate_file
from sdp.geometry.rotations import matrix_to_quat, quat_to_matrix, rot_z
from sdp.training import TrainConfig

_spec = importlib.util.spec_from_file_location(
    "_demo_files", pathlib.Path(__file__).resolve().parents[1] / "training" / "_demo_files.py")
_demo_files = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_demo_files)

KW = dict(n_obs_steps=2, horizon=8, n_action_steps=4)


def _rewrite_orientations(path, angle_of_frame):
    """Keep each demo's orientation as ``robot0_eef_quat_site``; store ``robot0_eef_quat`` turned about the gripper's
    z axis by ``angle_of_frame(T) (T,)`` radians."""
    with h5py.File(path, "r+") as f:
        for name in f["data"]:
            obs = f["data"][name]["obs"]
            q = obs["robot0_eef_quat"][()]
            R = quat_to_matrix(q)
            turned = R @ np.stack([rot_z(a) for a in angle_of_frame(len(q))])
            del obs["robot0_eef_quat"]
            obs.create_dataset("robot0_eef_quat", data=matrix_to_quat(turned))
            obs.create_dataset("robot0_eef_quat_site", data=q)
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("offset")
    base = _demo_files.write_published_file(d / "site.hdf5")
    shutil.copy(base, d / "hand.hdf5")
    shutil.copy(base, d / "wobble.hdf5")
    _rewrite_orientations(d / "hand.hdf5", lambda T: np.full(T, np.pi / 2))
    _rewrite_orientations(d / "wobble.hdf5", lambda T: np.linspace(0.0, 2.0, T))
    return {k: d / f"{k}.hdf5" for k in ("site", "hand", "wobble")}


def test_offset_of_a_known_rotation():
    rng = np.random.default_rng(0)
    R = np.stack([quat_to_matrix(q / np.linalg.norm(q)) for q in rng.normal(size=(20, 4))])
    D, spread = orientation_offset(R, R @ rot_z(0.7))
    np.testing.assert_allclose(D, rot_z(0.7), atol=1e-9)
    assert spread < 1e-6


def test_constant_offset_is_reported_as_harmless_and_names_the_other_key(files, capsys):
    report = validate_file(files["hand"])
    assert report.ok and not report.warnings, (report.problems, report.warnings)
    off = report.summary["orientation_offset"]
    assert off["constant"] and off["deg"] == pytest.approx(90.0, abs=2.0) and off["demos"] == 3
    assert "gripper's -z axis" in off["about"] and off["other_keys"] == ["robot0_eef_quat_site"]
    assert main(["validate", str(files["hand"])]) == 0
    out = capsys.readouterr().out
    assert re.search(r"constant (89|90|91)\.\d deg about the gripper.s -z axis", out) and "robot0_eef_quat_site" in out
    # read through the other key the frames agree
    site = validate_file(files["hand"], orientation_key="eef_quat_site").summary["orientation_offset"]
    assert site["deg"] < 2.0 and "agree" in describe_offset(site)


def test_an_offset_that_is_not_constant_is_a_warning(files):
    report = validate_file(files["wobble"])
    assert report.ok
    assert any("not a fixed frame of the gripper" in w and "robot0_eef_quat" in w for w in report.warnings)
    assert not report.summary["orientation_offset"]["constant"]
    assert not validate_file(files["site"]).warnings


@pytest.mark.parametrize("cache", ["off", "auto"])
def test_the_loader_reads_another_orientation_key(files, cache, tmp_path):
    where = tmp_path if cache == "auto" else "off"
    ref = DemoDataset(files["site"], **KW, cache="off")
    hand = DemoDataset(files["hand"], **KW, cache=str(where))
    site = DemoDataset(files["hand"], **KW, cache=str(where), orientation_key="eef_quat_site")
    np.testing.assert_array_equal(site.arrays["ee_rot"], ref.arrays["ee_rot"])
    for k in ("ee_pos", "gripper", "action"):
        np.testing.assert_array_equal(site.arrays[k], ref.arrays[k])
    np.testing.assert_allclose(hand.arrays["ee_rot"], ref.arrays["ee_rot"] @ rot_z(np.pi / 2).astype(np.float32),
                               atol=1e-5)
    if cache == "auto":
        assert hand.cache_path != site.cache_path  # the key is part of the entry


def test_a_missing_or_bad_orientation_key_is_named(files):
    with pytest.raises(KeyError, match="robot0_eef_quat_hand"):
        load_episodes(files["hand"], orientation_key="eef_quat_hand")
    with pytest.raises(ValueError, match="orientation_key"):
        TrainConfig(data=[str(files["hand"])], out="x", orientation_key="robot0_eef_quat")
    assert TrainConfig(data=[str(files["hand"])], out="x", orientation_key="eef_quat_site").orientation_key == \
        "eef_quat_site"
