"""Bad demonstration files: the dataset refuses each with an error naming the file, demo and key, ``validate_file``
lists the same problem, and ``sdp validate`` exits non-zero; good files (hand-made and collected) pass."""

import json
import shutil
import tempfile
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
from _demo_files import write_demo_file
from hypothesis import given, settings
from hypothesis import strategies as st

from sdp.cli import main
from sdp.data.dataset import DemoDataset
from sdp.data.validate import quaternion_convention, validate_file
from sdp.geometry.rotations import matrix_to_axis_angle, matrix_to_quat, quat_to_matrix


def _load(path, **kw):
    return DemoDataset(path, n_obs_steps=2, horizon=4, n_action_steps=2, **kw)


def _edit(fn):
    """A case that edits a fresh two-demo file (demo_0: 5 frames, demo_1: 7 frames) in place."""

    def make(path):
        write_demo_file(path, lengths=(5, 7), n_points=32)
        with h5py.File(path, "a") as f:
            fn(f["data"])
        return path

    return make


def _raw(content: bytes):
    def make(path):
        path.write_bytes(content)
        return path

    return make


def _truncated(path):
    write_demo_file(path, lengths=(5, 7), n_points=32)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def _replace(key, fn):
    def edit(data):
        g = data["demo_1"]
        arr = g[key][()]
        del g[key]
        g.create_dataset(key, data=fn(arr))

    return edit


def _set(demo, key, index, value):
    def edit(data):
        data[demo][key][index] = value

    return edit


def _absolute_actions(data):
    """Make the hand-made actions absolute: positions on the gripper (the orientations agree within 3 degrees)."""
    for name in data:
        a = data[name]["actions"][()]
        a[:, :3] = data[name]["obs/robot0_eef_pos"][()]
        data[name]["actions"][...] = a


def _delta_actions(data):
    """Robomimic's delta actions (normalised controller inputs in [-1, 1]) with env_args saying delta control."""
    data.attrs["env_args"] = json.dumps({"env_name": "Lift", "type": 1, "env_kwargs": {
        "controller_configs": {"type": "OSC_POSE", "control_delta": True}}})
    for name in data:
        a = data[name]["actions"][()]
        a[:, :6] = np.clip(0.1 * a[:, :6], -1, 1)
        data[name]["actions"][...] = a


def _scalar_first(data):
    for name in data:
        q = data[name]["obs/robot0_eef_quat"]
        q[...] = q[()][:, [3, 0, 1, 2]]


def _upright(yaw_deg, scalar_first):
    """Grippers upright (fingers down) with a fixed yaw, quaternions stored (x, y, z, w) or (w, x, y, z)."""
    h = np.radians(yaw_deg) / 2
    xyzw = np.array([np.cos(h), np.sin(h), 0.0, 0.0])  # Rz(yaw) Rx(180 deg)

    def edit(data):
        for name in data:
            q = data[name]["obs/robot0_eef_quat"]
            q[...] = np.tile(xyzw[[3, 0, 1, 2]] if scalar_first else xyzw, (q.shape[0], 1))

    return edit


def _damaged_chunk(path):
    write_demo_file(path, lengths=(5, 7), n_points=32)
    with h5py.File(path, "a") as f:
        g = f["data/demo_1/obs"]
        pc = g["point_cloud"][()]
        del g["point_cloud"]
        info = g.create_dataset("point_cloud", data=pc, compression="gzip", chunks=(1, 32, 6)).id.get_chunk_info(2)
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset)
        fh.write(b"\xff" * info.size)
    return path


def _two_arms(path):
    return write_demo_file(path, lengths=(5, 7), n_points=32, n_arms=2)


def _del(*keys):
    def edit(data):
        for k in keys:
            del data[k]

    return edit


# (id, make(path) -> path, error type of DemoDataset, [substrings of its message], DemoDataset kwargs)
CASES = [
    ("text file", _raw(b"demo,step\n0,1\n" * 20), OSError, ["expected an hdf5 file", "no HDF5 signature"], {}),
    ("git lfs pointer", _raw(b"version https://git-lfs.github.com/spec/v1\noid sha256:ab\nsize 9\n"), OSError,
     ["Git LFS pointer"], {}),
    ("torch checkpoint", _raw(b"PK\x03\x04" + b"\0" * 64), OSError, ["zip archive"], {}),
    ("empty file", _raw(b""), OSError, ["empty file"], {}),
    ("truncated file", _truncated, OSError, ["truncated hdf5 file", "bytes of the"], {}),
    ("damaged chunk", _damaged_chunk, OSError, ["demo_1/obs/point_cloud", "cannot be read"], {}),
    ("no data group", lambda p: h5py.File(p, "w").close() or p, KeyError, ["'data'"], {}),
    ("no demos", _edit(_del("demo_0", "demo_1")), ValueError, ["no demonstrations"], {}),
    ("missing actions", _edit(_del("demo_1/actions")), KeyError, ["demo_1", "'actions'"], {}),
    ("missing obs group", _edit(_del("demo_1/obs")), KeyError, ["demo_1", "'obs'"], {}),
    ("missing quaternions", _edit(_del("demo_1/obs/robot0_eef_quat")), KeyError, ["demo_1", "robot0_eef_quat"], {}),
    ("missing point cloud", _edit(_del("demo_1/obs/point_cloud")), KeyError, ["demo_1", "point_cloud"], {}),
    ("obs shorter than actions", _edit(_replace("obs/robot0_eef_pos", lambda a: a[:-1])), ValueError,
     ["demo_1", "robot0_eef_pos", "6 frames", "'actions' has 7"], {}),
    ("point cloud frames", _edit(_replace("obs/point_cloud", lambda a: a[:-2])), ValueError,
     ["demo_1", "point_cloud", "5 frames"], {}),
    ("actions longer than obs", _edit(_replace("actions", lambda a: np.concatenate([a, a[-1:]]))), ValueError,
     ["demo_1", "robot0_eef_pos", "'actions' has 8"], {}),
    ("position with 4 columns", _edit(_replace("obs/robot0_eef_pos", lambda a: np.pad(a, ((0, 0), (0, 1))))),
     ValueError, ["demo_1", "robot0_eef_pos", "(7, 4)"], {}),
    ("xyz without rgb", _edit(_replace("obs/point_cloud", lambda a: a[..., :3])), ValueError,
     ["demo_1", "point_cloud", "(T, N, 6)", "(7, 32, 3)"], {}),
    ("eight action columns", _edit(_replace("actions", lambda a: np.pad(a, ((0, 0), (0, 1))))), ValueError,
     ["demo_1", "actions", "(7, 8)"], {}),
    ("string actions", _edit(_replace("actions", lambda a: a.astype("S8"))), ValueError,
     ["demo_1", "actions", "dtype"], {}),
    ("NaN finger joint", _edit(_set("demo_0", "obs/robot0_gripper_qpos", (2, 0), np.nan)), ValueError,
     ["demo_0", "robot0_gripper_qpos", "NaN"], {}),
    ("inf point", _edit(_set("demo_1", "obs/point_cloud", (3, 4, 1), np.inf)), ValueError,
     ["demo_1", "point_cloud", "inf"], {}),
    ("NaN action", _edit(_set("demo_1", "actions", (6, 3), np.nan)), ValueError, ["demo_1", "actions", "NaN"], {}),
    ("zero quaternion", _edit(_set("demo_1", "obs/robot0_eef_quat", 4, 0.0)), ValueError,
     ["demo_1", "robot0_eef_quat", "zero quaternion"], {}),
    ("num_samples disagrees", _edit(lambda d: d["demo_1"].attrs.__setitem__("num_samples", 9)), ValueError,
     ["demo_1", "num_samples", "9"], {}),
    ("empty demo", _edit(lambda d: [_replace(k, lambda a: a[:0])(d)
                                    for k in ("actions", "obs/robot0_eef_pos", "obs/robot0_eef_quat",
                                              "obs/robot0_gripper_qpos", "obs/point_cloud")]
                         and d["demo_1"].attrs.__setitem__("num_samples", 0)),
     ValueError, ["demo_1", "0 frames"], {}),
    ("scalar-first quaternions (actions tell)", _edit(lambda d: (_absolute_actions(d), _scalar_first(d))), ValueError,
     ["demo_0", "robot0_eef_quat", "(w, x, y, z)", "deg from the actions"], {}),
    ("two-arm file for a one-arm policy", _two_arms, ValueError, ["demo_0", "2 arm(s)", "1 were expected"],
     {"n_arms": 1}),
    ("one-arm file for a two-arm policy", lambda p: write_demo_file(p, lengths=(5, 7), n_points=32), ValueError,
     ["demo_0", "1 arm(s)", "2 were expected"], {"n_arms": 2}),
    ("second arm missing in one demo", lambda p: _two_arms(p) and _edit_file(p, _del(
        "demo_1/obs/robot1_eef_pos", "demo_1/obs/robot1_eef_quat", "demo_1/obs/robot1_gripper_qpos")),
     ValueError, ["demo_1", "1 arm(s)", "2 were expected"], {}),
    ("two arms of actions, one arm of obs", _edit(_replace("actions", lambda a: np.concatenate([a, a], 1))), ValueError,
     ["demo_1", "actions", "(T, 7)", "(7, 14)"], {}),
    ("robomimic delta actions", _edit(_delta_actions), ValueError,
     ["demo_0", "actions", "found delta actions", "robomimic_dataset_conversion.py", "control_delta = true"], {}),
]


def _edit_file(path, fn):
    with h5py.File(path, "a") as f:
        fn(f["data"])
    return path


@pytest.mark.parametrize("name,make,error,needles,kw", CASES, ids=[c[0] for c in CASES])
def test_bad_file_is_refused_naming_demo_and_key(tmp_path, name, make, error, needles, kw):
    path = make(tmp_path / "bad.hdf5")
    with pytest.raises(error) as info:
        _load(path, **kw)
    msg = str(info.value)
    assert str(path) in msg, msg  # the file
    for needle in needles:  # the demo, the key, what was expected and found
        assert needle in msg, f"{needle!r} not in {msg!r}"
    # sdp validate lists it as a problem too (the same demo and key)
    report = validate_file(path, n_arms=kw.get("n_arms"))
    assert not report.ok
    demo_and_key = [n for n in needles
                    if n.startswith("demo_") or n.startswith("robot") or n in ("actions", "point_cloud")]
    assert any(all(n.strip("'") in p for n in demo_and_key) for p in report.problems), report.problems


def test_scalar_first_quaternions_told_by_the_upright_start_only(tmp_path):
    """Without absolute actions only the start pose tells: a problem for sdp validate, a warning when loading (it rests
    on the assumption that grippers start upright)."""
    path = _edit(_upright(60, scalar_first=True))(tmp_path / "wxyz.hdf5")
    with pytest.warns(UserWarning, match=r"demo_0/obs/robot0_eef_quat: expected \(x, y, z, w\).*2 of 2 demos.*start"):
        _load(path)
    problems = validate_file(path).problems
    assert len(problems) == 1 and "data/demo_0/obs/robot0_eef_quat" in problems[0] and "60 deg" in problems[0]


GOOD = [
    ("hand-made", lambda p: write_demo_file(p, lengths=(5, 7), n_points=32)),
    ("hand-made, two arms", _two_arms),
    ("absolute actions", _edit(_absolute_actions)),
    ("upright start, yaw 60", _edit(_upright(60, scalar_first=False))),
    ("upright start, yaw 0, stored scalar-first (undetectable, both readings upright)",
     _edit(_upright(0, scalar_first=True))),
]


@pytest.mark.parametrize("name,make", GOOD, ids=[g[0] for g in GOOD])
def test_good_files_load_and_validate(tmp_path, name, make):
    path = make(tmp_path / "good.hdf5")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no false alarm either
        ds = _load(path)
    assert ds.n_episodes == 2
    report = validate_file(path)
    assert report.ok, report.problems
    s = report.summary
    assert s["demos"] == 2 and s["steps"] == {"total": 12, "min": 5, "mean": 6.0, "max": 7} and s["points"] == [32]
    assert s["arms"] == ds.n_arms and s["env_args"] == {"task": "handmade", "tilt_deg": 0.0}


def test_summary_ranges_and_warnings(tmp_path):
    path = write_demo_file(tmp_path / "d.hdf5", lengths=(5, 7), n_points=32)
    with h5py.File(path, "a") as f:
        f["data"].attrs["complete"] = False
        f["data/demo_1"].attrs["success"] = True
        a = f["data/demo_0/actions"]
        x = a[()]
        x[1, 6] = 2.0
        a[...] = x
    report = validate_file(path)
    assert report.ok
    r = report.summary["ranges"]
    assert r["ee_pos"] == [[0.0, 0.0, 0.0], [6.0, 1.0, 0.0]]  # (t, d, 0) over t < 7, d < 2
    assert r["gripper_command"] == [[-1.0], [2.0]] and r["gripper_opening"] == [[0.0], [0.12]]
    assert report.summary["success"] == {"True": 1} and report.summary["complete"] is False
    w = "\n".join(report.warnings)
    assert "complete = False" in w
    assert "demo_0/actions: arm 0: expected gripper commands in [-1, 1]" in w
    assert "delta actions?" in w  # hand-made actions sit 0.5 m from the gripper


def test_validation_problems_beyond_the_loader(tmp_path):
    """What loads but is certainly wrong: colours outside [0, 1] that are not 0-255 ones, too few points; 0-255
    colours are a warning (the loader divides them by 255)."""
    path = write_demo_file(tmp_path / "d.hdf5", lengths=(5, 7), n_points=8)
    assert "data/demo_0/obs/point_cloud: expected at least 16 points per frame, found 8" in validate_file(path).problems
    path = write_demo_file(tmp_path / "c.hdf5", lengths=(5, 7), n_points=32)
    with h5py.File(path, "a") as f:
        f["data/demo_1/obs/point_cloud"][..., 3:] = 200.0
        f["data/demo_0/obs/point_cloud"][..., 3] = -0.5
    report = validate_file(path)
    problems = "\n".join(report.problems)
    assert "data/demo_0/obs/point_cloud: expected rgb in [0, 1], found [-0.5, 0.5]" in problems
    assert "data/demo_1/obs/point_cloud" not in problems
    assert any("data/demo_1/obs/point_cloud" in w and "0-255 colours" in w for w in report.warnings), report.warnings


def test_cli_exit_status_and_output(tmp_path, capsys):
    good = write_demo_file(tmp_path / "good.hdf5", lengths=(5, 7), n_points=32)
    bad = _edit(_del("demo_1/actions"))(tmp_path / "bad.hdf5")
    assert main(["validate", str(good)]) == 0
    out = capsys.readouterr().out
    assert f"{good}: OK" in out and "steps        12 in all; per demo 5 / 6.0 / 7" in out and "problems     none" in out
    assert main(["validate", str(good), str(bad)]) == 1
    out = capsys.readouterr().out
    assert f"{bad}: PROBLEMS" in out and "data/demo_1/actions: missing" in out and "1 of 2 file(s) OK" in out
    assert main(["validate", "--json", str(bad)]) == 1
    rec = json.loads(capsys.readouterr().out)
    assert rec["ok"] is False and rec["summary"]["demos"] == 2 and any("demo_1/actions" in p for p in rec["problems"])


def test_collected_file_validates_and_its_scalar_first_copy_is_refused(collected_lift, tmp_path):
    report = validate_file(collected_lift)
    assert report.ok and not report.warnings, (report.problems, report.warnings)
    s = report.summary
    assert s["demos"] == 3 and s["arms"] == 1 and s["points"] == [64] and s["complete"] is True
    assert s["env_args"]["task"] == "lift" and s["env_args"]["tilt_deg"] == 15.0
    assert s["quaternions"]["votes"] == {"xyzw": 3, "wxyz": 0} and s["quaternions"]["strong_votes"] == 3
    assert s["rewards"] == {"demos": 3, "last_positive": 3}
    copy = tmp_path / "wxyz.hdf5"
    shutil.copy(collected_lift, copy)
    _edit_file(copy, _scalar_first)
    assert len([p for p in validate_file(copy).problems if "(w, x, y, z)" in p]) == 3
    with pytest.raises(ValueError, match=r"demo_0/obs/robot0_eef_quat: expected \(x, y, z, w\).*and 2 more"):
        _load(copy)
    _load(collected_lift)


def test_quaternion_vote_needs_absolute_actions():
    """Delta actions (near the identity) must not vote: an upright (1, 0, 0, 0) read scalar-first is the identity."""
    T = 20
    q = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))  # upright, yaw 0, stored correctly
    pos = np.zeros((T, 3)) + [0.5, 0.0, 0.2]
    c = quaternion_convention(q, pos, 0.01 * np.ones((T, 3)), np.tile(np.eye(3), (T, 1, 1)))
    assert c.action_deg is None and not c.strong and c.vote == "xyzw"  # only the upright start votes
    scalar_first = q[:, [3, 0, 1, 2]]  # (0, 1, 0, 0): upright too, so no vote from the start either
    c = quaternion_convention(scalar_first, pos, 0.01 * np.ones((T, 3)), np.tile(np.eye(3), (T, 1, 1)))
    assert c.vote is None
    c = quaternion_convention(q, pos, pos, np.tile(np.diag([1.0, -1.0, -1.0]), (T, 1, 1)))
    assert c.strong and c.vote == "xyzw" and c.action_deg[0] < 1e-6


def test_file_locked_by_a_writer(tmp_path):
    """A file another process holds open for writing (a collection in the middle of a demo) is refused as locked."""
    import subprocess
    import sys
    import time

    path, marker = write_demo_file(tmp_path / "busy.hdf5", lengths=(5, 7), n_points=32), tmp_path / "open"
    holder = ("import h5py, pathlib, sys, time\nf = h5py.File(sys.argv[1], 'a')\n"
              "pathlib.Path(sys.argv[2]).write_text('')\ntime.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, "-c", holder, str(path), str(marker)])
    try:
        deadline = time.monotonic() + 60
        while not marker.is_file():
            assert proc.poll() is None and time.monotonic() < deadline, "the writer did not start"
            time.sleep(0.02)
        with pytest.raises(OSError, match=r"busy.hdf5: locked by another process"):
            _load(path)
        assert "locked by another process" in validate_file(path).problems[0]
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert _load(path).n_episodes == 2  # readable once the writer is gone


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return quat_to_matrix(q / np.linalg.norm(q))


# fixed examples: the start vote misfires for 0.14 % of random starts
@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), n_demos=st.integers(1, 3), arms=st.integers(1, 2), upright=st.booleans(),
       delta=st.booleans())
def test_valid_random_files_never_raise_and_validate_clean(seed, n_demos, arms, upright, delta):
    """Files as a collector writes them (random start orientations or upright ones, a random walk, absolute actions
    near the current pose, quaternion signs flipped at random): no error, no problem, no NaN; with robomimic's delta
    actions instead, refused by both."""
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "random.hdf5"
        with h5py.File(path, "w") as f:
            data = f.create_group("data")
            data.attrs["env_args"] = json.dumps({"task": "random"})
            for k in range(n_demos):
                T = int(rng.integers(1, 30))
                g = data.create_group(f"demo_{k}")
                g.attrs["num_samples"] = T
                acts = []
                for i in range(arms):
                    yaw = rng.uniform(-np.pi, np.pi)
                    c, s_ = np.cos(yaw), np.sin(yaw)
                    R = (np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1.0]]) @ np.diag([1.0, -1.0, -1.0]) if upright
                         else _random_rotation(rng))
                    Rs, p = [], rng.uniform(-0.3, 0.3, 3)
                    for _ in range(T):  # a random walk of small turns
                        w = rng.normal(0, 0.05, 3)
                        R = R @ quat_to_matrix(np.r_[np.sin(np.linalg.norm(w) / 2) * w / np.linalg.norm(w),
                                                      np.cos(np.linalg.norm(w) / 2)])
                        Rs.append(R)
                    Rs = np.stack(Rs)
                    pos = p + np.cumsum(rng.normal(0, 0.005, (T, 3)), 0)
                    q = matrix_to_quat(Rs) * rng.choice([-1.0, 1.0], size=(T, 1))
                    g.create_dataset(f"obs/robot{i}_eef_pos", data=pos)
                    g.create_dataset(f"obs/robot{i}_eef_quat", data=q)
                    g.create_dataset(f"obs/robot{i}_gripper_qpos", data=np.tile([0.03, -0.03], (T, 1)))
                    if delta:
                        a = np.concatenate([rng.uniform(-1, 1, (T, 3)), rng.normal(0, 0.05, (T, 3))], -1)
                    else:
                        a = np.concatenate([pos + rng.normal(0, 0.005, (T, 3)), matrix_to_axis_angle(Rs)], -1)
                    acts.append(np.concatenate([a, rng.choice([-1.0, 1.0], (T, 1))], -1))
                g.create_dataset("actions", data=np.concatenate(acts, -1))
                pc = np.concatenate([rng.uniform(-0.5, 0.5, (T, 32, 3)), rng.uniform(0, 1, (T, 32, 3))], -1)
                g.create_dataset("obs/point_cloud", data=pc.astype(np.float32))
        report = validate_file(path)
        if delta:  # robomimic's normalised deltas: refused, naming the conversion to absolute actions
            assert not report.ok and all("delta actions" in p for p in report.problems), report.problems
            with pytest.raises(ValueError, match=r"found delta actions.*robomimic_dataset_conversion"):
                _load(path)
            return
        assert report.ok, report.problems
        assert report.summary["quaternions"]["votes"]["wxyz"] == 0
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            ds = _load(path)
        batch = ds.get_batch(np.arange(len(ds)))
        assert all(bool(np.isfinite(v.numpy()).all()) for v in batch.values())
