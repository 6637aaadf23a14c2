"""SIGKILL during demonstration collection: in the middle of an episode, inside the demo writer, and at random moments
of a writer that never stops; every finished demo stays readable, and a resumed collection equals an uninterrupted
one."""

import os
import pathlib
import random
import sys

import h5py
import numpy as np
import pytest
from _subprocess import once_then_after, run_until_then_kill

from sdp.data.dataset import DemoDataset
from sdp.data.demos import list_demos, read_demo
from sdp.data.validate import validate_file
from sdp.rollouts.collect import collect_demos

HERE = pathlib.Path(__file__).resolve().parent


def _assert_same_demos(a, b):
    """Same demo names, arrays and attributes (array level)."""
    assert list_demos(a) == list_demos(b)
    for name in list_demos(a):
        x, y = read_demo(a, name), read_demo(b, name)
        assert x["obs"].keys() == y["obs"].keys()
        for k in x["obs"]:
            np.testing.assert_array_equal(x["obs"][k], y["obs"][k], err_msg=f"{name}/obs/{k}")
        for k in ("actions", "rewards", "dones", "states"):
            np.testing.assert_array_equal(x[k], y[k], err_msg=f"{name}/{k}")
        assert {k: str(v) for k, v in x["attrs"].items()} == {k: str(v) for k, v in y["attrs"].items()}, name


@pytest.mark.parametrize("moment", ["episode", "write"])
def test_sigkill_during_collection_keeps_finished_demos_and_resumes(collected_lift, tmp_path, moment):
    out, marker = tmp_path / "lift.hdf5", tmp_path / "stopped"
    cmd = [sys.executable, str(HERE / "_collect_stopped.py"), "collect", "--task", "lift", "--episodes", "3",
           "--tilt", "15", "--out", str(out), "--seed", "0", "--n-points", "64", "--no-progress"]
    env = {**os.environ, "STOP_AT": moment, "STOP_EPISODE": "2", "STOP_MARKER": str(marker)}
    run_until_then_kill(cmd, marker.is_file, env=env, timeout=180)
    assert list_demos(out) == ["demo_0", "demo_1"]  # the demo in progress is absent, not half there
    report = validate_file(out)
    assert report.ok, report.problems
    assert any("complete = False" in w for w in report.warnings)
    with h5py.File(out, "r") as f:
        assert int(f["data"].attrs["total"]) == sum(int(f["data"][k].attrs["num_samples"])
                                                    for k in ("demo_0", "demo_1"))
    assert DemoDataset(out, horizon=4, n_action_steps=2).n_episodes == 2
    # resumed from the next seed, it equals the uninterrupted collection (collected in another process)
    collect_demos("lift", 3, 15.0, out, seed=0, n_points=64, resume=True, progress=False)
    _assert_same_demos(out, collected_lift)
    assert validate_file(out).summary["complete"] is True


def test_sigkill_at_random_moments_of_a_busy_writer(tmp_path):
    """A writer that only writes (each kill lands inside an hdf5 write): after every kill the file opens and every
    listed demo is complete, with the values it was written with."""
    rng = random.Random(5)
    for trial in range(4):
        out, progress = tmp_path / f"w{trial}.hdf5", tmp_path / f"p{trial}"
        ready = once_then_after(progress.is_file, rng.uniform(0.0, 0.5))
        run_until_then_kill([sys.executable, str(HERE / "_write_demos_forever.py"), str(out), str(progress)], ready)
        names = list_demos(out)
        assert names and names == [f"demo_{k}" for k in range(len(names))]
        for name in names:
            d = read_demo(out, name)
            k, T = int(d["attrs"]["k"]), int(d["attrs"]["num_samples"])
            assert f"demo_{k}" == name and T == 20 + k % 7
            assert d["obs"]["point_cloud"].shape == (T, 256, 6) and np.all(d["obs"]["point_cloud"][..., 0] == k)
            assert d["actions"].shape == (T, 7) and np.all(d["obs"]["robot0_eef_pos"][:, 1] == k)
        assert validate_file(out).ok
