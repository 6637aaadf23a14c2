"""LeRobotDataset (v3.0 layout) to and from hdf5: round trips, the layout LeRobot reads, statistics, refusals, crash
safety and the CLI."""

import json

import numpy as np
import pytest
from test_demos import fake_demo

from sdp.data.demos import DemoWriter, env_to_actions, list_demos, read_demo, read_env_args
from sdp.data.lerobot import ACTION_KEY, POINT_CLOUD_KEY, STATE_KEY, from_lerobot, read_info, state_names, to_lerobot

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

ENV_ARGS = {"env_name": "lift", "task": "lift", "tilt_deg": 15.0, "seed": 3}


def _demos(path, rng, arms=2, lengths=(5, 6, 7), states=True):
    w = DemoWriter(path, ENV_ARGS, attrs={"cameras": {"cam": {"K": np.eye(3).tolist()}}})
    for k, T in enumerate(lengths):
        obs, a = fake_demo(rng, T=T, A=arms)
        w.add(obs, env_to_actions(a), attrs={"seed": 3 + k, "episode": {"tilt_deg": 1.5}},
              states=rng.random((T, 4)) if states else None, rewards=rng.random(T))
    w.finish()
    return path


def _assert_same_demos(a_path, b_path, atol=0.0):
    assert list_demos(a_path) == list_demos(b_path)
    assert read_env_args(a_path) == read_env_args(b_path)
    for name in list_demos(a_path):
        a, b = read_demo(a_path, name), read_demo(b_path, name)
        assert a["attrs"] == b["attrs"]
        assert sorted(a["obs"]) == sorted(b["obs"])
        for k in a["obs"]:
            np.testing.assert_allclose(b["obs"][k], a["obs"][k], rtol=0, atol=atol, err_msg=f"{name} obs/{k}")
        for k in ("actions", "rewards", "dones", "states"):
            np.testing.assert_allclose(b[k], a[k], rtol=0, atol=atol, err_msg=f"{name} {k}")


@pytest.mark.parametrize("arms", [1, 2])
def test_float64_round_trip_is_exact(tmp_path, arms):
    src = _demos(tmp_path / "d.hdf5", np.random.default_rng(arms), arms=arms)
    to_lerobot(src, tmp_path / "ds", dtype="float64")
    from_lerobot(tmp_path / "ds", tmp_path / "back.hdf5")
    _assert_same_demos(src, tmp_path / "back.hdf5")
    import h5py

    with h5py.File(tmp_path / "back.hdf5", "r") as f:
        assert json.loads(f["data"].attrs["cameras"]) == {"cam": {"K": np.eye(3).tolist()}}
        assert f["data"].attrs["complete"]


def test_float32_round_trip_is_float32_exact_and_lerobot_side_is_bit_identical(tmp_path):
    src = _demos(tmp_path / "d.hdf5", np.random.default_rng(3))
    to_lerobot(src, tmp_path / "ds")
    from_lerobot(tmp_path / "ds", tmp_path / "back.hdf5")
    _assert_same_demos(src, tmp_path / "back.hdf5", atol=2e-6)  # fake demos are O(1): float32 rounding
    to_lerobot(tmp_path / "back.hdf5", tmp_path / "ds2")
    for f in sorted((tmp_path / "ds" / "data").rglob("*.parquet")):
        assert pq.read_table(f).equals(pq.read_table(tmp_path / "ds2" / f.relative_to(tmp_path / "ds")))
    a, b = (json.loads((tmp_path / d / "meta" / "stats.json").read_text()) for d in ("ds", "ds2"))
    assert a == b


def test_layout_is_lerobots_v3(tmp_path):
    src = _demos(tmp_path / "d.hdf5", np.random.default_rng(4), lengths=(5, 6, 7, 8))
    to_lerobot(src, tmp_path / "ds", fps=10, data_file_mb=0.002)  # about two episodes per data file
    info = read_info(tmp_path / "ds")
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10
    assert info["total_episodes"] == 4 and info["total_frames"] == 26 and info["splits"] == {"train": "0:4"}
    ft = info["features"]
    assert ft[POINT_CLOUD_KEY]["shape"] == [16, 6] and ft[STATE_KEY]["names"] == state_names(2)
    assert ft[ACTION_KEY]["shape"] == [14] and ft["index"]["dtype"] == "int64"
    files = sorted((tmp_path / "ds" / "data").rglob("*.parquet"))
    assert len(files) >= 2, "data_file_mb should have split the data files"
    episodes = pq.read_table(tmp_path / "ds" / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    seen = 0
    for e in episodes:
        path = tmp_path / "ds" / info["data_path"].format(chunk_index=e["data/chunk_index"],
                                                          file_index=e["data/file_index"])
        t = pq.read_table(path).to_pydict()
        rows = [i for i, ep in enumerate(t["episode_index"]) if ep == e["episode_index"]]
        assert len(rows) == e["length"] == e["dataset_to_index"] - e["dataset_from_index"]
        assert [t["index"][i] for i in rows] == list(range(e["dataset_from_index"], e["dataset_to_index"]))
        assert [t["frame_index"][i] for i in rows] == list(range(e["length"]))
        np.testing.assert_allclose([t["timestamp"][i] for i in rows], np.arange(e["length"]) / 10, atol=1e-6)
        assert e["tasks"] == ["lift"] and e["dataset_from_index"] == seen
        seen += e["length"]
    tasks = pq.read_table(tmp_path / "ds" / "meta" / "tasks.parquet")
    pandas_meta = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["__index_level_0__"]
    assert tasks.column("__index_level_0__").to_pylist() == ["lift"] and tasks.column("task_index").to_pylist() == [0]


def test_statistics_are_over_all_frames(tmp_path):
    src = _demos(tmp_path / "d.hdf5", np.random.default_rng(5))
    to_lerobot(src, tmp_path / "ds", dtype="float64")
    stats = json.loads((tmp_path / "ds" / "meta" / "stats.json").read_text())
    demos = [read_demo(src, n) for n in list_demos(src)]
    actions = np.concatenate([d["actions"] for d in demos])
    for s, fn in (("mean", np.mean), ("std", np.std), ("min", np.min), ("max", np.max)):
        np.testing.assert_allclose(stats[ACTION_KEY][s], fn(actions, axis=0), rtol=1e-10, atol=1e-12)
    pc = np.concatenate([d["obs"]["point_cloud"] for d in demos]).astype(np.float64)
    np.testing.assert_allclose(stats[POINT_CLOUD_KEY]["mean"], pc.mean(axis=(0, 1))[None], rtol=1e-6)
    np.testing.assert_allclose(stats[POINT_CLOUD_KEY]["std"], pc.std(axis=(0, 1))[None], rtol=1e-6)
    assert stats[ACTION_KEY]["count"] == [18]


def test_converted_file_trains_like_the_original(tmp_path):
    from sdp.data.dataset import DemoDataset

    src = _demos(tmp_path / "d.hdf5", np.random.default_rng(6), arms=1, lengths=(20, 24))
    to_lerobot(src, tmp_path / "ds", dtype="float64")
    from_lerobot(tmp_path / "ds", tmp_path / "back.hdf5")
    a, b = DemoDataset([src], n_points=16), DemoDataset([tmp_path / "back.hdf5"], n_points=16)
    assert len(a) == len(b)
    idx = np.arange(len(a))
    ba, bb = a.get_batch(idx), b.get_batch(idx)
    for k in ba:
        assert np.array_equal(np.asarray(ba[k]), np.asarray(bb[k])), k


def _edit_info(root, fn):
    path = root / "meta" / "info.json"
    info = json.loads(path.read_text())
    fn(info)
    path.write_text(json.dumps(info))


def test_refusals_name_what_is_wrong(tmp_path):
    src = _demos(tmp_path / "d.hdf5", np.random.default_rng(7), arms=1)
    to_lerobot(src, tmp_path / "ds")
    with pytest.raises(FileExistsError, match="overwrite"):
        to_lerobot(src, tmp_path / "ds")
    with pytest.raises(FileExistsError, match="overwrite"):
        from_lerobot(tmp_path / "ds", src)
    cases = [
        (lambda i: i.update(codebase_version="v2.1"), "codebase_version 'v2.1'.*convert_dataset_v21_to_v30"),
        (lambda i: i["features"].pop(POINT_CLOUD_KEY) and i["features"].update(
            {"observation.images.depth": {"dtype": "video", "shape": [64, 64, 1], "names": None}}),
         "observation.point_cloud' missing.*depth images"),
        (lambda i: i["features"][STATE_KEY].update(names=[f"joint_{k}" for k in range(9)]),
         "lack.*robot0_eef_pos.x.*forward kinematics"),
        (lambda i: i["features"][ACTION_KEY].update(shape=[8]), r"shape \[8\], expected \[7\].*joint-space"),
        (lambda i: i["features"][POINT_CLOUD_KEY].update(shape=[16, 4]), r"shape \[16, 4\], expected \[N, 6\]"),
    ]
    for k, (edit, message) in enumerate(cases):
        root = tmp_path / f"bad{k}"
        to_lerobot(src, root)
        _edit_info(root, edit)
        with pytest.raises(ValueError, match=message):
            from_lerobot(root, tmp_path / f"bad{k}.hdf5")
        assert not (tmp_path / f"bad{k}.hdf5").exists()


def test_delta_actions_are_refused_with_the_conversion(tmp_path):
    """Both ways: an hdf5 with robomimic's delta actions is not written as a LeRobotDataset, and a LeRobotDataset
    whose actions are deltas is not read into an hdf5; the message names the conversion."""
    rng = np.random.default_rng(8)
    w = DemoWriter(tmp_path / "delta.hdf5", ENV_ARGS)
    obs, _ = fake_demo(rng, T=30, A=1)
    obs["robot0_eef_pos"] = obs["robot0_eef_pos"] + 1.0  # grippers far from the (small) action positions
    delta = np.concatenate([rng.uniform(-0.5, 0.5, (30, 6)), rng.choice([-1.0, 1.0], (30, 1))], axis=1)
    w.add(obs, delta)
    w.finish()
    with pytest.raises(ValueError, match="found delta actions.*absolute actions first"):
        to_lerobot(tmp_path / "delta.hdf5", tmp_path / "ds")
    assert not (tmp_path / "ds").exists()
    src = _demos(tmp_path / "d.hdf5", np.random.default_rng(9), arms=1, lengths=(30,))
    to_lerobot(src, tmp_path / "ds")
    path = tmp_path / "ds" / "data/chunk-000/file-000.parquet"
    t = pq.read_table(path)
    state = np.stack(t.column(STATE_KEY).to_pylist())
    t = t.set_column(t.column_names.index(STATE_KEY), STATE_KEY,
                     pa.FixedSizeListArray.from_arrays(pa.array((state + np.r_[[1.0] * 3, [0.0] * 6]).astype(
                         np.float32).reshape(-1)), 9))
    t = t.set_column(t.column_names.index(ACTION_KEY), ACTION_KEY,
                     pa.FixedSizeListArray.from_arrays(pa.array(delta.astype(np.float32).reshape(-1)), 7))
    pq.write_table(t, path)
    with pytest.raises(ValueError, match="found delta actions.*absolute actions first"):
        from_lerobot(tmp_path / "ds", tmp_path / "back.hdf5")
    assert not (tmp_path / "back.hdf5").exists() and not list(tmp_path.glob(".back.hdf5*"))


def test_a_crash_leaves_the_old_dataset_and_no_partial_folder(tmp_path, monkeypatch):
    import sdp.data.lerobot as lr

    src = _demos(tmp_path / "d.hdf5", np.random.default_rng(9))
    to_lerobot(src, tmp_path / "ds")
    before = {p.relative_to(tmp_path): p.read_bytes() for p in (tmp_path / "ds").rglob("*") if p.is_file()}
    calls = []

    def crash(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    real = lr._frame_table
    monkeypatch.setattr(lr, "_frame_table", crash)
    with pytest.raises(KeyboardInterrupt):
        to_lerobot(src, tmp_path / "ds", overwrite=True, dtype="float64")
    after = {p.relative_to(tmp_path): p.read_bytes() for p in (tmp_path / "ds").rglob("*") if p.is_file()}
    assert after == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_cli_converts_both_ways(tmp_path, capsys):
    from sdp.cli import main

    src = _demos(tmp_path / "d.hdf5", np.random.default_rng(10))
    assert main(["convert", str(src), str(tmp_path / "ds"), "--dtype", "float64", "--no-progress",
                 "--task", "lift the cube"]) == 0
    assert json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())["features"][ACTION_KEY]["dtype"] == \
        "float64"
    assert main(["convert", str(tmp_path / "ds"), str(tmp_path / "back.hdf5"), "--no-progress"]) == 0
    _assert_same_demos(src, tmp_path / "back.hdf5")
    assert main(["convert", str(tmp_path / "ds"), str(tmp_path / "back.hdf5"), "--no-progress"]) == 1
    assert "exists" in capsys.readouterr().out
    assert main(["convert", str(tmp_path / "nothing"), str(tmp_path / "x")]) == 2


def _robomimic_file(path, rng, T=12, delta=False):
    """A file laid out as the published point-cloud downloads are: float64 clouds with 0-255 colours, images and joint
    states beside them, simulator states, absolute actions at the gripper (or robomimic's deltas)."""
    import h5py

    from sdp.geometry.rotations import matrix_to_quat, rot_x

    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "Square_D0", "type": 1, "env_kwargs": {}})
        for k in range(2):
            g = data.create_group(f"demo_{k}")
            obs = g.create_group("obs")
            pc = np.concatenate([rng.random((T, 32, 3)), rng.integers(0, 256, (T, 32, 3))], axis=-1)
            obs["point_cloud"] = pc.astype(np.float64)
            obs["agentview_image"] = rng.integers(0, 256, (T, 8, 8, 3)).astype(np.uint8)
            obs["robot0_joint_pos"] = rng.normal(size=(T, 7))
            pos = 0.1 * rng.normal(size=(T, 3)) + np.array([0.0, 0.0, 0.9])
            obs["robot0_eef_pos"] = pos
            obs["robot0_eef_quat"] = np.repeat(matrix_to_quat(rot_x(np.pi))[None], T, axis=0)
            obs["robot0_gripper_qpos"] = np.stack([np.full(T, 0.04), np.full(T, -0.04)], axis=1)
            if delta:
                act = np.concatenate([rng.uniform(-0.5, 0.5, (T, 6)), np.ones((T, 1))], axis=1)
            else:
                act = np.concatenate([pos + 0.005, np.tile([np.pi, 0.0, 0.0], (T, 1)), np.ones((T, 1))], axis=1)
            g["actions"] = act
            g["states"] = rng.normal(size=(T, 5))
            g["rewards"], g["dones"] = np.zeros(T), np.r_[np.zeros(T - 1), 1]
            g.attrs["num_samples"] = T
    return path


def test_a_published_style_file_converts_and_delta_actions_are_refused(tmp_path):
    from sdp.data.dataset import DemoDataset

    src = _robomimic_file(tmp_path / "square_pc_abs.hdf5", np.random.default_rng(11))
    to_lerobot(src, tmp_path / "ds")
    info = read_info(tmp_path / "ds")
    assert info["features"][POINT_CLOUD_KEY]["shape"] == [32, 6] and info["sdp"]["env_args"]["env_name"] == "Square_D0"
    assert "observation.images.agentview" not in info["features"] and "sim_state" in info["features"]
    cloud = np.stack(pq.read_table(tmp_path / "ds" / "data/chunk-000/file-000.parquet")
                     .column(POINT_CLOUD_KEY).to_pylist())
    assert cloud[..., 3:].max() <= 1.0 and cloud[..., 3:].max() > 0.9  # 0-255 colours divided by 255
    from_lerobot(tmp_path / "ds", tmp_path / "back.hdf5")
    with pytest.warns(UserWarning, match="0-255"):
        a = DemoDataset([src], n_points=32)
    b = DemoDataset([tmp_path / "back.hdf5"], n_points=32)
    idx = np.arange(len(a))
    for k, v in a.get_batch(idx).items():  # what training sees is the same (the loader scales colours too)
        np.testing.assert_allclose(np.asarray(b.get_batch(idx)[k]), np.asarray(v), atol=1e-6, err_msg=k)
    bad = _robomimic_file(tmp_path / "square_pc.hdf5", np.random.default_rng(12), delta=True)
    with pytest.raises(ValueError, match="found delta actions.*absolute actions first"):
        to_lerobot(bad, tmp_path / "ds_delta")
    assert not (tmp_path / "ds_delta").exists()
