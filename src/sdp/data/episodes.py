"""Read robomimic-style hdf5 demonstrations into memory, converted to the training layout of docs/interfaces.md.

File schema (docs/design.md section 6), per demo ``data/demo_K`` with ``T`` frames and ``A`` arms (``robot1_*`` for the
second)::

    obs/point_cloud          (T, N, 6)   xyz (world frame, metres), rgb in [0, 1]
    obs/robot{i}_eef_pos     (T, 3)      gripper position, world frame, metres
    obs/robot{i}_eef_quat    (T, 4)      gripper orientation, quaternion (x, y, z, w)
    obs/robot{i}_gripper_qpos (T, 2)     finger joints, metres; opening = q0 - q1
    actions                  (T, 7 A)    per arm: absolute position (3), axis-angle (3, radians), gripper command
                                         (-1 open, +1 closed)

Converted per frame (float32, world frame): ``point_cloud (T, N, 6)``, ``ee_pos (T, A, 3)``, ``ee_rot (T, A, 3, 3)``
(columns are the gripper axes), ``gripper (T, A, 1)`` and ``action (T, A, 13)`` = ``[p, R[:,0], R[:,1], R[:,2], g]``.
``actions[t]`` is the command issued at observation ``t`` (robomimic's convention).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from sdp.geometry.rotations import axis_angle_to_matrix, quat_to_matrix

__all__ = ["Episode", "load_episodes", "load_demo", "actions_to_layout", "gripper_opening", "demo_names",
           "file_arms"]


@dataclasses.dataclass
class Episode:
    """One demonstration in the training layout (float32, world frame, metres).

    Attributes:
        name: ``"FILE:demo_K"``, used in error messages.
        point_cloud: ``(T, N, 6)`` xyz + rgb, or ``None`` when loaded without point clouds.
        ee_pos: ``(T, A, 3)``; ee_rot: ``(T, A, 3, 3)``; gripper: ``(T, A, 1)`` finger opening; action: ``(T, A, 13)``.
    """

    name: str
    point_cloud: np.ndarray | None
    ee_pos: np.ndarray
    ee_rot: np.ndarray
    gripper: np.ndarray
    action: np.ndarray

    def __len__(self) -> int:
        return self.ee_pos.shape[0]


def actions_to_layout(actions: np.ndarray, n_arms: int) -> np.ndarray:
    """Robomimic absolute actions ``(T, 7 A)`` (position, axis-angle, gripper per arm) -> ``(T, A, 13)``
    ``[p, R cols, g]``."""
    actions = np.asarray(actions, dtype=np.float64)
    if actions.ndim != 2 or actions.shape[1] != 7 * n_arms:
        raise ValueError(f"actions: expected shape (T, {7 * n_arms}) for {n_arms} arm(s), got {actions.shape}")
    a = actions.reshape(actions.shape[0], n_arms, 7)
    R = axis_angle_to_matrix(a[..., 3:6])  # (T, A, 3, 3)
    cols = np.swapaxes(R, -1, -2).reshape(*R.shape[:-2], 9)  # [R[:,0], R[:,1], R[:,2]]
    return np.concatenate([a[..., :3], cols, a[..., 6:7]], axis=-1)


def gripper_opening(qpos: np.ndarray) -> np.ndarray:
    """Finger joint positions ``(T, 2)`` -> opening ``(T, 1)`` = ``q0 - q1`` (metres)."""
    qpos = np.asarray(qpos, dtype=np.float64)
    return qpos[:, :1] - qpos[:, 1:2]


def demo_names(data_group) -> list[str]:
    """Demo names under ``data/`` sorted by their number (``demo_2`` before ``demo_10``)."""

    def key(name: str):
        m = re.search(r"(\d+)$", name)
        return (int(m.group(1)) if m else -1, name)

    return sorted((n for n in data_group.keys() if n.startswith("demo")), key=key)


def _read(group, key: str, where: str, shape_hint: str) -> np.ndarray:
    if key not in group:
        raise KeyError(f"{where}: missing key {key!r} (expected {shape_hint})")
    arr = np.asarray(group[key][()])
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{where}/{key}: expected numbers, got dtype {arr.dtype}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}/{key}: contains NaN or inf")
    return arr


def _check_shape(arr: np.ndarray, tail: tuple[int, ...], where: str, key: str, hint: str) -> None:
    if arr.ndim != 1 + len(tail) or tuple(arr.shape[1:]) != tail:
        raise ValueError(f"{where}/{key}: expected shape {hint}, got {arr.shape}")


def _file_arms(demo, where: str) -> int:
    obs = demo["obs"] if "obs" in demo else None
    if obs is None:
        raise KeyError(f"{where}: missing group 'obs'")
    return 2 if "robot1_eef_pos" in obs else 1


def file_arms(path: str | Path) -> int:
    """Arms ``A`` of the first demo of a robomimic-style file (``robot1_*`` keys present means two)."""
    import h5py

    with h5py.File(path, "r") as f:
        if "data" not in f or not demo_names(f["data"]):
            raise ValueError(f"{path}: no demonstrations under 'data/'")
        name = demo_names(f["data"])[0]
        return _file_arms(f["data"][name], f"{path}:data/{name}")


def _load_demo(demo, where: str, n_arms: int, with_point_cloud: bool, resample) -> Episode:
    if "obs" not in demo:
        raise KeyError(f"{where}: missing group 'obs'")
    obs = demo["obs"]
    actions = _read(demo, "actions", where, f"(T, {7 * n_arms}) absolute position + axis-angle + gripper")
    T = actions.shape[0]
    _check_shape(actions, (7 * n_arms,), where, "actions", f"(T, {7 * n_arms}) for {n_arms} arm(s)")
    pos, rot, grip = [], [], []
    for i in range(n_arms):
        p = _read(obs, f"robot{i}_eef_pos", where + "/obs", "(T, 3) metres")
        q = _read(obs, f"robot{i}_eef_quat", where + "/obs", "(T, 4) quaternion x y z w")
        g = _read(obs, f"robot{i}_gripper_qpos", where + "/obs", "(T, 2) finger joints")
        _check_shape(p, (3,), where + "/obs", f"robot{i}_eef_pos", "(T, 3)")
        _check_shape(q, (4,), where + "/obs", f"robot{i}_eef_quat", "(T, 4) x y z w")
        _check_shape(g, (2,), where + "/obs", f"robot{i}_gripper_qpos", "(T, 2)")
        for key, arr in ((f"robot{i}_eef_pos", p), (f"robot{i}_eef_quat", q), (f"robot{i}_gripper_qpos", g)):
            if arr.shape[0] != T:
                raise ValueError(f"{where}: obs/{key} has {arr.shape[0]} frames but 'actions' has {T}")
        if np.any(np.linalg.norm(q, axis=-1) < 1e-8):
            raise ValueError(f"{where}/obs/robot{i}_eef_quat: contains a zero quaternion")
        pos.append(p)
        rot.append(quat_to_matrix(q))
        grip.append(gripper_opening(g))
    pc = None
    if with_point_cloud:
        pc = _read(obs, "point_cloud", where + "/obs", "(T, N, 6) xyz + rgb")
        if pc.ndim != 3 or pc.shape[2] != 6:
            raise ValueError(f"{where}/obs/point_cloud: expected shape (T, N, 6) xyz + rgb, got {pc.shape}")
        if pc.shape[0] != T:
            raise ValueError(f"{where}: obs/point_cloud has {pc.shape[0]} frames but 'actions' has {T}")
        pc = resample(pc.astype(np.float32, copy=False)) if resample is not None else pc.astype(np.float32, copy=False)
    num = demo.attrs.get("num_samples")
    if num is not None and int(num) != T:
        raise ValueError(f"{where}: attribute num_samples = {int(num)} but 'actions' has {T} frames")
    if T == 0:
        raise ValueError(f"{where}: empty demonstration (0 frames)")
    f32 = np.float32
    return Episode(
        name=where,
        point_cloud=pc,
        ee_pos=np.stack(pos, axis=1).astype(f32),
        ee_rot=np.stack(rot, axis=1).astype(f32),
        gripper=np.stack(grip, axis=1).astype(f32),
        action=actions_to_layout(actions, n_arms).astype(f32),
    )


def load_episodes(path: str | Path, n_arms: int | None = None, with_point_cloud: bool = True,
                  max_demos: int | None = None, resample=None) -> list[Episode]:
    """All demonstrations of one hdf5 file, in demo-number order, converted to the training layout.

    Args:
        path: robomimic-style hdf5 file.
        n_arms: ``A`` expected (1 or 2); ``None`` takes it from the file (``robot1_*`` keys present means two arms).
        with_point_cloud: read ``obs/point_cloud`` (skip it for normaliser statistics or low-dimensional policies).
        max_demos: keep only the first ``max_demos`` demos.
        resample: optional callable ``(T, M, 6) -> (T, N, 6)`` applied to each demo's point clouds.

    Raises ``KeyError`` / ``ValueError`` naming the file, demo and key for missing keys, wrong shapes, frame counts that
    disagree, NaNs, or a file whose arm count differs from ``n_arms``.
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"demonstration file {path} not found")
    episodes = []
    with h5py.File(path, "r") as f:
        if "data" not in f:
            raise KeyError(f"{path}: missing group 'data' (expected robomimic layout data/demo_K/...)")
        names = demo_names(f["data"])
        if not names:
            raise ValueError(f"{path}: no demonstrations under 'data/'")
        if max_demos is not None:
            names = names[:max_demos]
        for name in names:
            where = f"{path}:data/{name}"
            demo = f["data"][name]
            arms = _file_arms(demo, where)
            if n_arms is None:
                n_arms = arms
            elif arms != n_arms:
                raise ValueError(f"{where}: has {arms} arm(s) (robot1_* keys {'present' if arms == 2 else 'absent'}) "
                                 f"but {n_arms} were expected")
            episodes.append(_load_demo(demo, where, n_arms, with_point_cloud, resample))
    return episodes


def load_demo(path: str | Path, demo: int | str, with_point_cloud: bool = True) -> tuple[Episode, dict]:
    """One demonstration of an hdf5 file (``demo``: its number K of ``data/demo_K`` or its name) in the training
    layout, and the demo's attributes (seed, drawn tilt, task facts; as stored). Reads only that demo.

    Raises ``KeyError`` naming the demos the file has when ``demo`` is not among them.
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"demonstration file {path} not found")
    name = f"demo_{int(demo)}" if not isinstance(demo, str) or demo.isdigit() else demo
    with h5py.File(path, "r") as f:
        names = demo_names(f["data"]) if "data" in f else []
        if name not in names:
            shown = ", ".join(names[:5]) + (f", ... ({len(names)} in all)" if len(names) > 5 else "")
            raise KeyError(f"{path}: no demonstration {name!r} under 'data/' (the file has: {shown or 'none'})")
        group = f["data"][name]
        where = f"{path}:data/{name}"
        episode = _load_demo(group, where, _file_arms(group, where), with_point_cloud, None)
        attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in group.attrs.items()}
    return episode, attrs
