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

The published EquiDiff / SDP point-cloud files (``*_pc_abs.hdf5``: MimicGen tasks with ``obs/point_cloud (T, 1024, 6)``
float64, rgb in [0, 1], robomimic's keys and attributes, absolute actions) are this schema; the other keys they hold
(images, voxels, joint states, ``states``) are not read. Colours stored in 0-255 are divided by 255; a file with
robomimic's delta actions (the downloads before EquiDiff's conversion) is refused with the conversion it needs.
"""

from __future__ import annotations

import dataclasses
import json
import re
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sdp.geometry.rotations import axis_angle_to_matrix, quat_to_matrix

__all__ = ["Episode", "load_episodes", "iter_episodes", "load_demo", "actions_to_layout", "gripper_opening",
           "demo_names", "file_arms", "check_orientation_key", "delta_action_distance", "delta_action_message",
           "control_delta",
           "ABSOLUTE_ACTION_M", "DELTA_ACTION_LIMIT", "RGB_255_MIN"]

ABSOLUTE_ACTION_M = 0.1  # absolute action positions stay this close to the gripper (median over a demo; ours: 1 cm)
DELTA_ACTION_LIMIT = 1.0  # robomimic's delta actions are normalised controller inputs in [-1, 1]
RGB_255_MIN = 1.5  # a colour channel above this (and within [0, 255]) is read as 0-255 and divided by 255
CONVERSION = ("robomimic's delta-to-absolute action conversion, as EquiDiff and SDP publish it "
              "(equi_diffpo/scripts/robomimic_dataset_conversion.py -i FILE.hdf5 -o FILE_abs.hdf5: it replays every "
              "demo's simulator states through the controller and stores the goal poses as absolute actions)")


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


def delta_action_distance(actions: np.ndarray, eef_pos: np.ndarray) -> float | None:
    """How far (median, metres) one arm's action positions lie from its gripper when its actions ``(T, 7)`` look like
    robomimic's delta actions, else ``None``.

    Delta actions are normalised controller inputs: position and axis-angle components within
    :data:`DELTA_ACTION_LIMIT` (99th percentile of their magnitudes), the positions off the gripper (median distance
    from ``eef_pos (T, 3)`` over :data:`ABSOLUTE_ACTION_M`). Absolute actions fail the second test (they are on the
    gripper) and, for a gripper that points down, the first one too (a rotation near pi).
    """
    a = np.asarray(actions, dtype=np.float64)
    p = np.asarray(eef_pos, dtype=np.float64)
    if not len(a) or a.shape[0] != p.shape[0]:
        return None
    dist = float(np.median(np.linalg.norm(a[:, :3] - p, axis=-1)))
    if dist <= ABSOLUTE_ACTION_M or np.quantile(np.abs(a[:, :6]), 0.99) > DELTA_ACTION_LIMIT + 1e-6:
        return None
    return dist


def control_delta(env_args) -> bool | None:
    """What a robomimic ``env_args`` (parsed JSON) says of its controller: ``True`` for delta control
    (``env_kwargs.controller_configs.control_delta``, or an ``input_type`` of ``"delta"``), ``False`` for absolute,
    ``None`` when it does not say. EquiDiff's conversion to absolute actions rewrites only the actions, so its
    ``*_abs.hdf5`` files still say ``True``: the actions decide, this only explains."""
    cfg = (env_args.get("env_kwargs") or {}).get("controller_configs") if isinstance(env_args, dict) else None
    if not isinstance(cfg, dict):
        return None
    if "control_delta" in cfg:
        return bool(cfg["control_delta"])
    types = [part.get("input_type") for part in (cfg.get("body_parts") or {}).values() if isinstance(part, dict)]
    return (types[0] == "delta") if types and types[0] in ("delta", "absolute") else None


def delta_action_message(where: str, arm: int, dist: float, says_delta: bool | None) -> str:
    """Why a demo with delta actions is refused, and the conversion that makes it usable."""
    told = {True: "; env_args says so too (controller_configs control_delta = true)",
            False: "; env_args says control_delta = false, but the actions are deltas", None: ""}[says_delta]
    return (f"{where}/actions: arm {arm}: expected absolute actions (target position in the world frame, axis-angle, "
            f"gripper), found delta actions: position and rotation components all in [-1, 1] (robomimic's normalised "
            f"controller deltas) and on median {dist:.3g} m from obs/robot{arm}_eef_pos{told}. Convert the file to "
            f"absolute actions first with {CONVERSION}; the published *_abs.hdf5 and *_pc_abs.hdf5 files are "
            f"converted already")


def _read_env_args(data_group):
    raw = data_group.attrs.get("env_args")
    try:
        return json.loads(raw) if raw is not None else None
    except (TypeError, ValueError):
        return None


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


def check_orientation_key(orientation_key: str) -> str:
    """The suffix of the orientation key ``obs/robot{i}_<suffix>`` (``"eef_quat"``, robomimic's), checked."""
    key = str(orientation_key).strip()
    if not key or "/" in key or key.startswith("robot"):
        raise ValueError(f"orientation_key: expected the suffix of obs/robot{{i}}_<suffix> such as 'eef_quat' or "
                         f"'eef_quat_site', found {orientation_key!r}")
    return key


def _read_point_cloud(obs, where: str, T: int, resample, scaled: list[str] | None) -> np.ndarray:
    """``obs/point_cloud`` ``(T, N, 6)`` float32, 0-255 colours scaled to [0, 1] (``where`` appended to ``scaled``),
    through ``resample`` when given."""
    pc = _read(obs, "point_cloud", where + "/obs", "(T, N, 6) xyz + rgb")
    if pc.ndim != 3 or pc.shape[2] != 6:
        extra = ("; xyz without rgb: the policies take xyz + rgb in [0, 1], so store colours (a constant 0.5 "
                 "where there are none)") if pc.ndim == 3 and pc.shape[2] == 3 else ""
        raise ValueError(f"{where}/obs/point_cloud: expected shape (T, N, 6) xyz + rgb, got {pc.shape}{extra}")
    if pc.shape[0] != T:
        raise ValueError(f"{where}: obs/point_cloud has {pc.shape[0]} frames but 'actions' has {T}")
    pc = pc.astype(np.float32, copy=False)
    if pc.size:
        lo, hi = float(pc[..., 3:].min()), float(pc[..., 3:].max())
        if RGB_255_MIN < hi <= 255.0 + 1e-3 and lo >= 0.0:
            pc = pc.copy() if not pc.flags.writeable else pc
            pc[..., 3:] *= np.float32(1.0 / 255.0)
            if scaled is not None:
                scaled.append(where)
    return resample(pc) if resample is not None else pc


def _load_demo(demo, where: str, n_arms: int, with_point_cloud: bool, resample, says_delta: bool | None = None,
               scaled: list[str] | None = None, orientation_key: str = "eef_quat") -> Episode:
    """One demo group in the training layout; ``says_delta``: what ``env_args`` says of delta control (for the
    message); ``scaled`` collects the demos whose 0-255 colours were divided by 255; the orientation is read from
    ``obs/robot{i}_<orientation_key>``."""
    if "obs" not in demo:
        raise KeyError(f"{where}: missing group 'obs'")
    obs = demo["obs"]
    actions = _read(demo, "actions", where, f"(T, {7 * n_arms}) absolute position + axis-angle + gripper")
    T = actions.shape[0]
    _check_shape(actions, (7 * n_arms,), where, "actions", f"(T, {7 * n_arms}) for {n_arms} arm(s)")
    pos, rot, grip = [], [], []
    for i in range(n_arms):
        p = _read(obs, f"robot{i}_eef_pos", where + "/obs", "(T, 3) metres")
        qk = f"robot{i}_{orientation_key}"
        q = _read(obs, qk, where + "/obs", "(T, 4) quaternion x y z w")
        g = _read(obs, f"robot{i}_gripper_qpos", where + "/obs", "(T, 2) finger joints")
        _check_shape(p, (3,), where + "/obs", f"robot{i}_eef_pos", "(T, 3)")
        _check_shape(q, (4,), where + "/obs", qk, "(T, 4) x y z w")
        _check_shape(g, (2,), where + "/obs", f"robot{i}_gripper_qpos", "(T, 2)")
        for key, arr in ((f"robot{i}_eef_pos", p), (qk, q), (f"robot{i}_gripper_qpos", g)):
            if arr.shape[0] != T:
                raise ValueError(f"{where}: obs/{key} has {arr.shape[0]} frames but 'actions' has {T}")
        if np.any(np.linalg.norm(q, axis=-1) < 1e-8):
            raise ValueError(f"{where}/obs/{qk}: contains a zero quaternion")
        dist = delta_action_distance(actions[:, 7 * i: 7 * i + 7], p)
        if dist is not None:
            raise ValueError(delta_action_message(where, i, dist, says_delta))
        pos.append(p)
        rot.append(quat_to_matrix(q))
        grip.append(gripper_opening(g))
    pc = _read_point_cloud(obs, where, T, resample, scaled) if with_point_cloud else None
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


def iter_episodes(path: str | Path, n_arms: int | None = None, with_point_cloud: bool = True,
                  max_demos: int | None = None, resample=None, orientation_key: str = "eef_quat") -> Iterator[Episode]:
    """The demonstrations of one hdf5 file one at a time, in demo-number order, converted to the training layout
    (arguments and errors as :func:`load_episodes`); only one demo's arrays are read at a time."""
    import h5py

    path = Path(path)
    orientation_key = check_orientation_key(orientation_key)
    if not path.is_file():
        raise FileNotFoundError(f"demonstration file {path} not found")
    scaled: list[str] = []
    with h5py.File(path, "r") as f:
        if "data" not in f:
            raise KeyError(f"{path}: missing group 'data' (expected robomimic layout data/demo_K/...)")
        names = demo_names(f["data"])
        if not names:
            raise ValueError(f"{path}: no demonstrations under 'data/'")
        if max_demos is not None:
            names = names[:max_demos]
        says_delta = control_delta(_read_env_args(f["data"]))
        for name in names:
            where = f"{path}:data/{name}"
            demo = f["data"][name]
            arms = _file_arms(demo, where)
            if n_arms is None:
                n_arms = arms
            elif arms != n_arms:
                raise ValueError(f"{where}: has {arms} arm(s) (robot1_* keys {'present' if arms == 2 else 'absent'}) "
                                 f"but {n_arms} were expected")
            yield _load_demo(demo, where, n_arms, with_point_cloud, resample, says_delta, scaled, orientation_key)
    if scaled:
        warnings.warn(f"{scaled[0]}/obs/point_cloud: rgb stored in 0-255 (in {len(scaled)} of {len(names)} demos): "
                      f"divided by 255 on loading", stacklevel=2)


def load_episodes(path: str | Path, n_arms: int | None = None, with_point_cloud: bool = True,
                  max_demos: int | None = None, resample=None, orientation_key: str = "eef_quat") -> list[Episode]:
    """All demonstrations of one hdf5 file, in demo-number order, converted to the training layout.

    Args:
        path: robomimic-style hdf5 file.
        n_arms: ``A`` expected (1 or 2); ``None`` takes it from the file (``robot1_*`` keys present means two arms).
        with_point_cloud: read ``obs/point_cloud`` (skip it for normaliser statistics or low-dimensional policies).
        max_demos: keep only the first ``max_demos`` demos.
        resample: optional callable ``(T, M, 6) -> (T, N, 6)`` applied to each demo's point clouds.
        orientation_key: read the gripper orientation from ``obs/robot{i}_<orientation_key>`` (default robomimic's
            ``eef_quat``); robosuite also writes ``eef_quat_site``, the frame its controller tracks
            (docs/interfaces.md).

    Colours stored in 0-255 are divided by 255 (with a warning).

    Raises ``KeyError`` / ``ValueError`` naming the file, demo and key for missing keys, wrong shapes, frame counts that
    disagree, NaNs, a file whose arm count differs from ``n_arms``, or delta actions (robomimic's normalised
    controller deltas; the message names the conversion to absolute actions).
    """
    return list(iter_episodes(path, n_arms=n_arms, with_point_cloud=with_point_cloud, max_demos=max_demos,
                              resample=resample, orientation_key=orientation_key))


def load_demo(path: str | Path, demo: int | str, with_point_cloud: bool = True,
              orientation_key: str = "eef_quat") -> tuple[Episode, dict]:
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
        episode = _load_demo(group, where, _file_arms(group, where), with_point_cloud, None,
                             orientation_key=check_orientation_key(orientation_key))
        attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in group.attrs.items()}
    return episode, attrs
