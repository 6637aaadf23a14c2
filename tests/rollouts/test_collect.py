"""Demo collection: the file matches the schema, only successes are kept, and a killed collection keeps its demos."""

import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from sdp.data.demos import actions_to_env, list_demos, read_demo
from sdp.envs import make_env
from sdp.rollouts.collect import collect_demos


def test_collect_writes_the_schema(tmp_path):
    out = tmp_path / "lift.hdf5"
    res = collect_demos("lift", 2, 15.0, out, seed=4, n_points=128, progress=False)
    assert res.demos == 2 and res.attempts >= 2
    with h5py.File(out, "r") as f:
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["task"] == "lift" and env_args["tilt_deg"] == 15.0 and env_args["seed"] == 4
        assert data.attrs["complete"] and "cam_left" in json.loads(data.attrs["cameras"])
        total = 0
        for name in ("demo_0", "demo_1"):
            g = data[name]
            T = g.attrs["num_samples"]
            total += T
            assert g["obs/point_cloud"].shape == (T, 128, 6)
            assert g["obs/robot0_eef_pos"].shape == (T, 3) and g["obs/robot0_eef_quat"].shape == (T, 4)
            assert g["obs/robot0_gripper_qpos"].shape == (T, 2) and g["actions"].shape == (T, 7)
            assert "robot1_eef_pos" not in g["obs"]
            np.testing.assert_allclose(np.linalg.norm(g["obs/robot0_eef_quat"][()], axis=1), 1.0, atol=1e-6)
            q = g["obs/robot0_gripper_qpos"][()]
            assert np.all(q[:, 0] - q[:, 1] >= -1e-4) and q[0, 0] - q[0, 1] == pytest.approx(0.08, abs=2e-3)
        assert data.attrs["total"] == total
        assert data["demo_0"].attrs["seed"] == 4


def test_recorded_actions_replay_to_success(tmp_path):
    """The stored absolute actions (position + axis-angle + gripper) reproduce the demo when replayed from its seed."""
    out = tmp_path / "bi.hdf5"
    collect_demos("bi-lift", 1, 30.0, out, seed=2, n_points=64, progress=False)
    d = read_demo(out, "demo_0")
    assert d["actions"].shape[1] == 14 and "robot1_eef_quat" in d["obs"]
    env = make_env("bi-lift", 30.0, n_points=64, point_cloud=False)
    try:
        obs, _ = env.reset(seed=int(d["attrs"]["seed"]))
        for t, a in enumerate(actions_to_env(d["actions"], 2)):
            for i in range(2):  # the replay passes through the recorded states
                np.testing.assert_allclose(obs["ee_pos"][i], d["obs"][f"robot{i}_eef_pos"][t], atol=1e-3)
            obs, r, term, trunc, info = env.step(a)
        assert info["success"]
    finally:
        env.close()


def test_killed_collection_keeps_finished_demos(tmp_path):
    out = tmp_path / "killed.hdf5"
    cmd = [sys.executable, "-m", "sdp", "collect", "--task", "lift", "--episodes", "40", "--tilt", "15",
           "--out", str(out), "--seed", "0", "--n-points", "128", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env={**os.environ, "MUJOCO_GL": "egl"})
    n, deadline = 0, time.time() + 120
    try:
        while time.time() < deadline and proc.poll() is None:
            time.sleep(0.3)
            try:
                n = len(list_demos(out))
            except (OSError, KeyError):  # not created yet, or open for writing this instant
                continue
            if n >= 3:
                break
        assert proc.poll() is None, proc.stderr.read().decode()
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert n >= 3, "the collection did not get going"
    names = list_demos(out)
    assert len(names) >= 3
    with h5py.File(out, "r") as f:
        assert not f["data"].attrs["complete"]
    for name in names:  # every listed demo is complete and readable
        d = read_demo(out, name)
        T = d["attrs"]["num_samples"]
        assert d["obs"]["point_cloud"].shape == (T, 128, 6) and d["actions"].shape == (T, 7)
        assert np.isfinite(d["obs"]["point_cloud"]).all()
    # and the collection can be resumed from there
    res = collect_demos("lift", len(names) + 1, 15.0, out, seed=0, n_points=128, resume=True, progress=False)
    assert res.demos == len(names) + 1
    seeds = [int(read_demo(out, k)["attrs"]["seed"]) for k in list_demos(out)]
    assert len(set(seeds)) == len(seeds)


def test_parallel_collection_writes_the_serial_file(tmp_path):
    """With workers, the same demos in the same order (training reads them in file order)."""
    serial, parallel = tmp_path / "serial.hdf5", tmp_path / "parallel.hdf5"
    collect_demos("lift", 3, 15.0, serial, seed=7, n_points=64, progress=False)
    res = collect_demos("lift", 3, 15.0, parallel, seed=7, n_points=64, workers=2, progress=False)
    assert res.demos == 3
    assert list_demos(serial) == list_demos(parallel)
    for name in list_demos(serial):
        a, b = read_demo(serial, name), read_demo(parallel, name)
        assert a["attrs"]["seed"] == b["attrs"]["seed"]
        np.testing.assert_array_equal(a["actions"], b["actions"])
        np.testing.assert_array_equal(a["obs"]["point_cloud"], b["obs"]["point_cloud"])
