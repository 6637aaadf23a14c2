"""robomimic-style hdf5 demos: round trip, action conversions, resume, refusing to overwrite."""

import json

import h5py
import numpy as np
import pytest

from sdp.data.demos import DemoWriter, actions_to_env, env_to_actions, list_demos, read_demo, read_env_args
from sdp.geometry.rotations import matrix_to_quat, rot_x, rot_z


def fake_demo(rng, T=7, A=2, N=16):
    obs = {"point_cloud": rng.random((T, N, 6)).astype(np.float32)}
    for i in range(A):
        obs[f"robot{i}_eef_pos"] = rng.normal(size=(T, 3))
        obs[f"robot{i}_eef_quat"] = matrix_to_quat(np.stack([rot_z(a) @ rot_x(1.0) for a in rng.random(T)]))
        obs[f"robot{i}_gripper_qpos"] = np.stack([rng.random(T) * 0.04, -rng.random(T) * 0.04], axis=1)
    R = np.stack([[rot_z(a) @ rot_x(b) for a, b in rng.random((A, 2)) * 3] for _ in range(T)])  # (T, A, 3, 3)
    env_actions = np.concatenate([rng.normal(size=(T, A, 3)), np.swapaxes(R, -1, -2).reshape(T, A, 9),
                                  rng.choice([-1.0, 1.0], size=(T, A, 1))], axis=-1)
    return obs, env_actions


def test_action_conversion_round_trip():
    rng = np.random.default_rng(0)
    _, a = fake_demo(rng)
    f = env_to_actions(a)
    assert f.shape == (7, 14)
    np.testing.assert_allclose(actions_to_env(f, 2), a, atol=1e-10)
    np.testing.assert_allclose(f[:, 6], a[:, 0, 12])  # gripper command of arm 0


def test_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    path = tmp_path / "demos.hdf5"
    args = {"env_name": "lift", "task": "lift", "tilt_deg": 15.0, "seed": 3}
    w = DemoWriter(path, args, attrs={"cameras": {"cam": {"K": np.eye(3).tolist()}}})
    written = []
    for k in range(3):
        obs, a = fake_demo(rng, T=5 + k)
        w.add(obs, env_to_actions(a), attrs={"seed": 3 + k, "episode": {"tilt_deg": 1.5}},
              states=rng.random((5 + k, 4)))
        written.append((obs, env_to_actions(a)))
    w.finish()
    assert list_demos(path) == ["demo_0", "demo_1", "demo_2"]
    assert read_env_args(path) == args
    with h5py.File(path, "r") as f:
        assert f["data"].attrs["total"] == 5 + 6 + 7 and f["data"].attrs["complete"]
        assert json.loads(f["data"].attrs["cameras"])["cam"]["K"][0] == [1.0, 0.0, 0.0]
        assert f["data/demo_1/obs/point_cloud"].dtype == np.float32
    for k, (obs, actions) in enumerate(written):
        d = read_demo(path, f"demo_{k}")
        assert d["attrs"]["num_samples"] == 5 + k and d["attrs"]["seed"] == 3 + k
        assert json.loads(d["attrs"]["episode"]) == {"tilt_deg": 1.5}
        np.testing.assert_array_equal(d["actions"], actions)
        for key, v in obs.items():
            np.testing.assert_array_equal(d["obs"][key], v)
        assert d["dones"][-1] == 1 and d["dones"][:-1].sum() == 0 and d["states"].shape == (5 + k, 4)


def test_refuses_to_overwrite_and_resumes(tmp_path):
    rng = np.random.default_rng(2)
    path = tmp_path / "d.hdf5"
    args = {"task": "lift", "seed": 0}
    w = DemoWriter(path, args)
    obs, a = fake_demo(rng, A=1)
    w.add(obs, env_to_actions(a))
    with pytest.raises(FileExistsError):
        DemoWriter(path, args)
    with pytest.raises(ValueError, match="env_args"):
        DemoWriter(path, {"task": "stack", "seed": 0}, mode="a")
    w2 = DemoWriter(path, args, mode="a")
    assert w2.n_demos == 1
    w2.add(obs, env_to_actions(a))
    assert list_demos(path) == ["demo_0", "demo_1"]
    with pytest.raises(ValueError, match="rows"):
        w2.add({"point_cloud": obs["point_cloud"][:3]}, env_to_actions(a))
    DemoWriter(path, args, overwrite=True)
    assert list_demos(path) == []


def test_writer_waits_for_a_reader_in_another_process(tmp_path):
    import subprocess
    import sys
    import time

    path = tmp_path / "locked.hdf5"
    w = DemoWriter(path, {"task": "lift"})
    code = (f"import h5py, time; f = h5py.File({str(path)!r}, 'r'); print('open', flush=True); "
            "time.sleep(0.8); f.close()")
    reader = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    try:
        assert reader.stdout.readline().strip() == b"open"
        t = time.monotonic()
        obs, a = fake_demo(np.random.default_rng(0), A=1)
        w.add(obs, env_to_actions(a))
        assert time.monotonic() - t > 0.2  # it waited for the reader's lock instead of failing
    finally:
        reader.wait()
    assert list_demos(path) == ["demo_0"]
