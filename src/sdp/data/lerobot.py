"""Demonstration files to and from LeRobotDataset's v3.0 layout, written and read with ``pyarrow`` alone (no
``lerobot``, ``datasets`` or ``pandas`` needed on either side).

A folder written by :func:`to_lerobot` from a robomimic-style hdf5 of :mod:`sdp.data.demos` (``A`` arms, ``N``
points, ``T`` frames per episode; world frame, metres)::

    meta/info.json                            codebase_version "v3.0", fps, features, totals, paths; "sdp": the
                                              hdf5's env_args and file attributes, the layouts below
    meta/stats.json                           per feature: min, max, mean, std, count (over all frames)
    meta/tasks.parquet                        one row per task: task_index, the task string as the (pandas) index
    meta/episodes/chunk-000/file-000.parquet  one row per episode: episode_index, tasks, length, data/chunk_index,
                                              data/file_index, dataset_from_index, dataset_to_index,
                                              meta/episodes/chunk_index, meta/episodes/file_index, stats/KEY/STAT,
                                              sdp/demo (the hdf5 demo's name), sdp/attrs (its attributes, JSON)
    data/chunk-CCC/file-FFF.parquet           one row per frame, whole episodes per file (a new file past
                                              ``data_files_size_in_mb``, 1000 files per chunk), columns:

        observation.point_cloud  (N, 6)     xyz, rgb in [0, 1]             (``obs/point_cloud``)
        observation.state        (9 A,)     per arm: eef_pos (3), eef_quat (4, x y z w), gripper_qpos (2)
        action                   (7 A,)     per arm: absolute position (3), axis-angle (3, radians), gripper command
                                            (-1 open, +1 closed); the hdf5's ``actions``, unchanged
        sim_state                (S,)       the simulator state (only where every demo has ``states``; no
                                            ``observation.`` prefix, so LeRobot's policies do not take it as input)
        next.reward (1,), next.done (1,)    ``rewards`` (in the action's dtype), ``dones``
        timestamp, frame_index, episode_index, index, task_index           LeRobot's bookkeeping

``observation.state`` and ``action`` are float32 by default (LeRobot's convention; the hdf5 holds float64, so the
round trip hdf5 -> LeRobot -> hdf5 is exact to float32), or float64 with ``dtype="float64"`` (exact). The point cloud
is float32 in both. The point cloud's statistics are per channel over all frames and points, shape ``(1, 6)``, so
that they broadcast over the ``(N, 6)`` feature (LeRobot keeps image statistics per channel in the same way).

:func:`from_lerobot` reads such a folder back into an hdf5 that ``sdp train`` takes, and reads other LeRobotDatasets
of the v3.0 layout that hold what SDP needs: a world-frame point cloud ``observation.point_cloud (N, 6)`` (or
``(N, 3)``, coloured grey), end-effector poses in ``observation.state`` named as above (``robot0_eef_pos.x``, ...:
see :func:`state_names`), and absolute end-effector actions in ``action`` (``7 A`` columns). Delta actions are
refused with the conversion they need (:func:`sdp.data.episodes.delta_action_distance`, as for hdf5 files), and so
are joint-space actions and depth images (not converted here: no camera model is read).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sdp._atomic import atomic_folder

from .episodes import RGB_255_MIN, delta_action_distance, delta_action_message

__all__ = ["CODEBASE_VERSION", "POINT_CLOUD_KEY", "STATE_KEY", "ACTION_KEY", "SIM_STATE_KEY", "to_lerobot",
           "from_lerobot", "read_info", "state_names", "action_names", "is_lerobot_dataset"]

CODEBASE_VERSION = "v3.0"
POINT_CLOUD_KEY = "observation.point_cloud"
STATE_KEY = "observation.state"
ACTION_KEY = "action"
SIM_STATE_KEY = "sim_state"
DEFAULT_FPS = 20  # the benchmark's control rate (docs/benchmark.md)
CHUNKS_SIZE = 1000  # files per chunk folder, LeRobot's default
DATA_FILE_MB = 100  # LeRobot's default size of one data file
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
FORMAT = 1  # version of this converter's "sdp" block in info.json
_STATE_PARTS = (("eef_pos", ("x", "y", "z")), ("eef_quat", ("x", "y", "z", "w")), ("gripper_qpos", ("0", "1")))
_ACTION_PARTS = (("pos", ("x", "y", "z")), ("axis_angle", ("x", "y", "z")), ("gripper", ("",)))


def _pa():
    try:
        import pyarrow as pa
        import pyarrow.compute  # noqa: F401  (pa.compute)
        import pyarrow.parquet as pq
    except ImportError as e:  # pragma: no cover - pyarrow comes with the dev extra
        raise ImportError("LeRobotDataset conversion needs pyarrow: pip install 'spherical-diffusion-policy[lerobot]'"
                          ) from e
    return pa, pq


def state_names(n_arms: int) -> list[str]:
    """Names of ``observation.state``'s columns: ``robot{i}_eef_pos.x`` ... ``robot{i}_gripper_qpos.1`` per arm."""
    return [f"robot{i}_{part}.{c}" for i in range(n_arms) for part, cs in _STATE_PARTS for c in cs]


def action_names(n_arms: int) -> list[str]:
    """Names of ``action``'s columns: ``robot{i}_pos.x`` ... ``robot{i}_gripper`` per arm."""
    return [f"robot{i}_{part}" + (f".{c}" if c else "") for i in range(n_arms) for part, cs in _ACTION_PARTS
            for c in cs]


def is_lerobot_dataset(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a folder with ``meta/info.json``."""
    return (Path(path) / "meta" / "info.json").is_file()


def read_info(root: str | os.PathLike) -> dict:
    """``meta/info.json`` of a LeRobotDataset folder, checked to be of the v3 layout."""
    path = Path(root) / "meta" / "info.json"
    if not path.is_file():
        raise FileNotFoundError(f"{root} is not a LeRobotDataset folder: no meta/info.json")
    info = json.loads(path.read_text())
    version = str(info.get("codebase_version", ""))
    if not version.startswith("v3."):
        raise ValueError(f"{path}: codebase_version {version or 'missing'!r}, expected 'v3.x'; convert older "
                         "datasets with LeRobot's own tool first (python -m lerobot.datasets.v30."
                         "convert_dataset_v21_to_v30 --repo-id=...)")
    return info


# ----------------------------------------------------------------------------------------------------------------
# arrays <-> arrow columns


def _column(pa, arr: np.ndarray):
    """An arrow column of ``arr`` (rows first): scalars, fixed-size lists for one axis, nested lists for two (the
    storage of ``datasets``' ``Array2D``)."""
    arr = np.ascontiguousarray(arr)
    if arr.ndim == 1:
        return pa.array(arr)
    if arr.ndim == 2:
        return pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), arr.shape[1])
    if arr.ndim == 3:
        T, N, C = arr.shape
        inner = pa.ListArray.from_arrays(pa.array(np.arange(0, T * N * C + 1, C, dtype=np.int32)),
                                         pa.array(arr.reshape(-1)))
        return pa.ListArray.from_arrays(pa.array(np.arange(0, T * N + 1, N, dtype=np.int32)), inner)
    raise ValueError(f"no arrow column for an array of shape {arr.shape}")


def _array(col, shape: Sequence[int], dtype) -> np.ndarray:
    """Rows of an arrow column as an array ``(rows, *shape)`` (``shape`` the feature's shape; ``(1,)`` for
    scalars)."""
    col = col.combine_chunks() if hasattr(col, "combine_chunks") else col
    values = col
    for _ in range(len(shape) if tuple(shape) != (1,) else 0):
        values = values.flatten()
    out = values.to_numpy(zero_copy_only=False).astype(dtype, copy=False)
    rows = len(col)
    return out.reshape((rows, *shape)) if tuple(shape) != (1,) else out.reshape(rows)


def _stats(x: np.ndarray, axes: tuple[int, ...]) -> dict[str, np.ndarray]:
    """min, max, mean, std, count of ``x`` over ``axes`` (kept for all but the first, LeRobot's shapes)."""
    x = x.astype(np.float64)
    keep = tuple(a for a in axes if a != 0)
    out = {}
    for name, fn in (("min", np.min), ("max", np.max), ("mean", np.mean), ("std", np.std)):
        v = fn(x, axis=axes, keepdims=True)
        out[name] = v.reshape(v.shape[1:]) if keep else v.reshape(x.shape[1:])
    out["count"] = np.array([x.shape[0]])
    return out


def _merge_stats(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Statistics of the union of the frames that ``parts`` describe (weighted mean and pooled variance)."""
    n = np.array([p["count"][0] for p in parts], dtype=np.float64)
    w = n / n.sum()
    mean = sum(wi * p["mean"] for wi, p in zip(w, parts))
    var = sum(wi * (p["std"] ** 2 + (p["mean"] - mean) ** 2) for wi, p in zip(w, parts))
    return {"min": np.min([p["min"] for p in parts], axis=0), "max": np.max([p["max"] for p in parts], axis=0),
            "mean": mean, "std": np.sqrt(var), "count": np.array([int(n.sum())])}


def _stats_axes(key: str) -> tuple[int, ...]:
    """Frames (and, for the point cloud, points) are pooled; each channel keeps its own statistics."""
    return (0, 1) if key == POINT_CLOUD_KEY else (0,)


def _write_parquet(pq, table, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _tasks_table(pa, tasks: list[str]):
    """``meta/tasks.parquet`` as pandas writes a frame indexed by the task strings (LeRobot reads it with
    ``pandas.read_parquet`` and looks tasks up by index)."""
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                     "numpy_type": "int64", "metadata": None},
                    {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode",
                     "numpy_type": "object", "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    schema = pa.schema([("task_index", pa.int64()), ("__index_level_0__", pa.string())],
                       metadata={b"pandas": json.dumps(pandas_meta).encode()})
    return pa.table({"task_index": np.arange(len(tasks), dtype=np.int64), "__index_level_0__": tasks},
                    schema=schema)


def _read_tasks(pq, root: Path) -> list[str]:
    """Task strings by task_index from ``meta/tasks.parquet`` (the index column that pandas wrote, or a ``task``
    column)."""
    path = root / "meta" / "tasks.parquet"
    if not path.is_file():
        return []
    t = pq.read_table(path)
    names = t.column_names
    key = next((k for k in ("__index_level_0__", "task") if k in names), None)
    if key is None:
        meta = json.loads((t.schema.metadata or {}).get(b"pandas", b"{}"))
        key = next((k for k in meta.get("index_columns", []) if isinstance(k, str) and k in names), None)
    if key is None or "task_index" not in names:
        return []
    order = np.asarray(t.column("task_index").to_pylist())
    out = [""] * (int(order.max()) + 1 if len(order) else 0)
    for i, s in zip(order, t.column(key).to_pylist()):
        out[int(i)] = s
    return out


# ----------------------------------------------------------------------------------------------------------------
# hdf5 -> LeRobotDataset


def _feature(dtype: str, shape: Sequence[int], names) -> dict:
    return {"dtype": dtype, "shape": list(shape), "names": names}


def _plain(v):
    """An hdf5 attribute as a JSON value."""
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


class _DataFiles:
    """Frame tables gathered into ``data/chunk-CCC/file-FFF.parquet`` files of whole episodes, a new file once one
    holds ``limit_mb`` megabytes (arrow's in-memory size, about the uncompressed size)."""

    def __init__(self, pa, pq, root: Path, limit_mb: float):
        self.pa, self.pq, self.root, self.limit = pa, pq, root, limit_mb * 1e6
        self.tables: list[Any] = []
        self.bytes, self.index = 0, 0

    @property
    def where(self) -> tuple[int, int]:
        """(chunk index, file index) of the file the next episode goes to."""
        return self.index // CHUNKS_SIZE, self.index % CHUNKS_SIZE

    def add(self, table) -> tuple[int, int]:
        if self.tables and self.bytes + table.nbytes > self.limit:
            self.flush()
        self.tables.append(table)
        self.bytes += table.nbytes
        return self.where

    def flush(self) -> None:
        if not self.tables:
            return
        chunk, file = self.where
        _write_parquet(self.pq, self.pa.concat_tables(self.tables),
                       self.root / DATA_PATH.format(chunk_index=chunk, file_index=file))
        self.tables, self.bytes, self.index = [], 0, self.index + 1


def _episode_columns(d: Mapping[str, Any], where: str, A: int, dtype: np.dtype, with_states: bool
                     ) -> dict[str, np.ndarray]:
    """The per-frame features of one hdf5 demo (``read_demo``'s dict) in the layout of the module docstring; colours
    stored 0-255 (some published files) divided by 255 as the training loader does, delta actions refused with the
    conversion they need (the loader's test and message); other observation keys (images, joints) are not read."""
    obs, T = d["obs"], len(d["actions"])
    need = ["point_cloud"] + [f"robot{i}_{part}" for i in range(A) for part, _ in _STATE_PARTS]
    missing = [k for k in need if k not in obs]
    if missing:
        raise ValueError(f"{where}: obs/{missing[0]} missing (a LeRobotDataset for SDP needs obs/point_cloud (T, N, "
                         f"6) and per arm {[p for p, _ in _STATE_PARTS]}; found {sorted(obs)})")
    cloud = np.asarray(obs["point_cloud"], np.float32)
    if cloud.ndim != 3 or cloud.shape[0] != T or cloud.shape[2] != 6:
        raise ValueError(f"{where}: obs/point_cloud has shape {cloud.shape}, expected ({T}, N, 6) xyz + rgb")
    if cloud.size and RGB_255_MIN < float(cloud[..., 3:].max()) <= 255.0 + 1e-3 and cloud[..., 3:].min() >= 0.0:
        cloud = np.concatenate([cloud[..., :3], cloud[..., 3:] * np.float32(1.0 / 255.0)], axis=-1)  # 0-255 colours
    actions = np.asarray(d["actions"], np.float64)
    for i in range(A):
        dist = delta_action_distance(actions[:, 7 * i:7 * i + 7], obs[f"robot{i}_eef_pos"])
        if dist is not None:
            raise ValueError(delta_action_message(where, i, dist, None))
    cols = {
        POINT_CLOUD_KEY: cloud,
        STATE_KEY: np.concatenate([np.asarray(obs[k], np.float64).reshape(T, -1) for k in need[1:]], axis=1),
        ACTION_KEY: actions,
    }
    if with_states:
        cols[SIM_STATE_KEY] = np.asarray(d["states"], np.float64).reshape(T, -1)
    return {k: (v if k == POINT_CLOUD_KEY else v.astype(dtype)) for k, v in cols.items()}


def _frame_table(pa, cols: Mapping[str, np.ndarray], d: Mapping[str, Any], fps: float, ep: int, first: int):
    """The arrow table of one episode's frames (``first``: the dataset index of its first frame; rewards in the
    action's dtype)."""
    T = len(d["actions"])
    frame_index = np.arange(T, dtype=np.int64)
    return pa.table({
        **{k: _column(pa, v) for k, v in cols.items()},
        "next.reward": pa.array(np.asarray(d["rewards"], np.float64).astype(cols[ACTION_KEY].dtype)),
        "next.done": pa.array(np.asarray(d["dones"]).astype(bool)),
        "timestamp": pa.array((frame_index / fps).astype(np.float32)),
        "frame_index": pa.array(frame_index),
        "episode_index": pa.array(np.full(T, ep, dtype=np.int64)),
        "index": pa.array(first + frame_index),
        "task_index": pa.array(np.zeros(T, dtype=np.int64)),
    })


def _features(shapes: Mapping[str, tuple], A: int, dtype: str) -> dict:
    N = shapes[POINT_CLOUD_KEY][0]
    out = {
        POINT_CLOUD_KEY: _feature("float32", (N, 6), ["points", ["x", "y", "z", "r", "g", "b"]]),
        STATE_KEY: _feature(dtype, shapes[STATE_KEY], state_names(A)),
        ACTION_KEY: _feature(dtype, shapes[ACTION_KEY], action_names(A)),
    }
    if SIM_STATE_KEY in shapes:
        out[SIM_STATE_KEY] = _feature(dtype, shapes[SIM_STATE_KEY], None)
    out.update({"next.reward": _feature(dtype, (1,), None), "next.done": _feature("bool", (1,), None),
                "timestamp": _feature("float32", (1,), None)})
    out.update({k: _feature("int64", (1,), None) for k in ("frame_index", "episode_index", "index", "task_index")})
    return out


def _episode_row(ep: int, name: str, task: str, d: Mapping[str, Any], where: tuple[int, int], first: int,
                 stats: Mapping[str, Mapping[str, np.ndarray]]) -> dict:
    """One row of ``meta/episodes``: LeRobot's columns, the episode's statistics, the demo's name and attributes."""
    T = len(d["actions"])
    attrs = {k: _plain(v) for k, v in d["attrs"].items() if k != "num_samples"}
    return {"episode_index": ep, "tasks": [task], "length": T, "data/chunk_index": where[0],
            "data/file_index": where[1], "dataset_from_index": first, "dataset_to_index": first + T,
            "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
            **{f"stats/{k}/{s}": v.reshape(-1).tolist() for k, st in stats.items() for s, v in st.items()},
            "sdp/demo": name, "sdp/attrs": json.dumps(attrs, sort_keys=True)}


def _source(src: Path) -> tuple[list[str], dict, dict, bool, int]:
    """Demo names, env_args, file attributes, whether every demo has simulator states, and arms of an hdf5."""
    import h5py

    from .demos import list_demos, read_env_args
    from .episodes import file_arms

    names = list_demos(src)
    if not names:
        raise ValueError(f"{src}: no demos (data/demo_K) to convert")
    with h5py.File(src, "r") as f:
        attrs = {k: _plain(v) for k, v in f["data"].attrs.items() if k not in ("env_args", "total", "complete")}
        with_states = all("states" in f["data"][n] for n in names)
    return names, read_env_args(src), attrs, with_states, file_arms(src)


def to_lerobot(src: str | os.PathLike, dst: str | os.PathLike, *, fps: int = DEFAULT_FPS, task: str | None = None,
               robot_type: str | None = None, dtype: str = "float32", data_file_mb: float = DATA_FILE_MB,
               overwrite: bool = False, progress: bool = False) -> Path:
    """Write the demonstrations of the hdf5 ``src`` as a LeRobotDataset (v3.0 layout) in the folder ``dst``.

    Args:
        src: a robomimic-style hdf5 (:mod:`sdp.data.demos`; one or two arms, point clouds required).
        dst: the dataset folder; built beside it and renamed into place when complete.
        fps: frames per second (``timestamp = frame_index / fps``); the benchmark's control rate by default.
        task: the task string of every episode (default: the file's ``env_args["task"]`` or ``env_name``).
        robot_type: ``info.json``'s ``robot_type`` (default: ``"panda"`` for one arm, ``"bimanual_panda"`` for two).
        dtype: ``"float32"`` (LeRobot's convention) or ``"float64"`` (exact) for ``observation.state``, ``action``
            and ``sim_state``.
        data_file_mb: start a new data file once one holds this many megabytes; whole episodes per file.
        overwrite: replace an existing ``dst`` (only once the new one is complete).

    Returns: ``dst``.
    """
    from tqdm.auto import tqdm

    from .demos import read_demo

    pa, pq = _pa()
    if dtype not in ("float32", "float64"):
        raise ValueError(f"dtype must be 'float32' or 'float64', got {dtype!r}")
    src, dst = Path(src), Path(dst)
    names, env_args, file_attrs, with_states, A = _source(src)
    task = task or str(env_args.get("task") or env_args.get("env_name") or src.stem)
    with atomic_folder(dst, overwrite) as tmp:
        files, episodes, stats, shapes, frames = _DataFiles(pa, pq, tmp, data_file_mb), [], [], {}, 0
        for ep, name in enumerate(tqdm(names, desc=f"to LeRobot {src.name}", disable=not progress)):
            d = read_demo(src, name)
            cols = _episode_columns(d, f"{src}:{name}", A, np.dtype(dtype), with_states)
            for k, v in cols.items():
                if shapes.setdefault(k, v.shape[1:]) != v.shape[1:]:
                    raise ValueError(f"{src}:{name}: {k} has shape {list(v.shape[1:])} per frame, the first demo "
                                     f"{list(shapes[k])}; a LeRobotDataset holds one shape per feature")
            chunk, file = files.add(_frame_table(pa, cols, d, fps, ep, frames))
            stats.append({k: _stats(v, _stats_axes(k)) for k, v in cols.items()})
            episodes.append(_episode_row(ep, name, task, d, (chunk, file), frames, stats[-1]))
            frames += len(d["actions"])
        files.flush()
        _write_parquet(pq, pa.Table.from_pylist(episodes), tmp / EPISODES_PATH.format(chunk_index=0, file_index=0))
        _write_parquet(pq, _tasks_table(pa, [task]), tmp / "meta" / "tasks.parquet")
        merged = {k: {s: v.tolist() for s, v in _merge_stats([p[k] for p in stats]).items()} for k in shapes}
        (tmp / "meta" / "stats.json").write_text(json.dumps(merged, indent=2))
        info = {"codebase_version": CODEBASE_VERSION,
                "robot_type": robot_type or ("panda" if A == 1 else "bimanual_panda"),
                "total_episodes": len(episodes), "total_frames": frames, "total_tasks": 1,
                "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": data_file_mb, "video_files_size_in_mb": 200,
                "fps": fps, "splits": {"train": f"0:{len(episodes)}"}, "data_path": DATA_PATH, "video_path": None,
                "features": _features(shapes, A, dtype),
                "sdp": {"format": FORMAT, "source": src.name, "arms": A, "env_args": env_args, "attrs": file_attrs}}
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=2, default=_plain))
    return dst


# ----------------------------------------------------------------------------------------------------------------
# LeRobotDataset -> hdf5


def _state_columns(info: Mapping[str, Any], where: str) -> tuple[int, dict[str, np.ndarray]]:
    """Arms and ``{hdf5 obs key: column indices into observation.state}`` from the state's names."""
    ft = info["features"].get(STATE_KEY)
    if ft is None:
        raise ValueError(f"{where}: feature {STATE_KEY!r} missing; expected end-effector poses per arm named "
                         f"{state_names(1)}")
    names = ft.get("names")
    if isinstance(names, Mapping):  # LeRobot's older {"motors": [...]} form
        names = next(iter(names.values()), None)
    names = list(names or [])
    index = {n: i for i, n in enumerate(names)}
    arms = 2 if all(n in index for n in state_names(2)) else 1
    missing = [n for n in state_names(arms) if n not in index]
    if missing:
        raise ValueError(f"{where}: {STATE_KEY} names {names[:12]}{' ...' if len(names) > 12 else ''} lack "
                         f"{missing[:6]}: SDP needs the end-effector pose per arm (robot{{i}}_eef_pos.x/y/z, "
                         "robot{i}_eef_quat.x/y/z/w, robot{i}_gripper_qpos.0/1); joint-space states need forward "
                         "kinematics first")
    cols = {f"robot{i}_{part}": np.array([index[f"robot{i}_{part}.{c}"] for c in cs])
            for i in range(arms) for part, cs in _STATE_PARTS}
    return arms, cols


def _check_features(info: Mapping[str, Any], where: str) -> tuple[tuple[int, int], int, dict[str, np.ndarray]]:
    """The point cloud's shape, the arms and the state's columns of a LeRobotDataset, or a clear error."""
    feats = info.get("features", {})
    if POINT_CLOUD_KEY not in feats:
        depth = [k for k, f in feats.items() if f.get("dtype") in ("image", "video") and "depth" in k]
        raise ValueError(f"{where}: feature {POINT_CLOUD_KEY!r} missing (found {sorted(feats)}); SDP trains on "
                         "world-frame point clouds (N, 6)" + (f"; depth images ({depth}) to clouds are not converted "
                                                               "here (no camera model is read)" if depth else ""))
    pc_shape = tuple(feats[POINT_CLOUD_KEY]["shape"])
    if len(pc_shape) != 2 or pc_shape[1] not in (3, 6):
        raise ValueError(f"{where}: {POINT_CLOUD_KEY} has shape {list(pc_shape)}, expected [N, 6] (xyz, rgb) or "
                         "[N, 3]")
    arms, state_cols = _state_columns(info, where)
    ft = feats.get(ACTION_KEY)
    if ft is None:
        raise ValueError(f"{where}: feature {ACTION_KEY!r} missing")
    if tuple(ft["shape"]) != (7 * arms,):
        raise ValueError(f"{where}: {ACTION_KEY} has shape {list(ft['shape'])}, expected [{7 * arms}] (per arm "
                         "absolute end-effector position, axis-angle and gripper command); joint-space actions need "
                         "forward kinematics to end-effector poses first")
    names = ft.get("names") if isinstance(ft.get("names"), list) else []
    if any(("joint" in str(n) or "delta" in str(n)) for n in names):
        raise ValueError(f"{where}: {ACTION_KEY} names {names} look like joint or delta actions; SDP needs absolute "
                         "end-effector actions")
    return pc_shape, arms, state_cols


def _episode_tables(pa, pq, src: Path) -> dict[int, Any]:
    """``{episode_index: its frames (arrow table, by frame_index)}`` over every data file."""
    data_files = sorted((src / "data").glob("chunk-*/file-*.parquet"))
    if not data_files:
        raise ValueError(f"{src}: no data files (data/chunk-*/file-*.parquet)")
    parts: dict[int, list[Any]] = {}
    for f in data_files:
        t = pq.read_table(f)
        for ep in np.unique(t.column("episode_index").to_numpy()):
            parts.setdefault(int(ep), []).append(t.filter(pa.compute.equal(t.column("episode_index"), ep)))
    out = {}
    for ep, ts in sorted(parts.items()):
        t = pa.concat_tables(ts)
        out[ep] = t.take(pa.compute.sort_indices(t, [("frame_index", "ascending")]))
    return out


def _episode_attrs(pq, src: Path) -> dict[int, dict]:
    """``{episode_index: the hdf5 demo attributes this module stored (sdp/attrs)}``."""
    rows = [r for f in sorted((src / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
            for r in pq.read_table(f).to_pylist()]
    return {int(r["episode_index"]): json.loads(r.get("sdp/attrs") or "{}") for r in rows}


def from_lerobot(src: str | os.PathLike, dst: str | os.PathLike, *, overwrite: bool = False,
                 progress: bool = False) -> Path:
    """Write the LeRobotDataset folder ``src`` (v3.0 layout, see the module docstring for what it must hold) as a
    robomimic-style hdf5 ``dst`` that ``sdp train`` reads; written to a temporary file and renamed when complete.
    The data files are read whole, so the memory it needs is a few times the hdf5's size (docs/lerobot.md)."""
    from tqdm.auto import tqdm

    from .demos import DemoWriter

    pa, pq = _pa()
    src, dst = Path(src), Path(dst)
    info = read_info(src)
    pc_shape, arms, state_cols = _check_features(info, str(src))
    feats, sdp_meta = info["features"], info.get("sdp", {})
    env_args = sdp_meta.get("env_args") or {"env_name": "lerobot", "type": "lerobot", "env_kwargs": {},
                                            "task": next(iter(_read_tasks(pq, src)), None), "source": src.name,
                                            "fps": info.get("fps")}
    if dst.exists() and not overwrite:
        raise FileExistsError(f"{dst} exists; pass overwrite=True (--overwrite) to replace it")
    tables, attrs_of = _episode_tables(pa, pq, src), _episode_attrs(pq, src)
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
    try:
        writer = DemoWriter(tmp, env_args, attrs=sdp_meta.get("attrs"), overwrite=True)
        for ep, t in tqdm(tables.items(), desc=f"from LeRobot {src.name}", disable=not progress):
            pc = _array(t.column(POINT_CLOUD_KEY), pc_shape, np.float32)
            if pc_shape[1] == 3:
                pc = np.concatenate([pc, np.full((*pc.shape[:2], 3), 0.5, np.float32)], axis=2)
            state = _array(t.column(STATE_KEY), tuple(feats[STATE_KEY]["shape"]), np.float64)
            actions = _array(t.column(ACTION_KEY), (7 * arms,), np.float64)
            obs = {"point_cloud": pc, **{k: state[:, idx] for k, idx in state_cols.items()}}
            for i in range(arms):
                dist = delta_action_distance(actions[:, 7 * i:7 * i + 7], obs[f"robot{i}_eef_pos"])
                if dist is not None:
                    raise ValueError(delta_action_message(f"{src}: episode {ep}", i, dist, None))
            has = set(t.column_names)
            rewards = _array(t.column("next.reward"), (1,), np.float64) if "next.reward" in has else None
            states = (_array(t.column(SIM_STATE_KEY), tuple(feats[SIM_STATE_KEY]["shape"]), np.float64)
                      if SIM_STATE_KEY in has else None)
            writer.add(obs, actions, attrs=attrs_of.get(ep, {}), states=states, rewards=rewards)
        writer.finish()
        os.replace(tmp, dst)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise
    return dst
