"""The data cache (``DemoDataset(cache=...)``, :mod:`sdp.data.cache`): the same batches as the in-memory loader, keyed
by content and options, crash-safe and safe under concurrent builders, shared arrays for splits and pickles."""

import contextlib
import importlib.util
import json
import os
import pathlib
import pickle
import socket
import subprocess
import sys
import warnings

import h5py
import numpy as np
import pytest
import torch

import sdp.data.cache as cache_mod
import sdp.data.dataset as dataset_mod
from sdp.data.cache import CACHE_ENV, file_digest, open_or_build, resolve_cache_dir
from sdp.data.dataset import DemoDataset

_spec = importlib.util.spec_from_file_location(
    "_demo_files", pathlib.Path(__file__).resolve().parents[1] / "training" / "_demo_files.py")
_demo_files = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_demo_files)
write_demo_file = _demo_files.write_demo_file

SRC = pathlib.Path(__file__).resolve().parents[2] / "src"
KW = dict(n_obs_steps=2, horizon=4, n_action_steps=2)


def _entries(folder: pathlib.Path) -> list[pathlib.Path]:
    return sorted(p for p in folder.iterdir() if p.is_dir() and p.name not in ("digests", "locks"))


def _same_batches(a: DemoDataset, b: DemoDataset, with_point_cloud: bool = True) -> None:
    assert len(a) == len(b) and a.episode_names == b.episode_names and a.n_arms == b.n_arms
    assert a.n_points == b.n_points and np.array_equal(a.lengths, b.lengths)
    rng = np.random.default_rng(0)
    for idx in (np.arange(len(a)), rng.integers(0, len(a), 7), [len(a) - 1, 0, 3, 3]):
        x, y = a.get_batch(idx, with_point_cloud=with_point_cloud), b.get_batch(idx, with_point_cloud=with_point_cloud)
        assert list(x) == list(y)
        for k in x:
            assert x[k].dtype == y[k].dtype == torch.float32 and torch.equal(x[k], y[k]), k
    for i in (0, len(a) - 1):
        assert all(torch.equal(a[i][k], b[i][k]) for k in a[i])


@pytest.mark.parametrize("n_arms", [1, 2])
@pytest.mark.parametrize("with_point_cloud", [True, False])
def test_cached_batches_equal_the_in_memory_ones(tmp_path, n_arms, with_point_cloud):
    f1 = write_demo_file(tmp_path / "a.hdf5", lengths=(5, 7, 3), n_points=32, n_arms=n_arms, point_noise=0.01)
    f2 = write_demo_file(tmp_path / "b.hdf5", lengths=(9, 2), n_points=32, n_arms=n_arms, seed=1, point_noise=0.01)
    memory = DemoDataset([f1, f2], with_point_cloud=with_point_cloud, **KW)
    cold = DemoDataset([f1, f2], with_point_cloud=with_point_cloud, cache=tmp_path / "c", **KW)
    warm = DemoDataset([f1, f2], with_point_cloud=with_point_cloud, cache=tmp_path / "c", **KW)
    assert memory.cache_path is None and cold.cache_path == warm.cache_path
    assert ("point_cloud" in cold.arrays) == with_point_cloud
    assert all(isinstance(a, np.memmap) and not a.flags.writeable for a in warm.arrays.values())
    _same_batches(memory, cold, with_point_cloud)
    _same_batches(memory, warm, with_point_cloud)
    assert "memory-mapped from" in warm.describe() and "in memory" in memory.describe()
    # the splits: the same windows, and the cached ones share the mapped arrays instead of copying them
    for (m, c) in zip(memory.split(2), warm.split(2)):
        _same_batches(m, c, with_point_cloud)
        assert all(np.shares_memory(c.arrays[k], warm.arrays[k]) for k in c.arrays)
    order = [3, 0, 4]
    _same_batches(memory.subset(order), warm.subset(order), with_point_cloud)
    assert all(torch.equal(memory.normalizer_batch()[k], warm.normalizer_batch()[k]) for k in memory.normalizer_batch())


def test_resampled_clouds_and_max_demos_are_cached_as_loaded(tmp_path):
    f = write_demo_file(tmp_path / "a.hdf5", lengths=(6, 8, 4), n_points=40, point_noise=0.05)
    for kw in ({"n_points": 16, "resample": "fps"}, {"n_points": 16, "resample": "random", "seed": 3},
               {"n_points": 64, "resample": "random", "seed": 1}, {"max_demos": 2}):
        memory = DemoDataset(f, **kw, **KW)
        cached = DemoDataset(f, **kw, cache=tmp_path / "c", **KW)
        _same_batches(memory, cached)
    assert len(_entries(tmp_path / "c")) == 4  # one entry per set of options that changes the arrays
    DemoDataset(f, n_points=16, resample="fps", seed=7, cache=tmp_path / "c", **KW)  # the seed only matters to random
    DemoDataset(f, horizon=6, n_action_steps=3, cache=tmp_path / "c")  # windows are not cached: same as max_demos=None
    assert len(_entries(tmp_path / "c")) == 5


def test_a_warm_cache_is_opened_without_reading_the_file_again(tmp_path, monkeypatch):
    f = write_demo_file(tmp_path / "a.hdf5", lengths=(5, 7), n_points=32)
    first = DemoDataset(f, cache="auto", **KW)
    assert first.cache_path.parent == tmp_path / ".sdp_cache"

    def fail(*a, **k):
        raise AssertionError("converted again")

    monkeypatch.setattr(dataset_mod, "_write_layout", fail)
    monkeypatch.setattr(cache_mod, "_sha256_file", fail)  # the digest is remembered under the file's identity
    again = DemoDataset(f, cache="auto", **KW)
    assert again.cache_path == first.cache_path


def test_the_key_is_the_content_not_the_size_and_time(tmp_path):
    """A file rewritten in place with the same size and its modification time set back gets a new entry."""
    f = write_demo_file(tmp_path / "a.hdf5", lengths=(5, 7), n_points=32)
    old = DemoDataset(f, cache=tmp_path / "c", **KW)
    st = os.stat(f)
    with h5py.File(f, "r+") as h:
        h["data/demo_1/obs/robot0_eef_pos"][0, 2] = 0.25  # same size: values change in place
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert os.stat(f).st_size == st.st_size and os.stat(f).st_mtime_ns == st.st_mtime_ns
    new = DemoDataset(f, cache=tmp_path / "c", **KW)
    assert new.cache_path != old.cache_path and len(_entries(tmp_path / "c")) == 2
    _same_batches(DemoDataset(f, **KW), new)
    assert new.arrays["ee_pos"][5, 0, 2] == np.float32(0.25) and old.arrays["ee_pos"][5, 0, 2] == 0.0
    # a byte-identical copy elsewhere (new path, new times) maps the same entry
    copy = tmp_path / "copy.hdf5"
    copy.write_bytes(pathlib.Path(f).read_bytes())
    assert file_digest(copy, tmp_path / "c") == file_digest(f, tmp_path / "c")


def test_a_failed_build_leaves_nothing_and_a_damaged_entry_is_rebuilt(tmp_path, monkeypatch):
    f = write_demo_file(tmp_path / "a.hdf5", lengths=(5, 7, 6), n_points=32)
    real = dataset_mod._write_layout

    def crash_after_writing(folder, *args):
        real(folder, *args)
        raise KeyboardInterrupt("killed while building")

    monkeypatch.setattr(dataset_mod, "_write_layout", crash_after_writing)
    with pytest.raises(KeyboardInterrupt):
        DemoDataset(f, cache=tmp_path / "c", **KW)
    assert _entries(tmp_path / "c") == [] and not list((tmp_path / "c").glob(".tmp-*"))
    monkeypatch.setattr(dataset_mod, "_write_layout", real)
    # a process that died while building (SIGKILL: no clean-up) leaves its temporary folder: it is never used, and
    # the next build removes it
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    good = DemoDataset(f, cache=tmp_path / "c", **KW)
    stale = tmp_path / "c" / f".tmp-{good.cache_path.name}-{socket.gethostname()}-{dead.pid}-0000"
    stale.mkdir()
    (stale / "point_cloud.npy").write_bytes(b"half")
    # an entry whose arrays disagree with its meta.json (damaged on disk) is set aside and built again
    np.save(good.cache_path / "ee_pos.npy", np.zeros((3, 1, 3), np.float32))
    rebuilt = DemoDataset(f, cache=tmp_path / "c", **KW)
    assert rebuilt.cache_path == good.cache_path and not stale.exists()
    _same_batches(DemoDataset(f, **KW), rebuilt)
    assert not list((tmp_path / "c").glob(".t*"))


def test_the_rename_race_without_locks_keeps_one_entry(tmp_path, monkeypatch):
    """Where locks do not work, two builders of one entry both finish: the second discards its own folder."""
    f = write_demo_file(tmp_path / "a.hdf5", lengths=(5, 7), n_points=32)
    monkeypatch.setattr(cache_mod, "_locked", lambda path: contextlib.nullcontext())
    real = dataset_mod._write_layout
    inner, calls = [], []

    def slow_builder(folder, *args):
        calls.append(folder)
        if len(calls) == 1:  # while this build runs, another process (here: a nested call) finishes the same entry
            inner.append(DemoDataset(f, cache=tmp_path / "c", **KW))
        return real(folder, *args)

    monkeypatch.setattr(dataset_mod, "_write_layout", slow_builder)
    outer = DemoDataset(f, cache=tmp_path / "c", **KW)
    assert len(calls) == 2 and outer.cache_path == inner[0].cache_path and len(_entries(tmp_path / "c")) == 1
    assert not list((tmp_path / "c").glob(".tmp-*"))
    _same_batches(inner[0], outer)


_BUILD = """
import sys, numpy as np
sys.path.insert(0, sys.argv[1])
from sdp.data.dataset import DemoDataset
ds = DemoDataset(sys.argv[2], n_obs_steps=2, horizon=4, n_action_steps=2, n_points=16, resample="fps",
                 cache=sys.argv[3])
b = ds.get_batch(np.arange(len(ds)))
print(ds.cache_path, float(sum(v.double().sum() for v in b.values())))
"""


def test_concurrent_processes_build_one_entry(tmp_path):
    f = write_demo_file(tmp_path / "a.hdf5", lengths=(30, 40, 35), n_points=64, point_noise=0.05)
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    procs = [subprocess.Popen([sys.executable, "-c", _BUILD, str(SRC), str(f), str(tmp_path / "c")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    lines = [o[0].split() for o in outs]
    assert lines[0] == lines[1]  # the same entry, the same batches
    assert len(_entries(tmp_path / "c")) == 1 and not list((tmp_path / "c").glob(".tmp-*"))
    memory = DemoDataset(f, n_points=16, resample="fps", **KW)
    b = memory.get_batch(np.arange(len(memory)))
    assert float(lines[0][1]) == pytest.approx(float(sum(v.double().sum() for v in b.values())), rel=0, abs=0)


def test_pickled_cached_dataset_carries_its_entry_not_its_data(tmp_path):
    f = write_demo_file(tmp_path / "a.hdf5", lengths=(50, 60), n_points=128)
    ds = DemoDataset(f, cache=tmp_path / "c", **KW)
    blob = pickle.dumps(ds)
    assert len(blob) < ds.arrays["point_cloud"].nbytes / 10
    back = pickle.loads(blob)
    assert isinstance(back.arrays["point_cloud"], np.memmap)
    _same_batches(ds, back)
    memory = DemoDataset(f, **KW)
    assert len(pickle.dumps(memory)) > memory.arrays["point_cloud"].nbytes  # in memory: pickled with its data


def test_warnings_of_the_conversion_are_given_again_from_a_warm_cache(tmp_path):
    f = write_demo_file(tmp_path / "a.hdf5", lengths=(5, 7), n_points=32)
    with h5py.File(f, "r+") as h:
        h["data/demo_1/obs/point_cloud"][..., 3:] = 128.0
    for _ in range(2):
        with pytest.warns(UserWarning, match=r"demo_1/obs/point_cloud: rgb stored in 0-255 .*divided by 255"):
            ds = DemoDataset(f, cache=tmp_path / "c", **KW)
        assert np.allclose(ds.arrays["point_cloud"][5:, :, 3:], 128.0 / 255.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        DemoDataset(write_demo_file(tmp_path / "clean.hdf5", lengths=(5, 7), n_points=32), cache=tmp_path / "c", **KW)


@pytest.mark.parametrize("case", ["missing key", "not hdf5", "different point counts", "delta actions"])
def test_bad_files_give_the_loaders_errors_and_leave_no_entry(tmp_path, case):
    f = write_demo_file(tmp_path / "a.hdf5", lengths=(5, 7), n_points=32)
    if case == "missing key":
        with h5py.File(f, "r+") as h:
            del h["data/demo_1/obs/robot0_eef_quat"]
    elif case == "not hdf5":
        f.write_bytes(b"demo,step\n" * 50)
    elif case == "different point counts":
        with h5py.File(f, "r+") as h:
            pc = h["data/demo_1/obs/point_cloud"][()]
            del h["data/demo_1/obs/point_cloud"]
            h["data/demo_1/obs/point_cloud"] = pc[:, :20]
    else:
        with h5py.File(f, "r+") as h:
            for name in ("demo_0", "demo_1"):
                a = h[f"data/{name}/actions"]
                a[:, :6] = 0.05
    with pytest.raises((OSError, KeyError, ValueError)) as plain:
        DemoDataset(f, **KW)
    with pytest.raises(type(plain.value)) as cached:
        DemoDataset(f, cache=tmp_path / "c", **KW)
    if case == "different point counts":  # found while streaming, before all demos are read: the same advice
        assert "different point counts" in str(cached.value) and "set n_points" in str(cached.value)
    else:
        assert str(cached.value) == str(plain.value)
    assert _entries(tmp_path / "c") == [] and not list((tmp_path / "c").glob(".tmp-*"))


def test_cache_folder_choice(tmp_path, monkeypatch):
    f = tmp_path / "data" / "a.hdf5"
    for off in ("off", None, "OFF", "none"):
        assert resolve_cache_dir(off, [f]) is None
    monkeypatch.delenv(CACHE_ENV, raising=False)
    assert resolve_cache_dir("auto", [f]) == (tmp_path / "data" / ".sdp_cache").resolve()
    monkeypatch.setattr(cache_mod, "_writable", lambda folder: False)  # a read-only data folder
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert resolve_cache_dir("auto", [f]) == tmp_path / "xdg" / "sdp" / "data"
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "scratch"))
    assert resolve_cache_dir("auto", [f]) == tmp_path / "scratch"
    assert resolve_cache_dir(tmp_path / "mine", [f]) == tmp_path / "mine"


def test_an_unwritable_cache_folder_is_named(tmp_path):
    f = write_demo_file(tmp_path / "a.hdf5", lengths=(5, 7), n_points=32)
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OSError, match=r"cannot create the data cache folder .*file/c"):
        DemoDataset(f, cache=blocker / "c", **KW)


def test_open_or_build_records_sources_and_options(tmp_path):
    f = write_demo_file(tmp_path / "a.hdf5", lengths=(5,), n_points=8)

    def build(folder):
        cache_mod.save_npy(folder / "x.npy", np.arange(6, dtype=np.float32).reshape(3, 2))
        return {"note": 1}

    e = open_or_build(tmp_path / "c", [f], {"n": 1}, build)
    assert e.built and e.arrays["x"].shape == (3, 2) and e.meta["note"] == 1
    meta = json.loads((e.path / "meta.json").read_text())
    assert meta["options"] == {"n": 1} and meta["sources"][0]["sha256"] == file_digest(f, tmp_path / "c")
    assert meta["arrays"] == {"x": {"shape": [3, 2], "dtype": "float32"}}
    again = open_or_build(tmp_path / "c", [f], {"n": 1}, build)
    assert not again.built and again.path == e.path
    assert open_or_build(tmp_path / "c", [f], {"n": 2}, build).path != e.path
