"""Checking robomimic-style demonstration files: every problem named by file, demo and key, and a summary of the data.

:func:`validate_file` reads one file demo by demo and returns a :class:`FileReport`:

- ``problems``: what makes the file unusable or certainly wrong (the dataset loader refuses it, or would train on
  garbage): a file that is not hdf5 or is truncated, a missing key, a shape, dtype or frame count that disagrees,
  NaN/inf, an empty demo, a ``num_samples`` attribute that disagrees, a zero quaternion, quaternions stored
  ``(w, x, y, z)``, an arm count that differs between demos or from the expected one, robomimic's delta actions
  (:func:`sdp.data.episodes.delta_action_distance`; the message names the conversion to absolute actions), colours
  outside ``[0, 1]`` that are not 0-255 ones, fewer than :data:`MIN_POINTS` points;
- ``warnings``: what loads but deserves a look: other actions that do not look absolute, non-unit quaternions, a
  negative finger opening, gripper commands outside ``[-1, 1]``, positions in the wrong unit, 0-255 colours (divided
  by 255 on loading), degenerate point clouds, a ``total`` attribute that disagrees, an unfinished collection, missing
  ``env_args``;
- ``summary``: demos, steps, arms, point counts, value ranges, demo attributes, ``env_args``.

Every message says where (``data/demo_K/obs/KEY``), what was expected and what was found. The same conventions as
:mod:`sdp.data.episodes` (world frame, metres, radians, quaternions ``(x, y, z, w)``).

Scalar-first quaternions (:func:`quaternion_convention`, per demo and arm), which one row cannot reveal:

- *actions* (strong vote): with absolute actions (positions within :data:`ABSOLUTE_ACTION_M` of the gripper) the
  stored orientation must agree with the action's within :data:`AGREE_DEG`; off by more than :data:`DISAGREE_DEG`
  while the ``(w, x, y, z)`` reading agrees, the demo is scalar-first (a problem);
- *upright start* (weak vote): the first frame over :data:`DISAGREE_DEG` from upright as ``(x, y, z, w)`` but within
  :data:`UPRIGHT_DEG` of upright as ``(w, x, y, z)``; without strong votes the file is flagged when no demo votes
  ``(x, y, z, w)`` and at least half vote scalar-first (the dataset loader only warns on it).

Why these two, and their limits (delta actions, an upright start at yaw 0, component signs): docs/robustness.md.

Orientation offset (:func:`orientation_offset`, with absolute actions): the rotation ``D = R_obs^T R_act`` from the
observed gripper frame to the commanded one, per frame. Over :data:`OFFSET_DEG` on average, the observation and the
actions are in different frames. A *constant* offset (frames within :data:`CONSTANT_DEG` of the mean, demos agreeing)
is reported in the summary: robosuite's ``robot0_eef_quat`` is its hand body, a quarter turn about the approach axis
from the grip site its controller tracks; harmless for gripper-relative policies when training and deployment observe
the same frame, and ``orientation_key`` (``sdp train --orientation-key``) reads another key such as
``eef_quat_site``. An offset that is not constant is a warning: the observed frame is not a fixed frame of the gripper.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from sdp.geometry.rotations import axis_angle_to_matrix, quat_to_matrix

from . import episodes as _episodes
from .episodes import ABSOLUTE_ACTION_M, RGB_255_MIN, demo_names

__all__ = ["FileReport", "QuaternionCheck", "validate_file", "open_demo_file", "describe_open_error",
           "quaternion_convention", "episode_quaternion_problems", "orientation_offset", "describe_offset",
           "MIN_POINTS", "ABSOLUTE_ACTION_M", "AGREE_DEG", "DISAGREE_DEG", "UPRIGHT_DEG", "OFFSET_DEG",
           "CONSTANT_DEG"]

MIN_POINTS = 16  # the policies' minimum (sdp.policies.validation.MIN_POINTS; data must not import policies)
AGREE_DEG = 20.0  # median angle under which a quaternion reading agrees with the actions / with upright
DISAGREE_DEG = 45.0  # ... and over which it disagrees
UPRIGHT_DEG = 5.0  # a start within this of upright counts as upright (tight: this vote has no actions to back it)
OFFSET_DEG = 5.0  # a mean rotation from the observed to the commanded gripper frame over this is an offset
CONSTANT_DEG = 5.0  # ... constant when the frames' median angle from the mean (and the demos' means) is under this
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_DOWN = np.array([0.0, 0.0, -1.0])


# ---- opening a file ------------------------------------------------------------------------------------------------
def _looks_like(head: bytes) -> str:
    """A guess at what a non-hdf5 file is, from its first bytes."""
    if head.startswith(b"version https://git-lfs"):
        return "a Git LFS pointer, not the data (run `git lfs pull`)"
    for magic, what in ((b"PK\x03\x04", "a zip archive (a torch checkpoint or .npz?)"),
                        (b"\x93NUMPY", "a NumPy .npy file"),
                        (b"\x80", "a Python pickle"), (b"\x1f\x8b", "a gzip file"), (b"{", "JSON text"),
                        (b"\x89PNG", "a PNG image")):
        if head.startswith(magic):
            return what
    return "not hdf5 (no HDF5 signature at its start)"


def describe_open_error(path: str | Path, error: OSError) -> OSError:
    """An :class:`OSError` that says why h5py could not open ``path``: not hdf5, truncated, locked, ..."""
    p = Path(path)
    text = str(error)
    low = text.lower()
    if "truncated file" in low:
        import re

        m = re.search(r"eof = (\d+).*stored_eof = (\d+)", text)
        sizes = f"{int(m.group(1)):,} bytes of the {int(m.group(2)):,} its header records" if m else text
        return OSError(f"{p}: truncated hdf5 file ({sizes}); an interrupted download or copy? Copy it again")
    if "signature not found" in low:
        with open(p, "rb") as f:
            head = f.read(64)
        if head.startswith(_HDF5_SIGNATURE):  # pragma: no cover - signature present but h5py disagrees
            return OSError(f"{p}: damaged hdf5 file ({text})")
        return OSError(f"{p}: expected an hdf5 file, found {_looks_like(head)}")
    if "lock" in low:
        return OSError(f"{p}: locked by another process (a collection still writing it?); wait for it, or read it "
                       f"with HDF5_USE_FILE_LOCKING=FALSE ({text})")
    return OSError(f"{p}: cannot be opened as hdf5 ({text})")


def open_demo_file(path: str | Path):
    """``h5py.File(path, "r")`` with an error that says what is wrong with a file that cannot be opened."""
    import h5py

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file (expected a robomimic-style hdf5 demonstration file)")
    if p.is_dir():
        raise IsADirectoryError(f"{p}: is a folder, expected an hdf5 file")
    if p.stat().st_size == 0:
        raise OSError(f"{p}: empty file (0 bytes), expected an hdf5 file; an interrupted copy?")
    try:
        return h5py.File(p, "r")
    except OSError as e:
        raise describe_open_error(p, e) from e


# ---- quaternion convention -----------------------------------------------------------------------------------------
def _angle_deg(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Geodesic angle between rotations ``(..., 3, 3)``, degrees."""
    c = (np.trace(np.swapaxes(A, -1, -2) @ B, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


@dataclasses.dataclass
class QuaternionCheck:
    """The evidence on one demo's quaternions (one arm); angles in degrees, ``(read as xyzw, read as wxyz)``.

    Attributes:
        vote: ``"xyzw"``, ``"wxyz"`` or ``None`` (no evidence); strong: the vote comes from absolute actions.
        action_deg: median angle between the observed and the commanded orientation, or ``None`` (no absolute actions).
        upright_deg: angle of the first frame's gripper ``z`` axis from world ``-z``.
    """

    vote: str | None
    strong: bool
    action_deg: tuple[float, float] | None
    upright_deg: tuple[float, float]
    offset: np.ndarray | None = None  # (3, 3) mean rotation observed -> commanded frame (gripper frame), or None
    offset_spread_deg: float | None = None  # median angle of the frames' rotations from ``offset``

    def explain(self) -> str:
        parts = []
        if self.action_deg is not None:
            parts.append(f"read as (x, y, z, w) the orientations are on median {self.action_deg[0]:.1f} deg from the "
                         f"actions' orientations, read as (w, x, y, z) {self.action_deg[1]:.1f} deg")
        parts.append(f"the first frame's gripper z axis is {self.upright_deg[0]:.0f} deg from straight down read as "
                     f"(x, y, z, w), {self.upright_deg[1]:.0f} deg read as (w, x, y, z)")
        return "; ".join(parts)


def _vote(x: float, w: float, agree: float = AGREE_DEG) -> str | None:
    """The reading that agrees (angle under ``agree``) while the other disagrees (over :data:`DISAGREE_DEG`)."""
    if x < agree and w > DISAGREE_DEG:
        return "xyzw"
    if w < agree and x > DISAGREE_DEG:
        return "wxyz"
    return None


def _mean_rotation(D: np.ndarray) -> np.ndarray:
    """The rotation nearest (Frobenius) to the mean of rotations ``D (K, 3, 3)``."""
    U, _, Vt = np.linalg.svd(D.mean(axis=0))
    if np.linalg.det(U @ Vt) < 0:
        U[:, -1] *= -1
    return U @ Vt


def orientation_offset(R_obs: np.ndarray, R_act: np.ndarray) -> tuple[np.ndarray, float]:
    """``(D, spread)``: the mean rotation ``D (3, 3)`` from the observed gripper frames ``R_obs (T, 3, 3)`` to the
    commanded ones ``R_act (T, 3, 3)``, in the gripper frame (``R_act ~ R_obs D``), and the median angle (degrees) of
    the frames' own rotations ``R_obs^T R_act`` from it."""
    D_t = np.swapaxes(R_obs, -1, -2) @ R_act
    D = _mean_rotation(D_t)
    return D, float(np.median(_angle_deg(D_t, np.broadcast_to(D, D_t.shape))))


def describe_rotation(D: np.ndarray) -> str:
    """``"90.0 deg about the gripper's +z axis"`` (the axis named when it is within 10 deg of one, else its vector)."""
    angle = float(_angle_deg(np.eye(3), D))
    w = np.array([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]])
    if np.linalg.norm(w) < 1e-6:  # 0 or 180 deg: the axis from the symmetric part
        w = np.linalg.eigh(D + D.T)[1][:, -1]
    axis = w / np.linalg.norm(w)
    k = int(np.argmax(np.abs(axis)))
    if abs(axis[k]) > np.cos(np.radians(10.0)):
        return f"{angle:.1f} deg about the gripper's {'+' if axis[k] > 0 else '-'}{'xyz'[k]} axis"
    return f"{angle:.1f} deg about the gripper-frame axis ({axis[0]:.2f}, {axis[1]:.2f}, {axis[2]:.2f})"


def quaternion_convention(quat: np.ndarray, ee_pos: np.ndarray | None = None, action_pos: np.ndarray | None = None,
                          action_rot: np.ndarray | None = None) -> QuaternionCheck:
    """Which order ``quat (T, 4)`` is stored in, judged from the actions and the start pose (module docstring;
    docs/robustness.md).

    Args:
        quat: one arm's ``eef_quat`` rows as stored (non-zero).
        ee_pos: ``(T, 3)`` gripper positions, metres; action_pos: ``(T, 3)`` action positions; action_rot:
            ``(T, 3, 3)`` action orientations (columns = gripper axes, world frame). Without them only the start votes.
    """
    q = np.asarray(quat, dtype=np.float64)
    R_x = quat_to_matrix(q)  # read as (x, y, z, w)
    R_w = quat_to_matrix(q[:, [1, 2, 3, 0]])  # read as (w, x, y, z)
    upright = (float(np.degrees(np.arccos(np.clip(R_x[0, :, 2] @ _DOWN, -1, 1)))),
               float(np.degrees(np.arccos(np.clip(R_w[0, :, 2] @ _DOWN, -1, 1)))))
    action_deg = None
    if ee_pos is not None and action_pos is not None and action_rot is not None and len(q):
        dist = np.linalg.norm(np.asarray(action_pos, np.float64) - np.asarray(ee_pos, np.float64), axis=-1)
        if np.median(dist) < ABSOLUTE_ACTION_M:
            action_deg = (float(np.median(_angle_deg(R_x, action_rot))), float(np.median(_angle_deg(R_w, action_rot))))
    check = None
    if action_deg is not None:
        vote = _vote(*action_deg)
        if vote is not None:
            check = QuaternionCheck(vote, True, action_deg, upright)
    if check is None:
        check = QuaternionCheck(_vote(*upright, agree=UPRIGHT_DEG), False, action_deg, upright)
    if action_deg is not None:  # the offset in the reading voted for ((x, y, z, w) when undecided)
        check.offset, check.offset_spread_deg = orientation_offset(R_w if check.vote == "wxyz" else R_x,
                                                                   np.asarray(action_rot, np.float64))
    return check


# ---- the report ----------------------------------------------------------------------------------------------------
@dataclasses.dataclass
class FileReport:
    """What :func:`validate_file` found in one file.

    Attributes:
        path: the file; problems: messages of what is wrong (empty: the file is usable); warnings: what to look at;
        summary: ``demos``, ``steps`` (total, min, mean, max), ``arms``, ``points`` (counts per frame), ``ranges``
            (per quantity ``[min, max]``), ``attributes`` (demo attributes and how many demos have each),
            ``success`` (counts of a per-demo success attribute, if any), ``env_args``, ``complete``, ``quaternions``,
            ``orientation_offset`` (observed vs commanded gripper frames, :func:`describe_offset`; ``None`` without
            absolute actions).
    """

    path: str
    problems: list[str] = dataclasses.field(default_factory=list)
    warnings: list[str] = dataclasses.field(default_factory=list)
    summary: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems


class _Range:
    """Running per-column ``[min, max]`` of arrays ``(..., C)``."""

    def __init__(self):
        self.lo = self.hi = None

    def add(self, a: np.ndarray) -> None:
        a = np.asarray(a, dtype=np.float64).reshape(-1, a.shape[-1]) if a.size else None
        if a is None:
            return
        lo, hi = a.min(0), a.max(0)
        self.lo = lo if self.lo is None else np.minimum(self.lo, lo)
        self.hi = hi if self.hi is None else np.maximum(self.hi, hi)

    def value(self) -> list[list[float]] | None:
        return None if self.lo is None else [[round(float(x), 4) for x in self.lo],
                                             [round(float(x), 4) for x in self.hi]]


def _nonfinite(arr: np.ndarray) -> str | None:
    bad = ~np.isfinite(arr)
    if not bad.any():
        return None
    frames = np.nonzero(bad.reshape(bad.shape[0], -1).any(1))[0] if arr.ndim else [0]
    return f"{int(bad.sum())} NaN/inf value(s) in {len(frames)} frame(s), first at frame {int(frames[0])}"


class _DemoChecker:
    """Checks one demo, appending messages to the report; keeps what the summary needs."""

    KEYS = {"eef_pos": ((3,), "(T, 3) metres"), "eef_quat": ((4,), "(T, 4) quaternion x y z w"),
            "gripper_qpos": ((2,), "(T, 2) finger joints, metres")}

    def __init__(self, report: FileReport, demo, where: str, stats: dict, orientation_key: str = "eef_quat"):
        self.r, self.demo, self.where, self.stats = report, demo, where, stats
        self.keys = {(orientation_key if k == "eef_quat" else k): v for k, v in self.KEYS.items()}
        self.orientation_key = orientation_key

    def problem(self, key: str, msg: str) -> None:
        self.r.problems.append(f"{self.where}/{key}: {msg}" if key else f"{self.where}: {msg}")

    def warn(self, key: str, msg: str) -> None:
        self.r.warnings.append(f"{self.where}/{key}: {msg}" if key else f"{self.where}: {msg}")

    def read(self, group, key: str, rel: str, tail: tuple[int, ...] | None, hint: str, T: int | None):
        """The array at ``group[key]`` if present, numeric, finite, shaped ``(T, *tail)``; else ``None`` (reported)."""
        if key not in group:
            self.problem(rel, f"missing (expected {hint})")
            return None
        try:
            arr = np.asarray(group[key][()])
        except (OSError, TypeError, ValueError) as e:
            self.problem(rel, f"cannot be read ({e}); the file may be damaged")
            return None
        if arr.dtype.kind not in "fiu":
            self.problem(rel, f"expected numbers {hint}, found dtype {arr.dtype}")
            return None
        if tail is not None and (arr.ndim != 1 + len(tail) or tuple(arr.shape[1:]) != tail):
            self.problem(rel, f"expected shape {hint}, found {arr.shape}")
            return None
        if T is not None and arr.shape[0] != T:
            self.problem(rel, f"expected {T} frames (as 'actions'), found {arr.shape[0]}")
            return None
        bad = _nonfinite(arr)
        if bad:
            self.problem(rel, f"expected finite numbers, found {bad}")
            return None
        return arr

    def run(self, file_arms: int | None, n_arms: int | None) -> int | None:
        """Check the demo; returns its arm count (``None`` if it has no ``obs``)."""
        d, st = self.demo, self.stats
        if "obs" not in d:
            self.problem("obs", "missing group (expected obs/robot0_eef_pos, ... )")
            return None
        obs = d["obs"]
        arms = 2 if "robot1_eef_pos" in obs else 1
        want = n_arms if n_arms is not None else file_arms
        if want is not None and arms != want:
            why = "as asked" if n_arms is not None else "as the first demo"
            self.problem("obs", f"expected {want} arm(s) ({why}), found {arms} (robot1_* keys "
                                f"{'present' if arms == 2 else 'absent'})")
        actions = self.read(d, "actions", "actions", None, f"(T, {7 * arms}) position + axis-angle + gripper per arm",
                            None)
        T = None
        if actions is not None:
            if actions.ndim != 2 or actions.shape[1] % 7:
                self.problem("actions", f"expected shape (T, {7 * arms}) (7 per arm), found {actions.shape}")
                actions = None
            elif actions.shape[1] != 7 * arms:
                self.problem("actions", f"expected {7 * arms} columns for the {arms} arm(s) of obs/, found "
                                        f"{actions.shape[1]} ({actions.shape[1] // 7} arm(s))")
                actions = None
        if actions is not None:
            T = actions.shape[0]
            if T == 0:
                self.problem("actions", "expected at least one frame, found an empty demonstration (0 frames)")
            num = d.attrs.get("num_samples")
            if num is not None and int(num) != T:
                self.problem("", f"expected attribute num_samples = {T} (the frames of 'actions'), found {int(num)}")
            st["lengths"].append(T)
        for i in range(arms):
            self._arm(obs, i, T, None if actions is None else actions[:, 7 * i: 7 * i + 7])
        self._points(obs, T)
        if "rewards" in d and d["rewards"].shape and d["rewards"].shape[0]:
            st["rewards"]["demos"] += 1
            st["rewards"]["last_positive"] += bool(d["rewards"][-1] > 0)
        for k, v in d.attrs.items():
            st["attrs"][k] = st["attrs"].get(k, 0) + 1
            if k.lower() in ("success", "succeeded", "is_success"):
                st["success"][str(bool(v))] = st["success"].get(str(bool(v)), 0) + 1
        return arms

    def _arm(self, obs, i: int, T: int | None, act: np.ndarray | None) -> None:
        st, arrays = self.stats, {}
        for k, (tail, hint) in self.keys.items():
            arrays[k] = self.read(obs, f"robot{i}_{k}", f"obs/robot{i}_{k}", tail, hint, T)
        p, q, g = arrays["eef_pos"], arrays[self.orientation_key], arrays["gripper_qpos"]
        if i == 0:
            st["quat_keys"].update(k for k in obs if k.startswith("robot0_eef_quat"))
        if act is not None:
            st["action_pos"].add(act[:, :3])
            st["action_angle_deg"].add(np.degrees(np.linalg.norm(act[:, 3:6], axis=-1, keepdims=True)))
            st["gripper_command"].add(act[:, 6:7])
            if np.abs(act[:, 6]).max(initial=0) > 1.0 + 1e-6:
                self.warn("actions", f"arm {i}: expected gripper commands in [-1, 1] (-1 open, +1 closed), found "
                                     f"[{act[:, 6].min():.3g}, {act[:, 6].max():.3g}]")
        if p is not None:
            st["ee_pos"].add(p)
            if len(p) and np.median(np.linalg.norm(p, axis=-1)) > 5.0:
                self.warn(f"obs/robot{i}_eef_pos", f"expected metres, found positions on median "
                                                    f"{np.median(np.linalg.norm(p, axis=-1)):.3g} from the origin "
                                                    "(millimetres?)")
            delta = _episodes.delta_action_distance(act, p) if act is not None else None
            if delta is not None:
                says = self.stats.get("control_delta")
                self.r.problems.append(_episodes.delta_action_message(self.where, i, delta, says))
            elif act is not None and len(p):
                dist = float(np.median(np.linalg.norm(act[:, :3] - p, axis=-1)))
                if dist > ABSOLUTE_ACTION_M:
                    self.warn("actions", f"arm {i}: expected absolute positions near the gripper, found them on median "
                                         f"{dist:.3g} m from obs/robot{i}_eef_pos (delta actions?)")
        if g is not None and len(g):
            opening = g[:, 0] - g[:, 1]
            st["gripper_opening"].add(opening[:, None])
            if opening.min() < -1e-3:
                self.warn(f"obs/robot{i}_gripper_qpos", f"expected an opening q0 - q1 >= 0, found down to "
                                                         f"{opening.min():.3g} m (finger joint signs swapped?)")
        if q is None or not len(q):
            return
        norm = np.linalg.norm(q, axis=-1)
        qkey = f"obs/robot{i}_{self.orientation_key}"
        if norm.min() < 1e-8:
            self.problem(qkey, f"expected unit quaternions, found a zero quaternion at frame {int(np.argmin(norm))}")
            return
        if np.abs(norm - 1).max() > 1e-3:
            self.warn(qkey, f"expected unit quaternions, found norms in [{norm.min():.4g}, {norm.max():.4g}] "
                            f"(normalised on loading)")
        check = (quaternion_convention(q, p, act[:, :3], axis_angle_to_matrix(act[:, 3:6]))
                 if act is not None and p is not None else quaternion_convention(q))
        st["quat_checks"].append((self.where, i, check))

    def _points(self, obs, T: int | None) -> None:
        st = self.stats
        pc = self.read(obs, "point_cloud", "obs/point_cloud", None, "(T, N, 6) xyz + rgb", T)
        if pc is None:
            return
        if pc.ndim != 3 or pc.shape[2] != 6:
            extra = " (xyz without rgb?)" if pc.ndim == 3 and pc.shape[2] == 3 else ""
            self.problem("obs/point_cloud", f"expected shape (T, N, 6) xyz + rgb, found {pc.shape}{extra}")
            return
        n = pc.shape[1]
        st["points"].add(n)
        if not len(pc):
            return
        if n < MIN_POINTS:
            self.problem("obs/point_cloud", f"expected at least {MIN_POINTS} points per frame, found {n}")
            return
        st["xyz"].add(pc[..., :3])
        st["rgb"].add(pc[..., 3:].reshape(-1, 1))
        rgb_lo, rgb_hi = float(pc[..., 3:].min(initial=0)), float(pc[..., 3:].max(initial=0))
        if rgb_lo >= 0.0 and RGB_255_MIN < rgb_hi <= 255.0 + 1e-3:
            self.warn("obs/point_cloud", f"expected rgb in [0, 1], found [{rgb_lo:.3g}, {rgb_hi:.3g}]: 0-255 colours, "
                                         f"divided by 255 on loading")
        elif rgb_lo < -1e-6 or rgb_hi > 1 + 1e-6:
            self.problem("obs/point_cloud", f"expected rgb in [0, 1], found [{rgb_lo:.3g}, {rgb_hi:.3g}]")
        spread = np.ptp(pc[..., :3], axis=1).max(-1)  # (T,) largest extent of each frame, metres
        flat = np.nonzero(spread < 1e-6)[0]
        if len(flat):
            self.warn("obs/point_cloud", f"expected points spread over the scene, found {len(flat)} frame(s) whose "
                                         f"points all coincide, first at frame {int(flat[0])}")
        if np.median(spread) > 10.0:
            self.warn("obs/point_cloud", f"expected metres, found clouds {np.median(spread):.3g} across (millimetres?)")


class _Counts:
    """A set of integers (point counts)."""

    def __init__(self):
        self.values: set[int] = set()

    def add(self, n: int) -> None:
        self.values.add(int(n))


def _convention_problems(checks: list[tuple[str, int, QuaternionCheck]], n_demos: int,
                         key: str = "eef_quat") -> tuple[list[str], list[str]]:
    """``(from the actions, from the start)``: problem messages from the per-demo votes ``(where, arm, check)``
    (rules in the module docstring)."""
    fix = "reorder with q[:, [1, 2, 3, 0]]"
    strong = [f"{where}/obs/robot{i}_{key}: expected (x, y, z, w) quaternions, found (w, x, y, z) (scalar first): "
              f"{c.explain()}; {fix}" for where, i, c in checks if c.strong and c.vote == "wxyz"]
    if any(c.strong for _, _, c in checks) or any(c.vote == "xyzw" for _, _, c in checks):
        return strong, []
    weak = [(where, i, c) for where, i, c in checks if c.vote == "wxyz"]
    if not weak or len(weak) < max(1, n_demos // 2):
        return strong, []
    where, i, c = weak[0]
    return strong, [f"{where}/obs/robot{i}_{key}: expected (x, y, z, w) quaternions, found (w, x, y, z) "
                    f"(scalar first) in {len(weak)} of {n_demos} demos judged by their start (grippers are expected "
                    f"to start upright; if yours do not, ignore this): {c.explain()}; {fix}"]


def _convention_summary(checks: list[tuple[str, int, QuaternionCheck]], problems: list[str]) -> dict[str, Any]:
    votes = {"xyzw": sum(c.vote == "xyzw" for _, _, c in checks), "wxyz": sum(c.vote == "wxyz" for _, _, c in checks)}
    med = [c.action_deg[0] for _, _, c in checks if c.action_deg is not None]
    verdict = "(w, x, y, z): wrong" if problems else "(x, y, z, w)" if votes["xyzw"] else "undetermined"
    return {"convention": verdict, "votes": votes, "strong_votes": sum(c.strong for _, _, c in checks),
            "median_deg_to_actions": round(float(np.median(med)), 3) if med else None}


def _offset_findings(checks: list[tuple[str, int, QuaternionCheck]], key: str) -> tuple[dict | None, list[str]]:
    """``(summary, warnings)`` of the orientation offsets of the demos' checks (module docstring); ``key``: the
    orientation key read (``eef_quat``)."""
    found = [(where, i, c) for where, i, c in checks if c.offset is not None]
    if not found:
        return None, []
    D = _mean_rotation(np.stack([c.offset for _, _, c in found]))
    angle = float(_angle_deg(np.eye(3), D))
    demo_dev = max(float(_angle_deg(c.offset, D)) for _, _, c in found)
    spread = float(np.median([c.offset_spread_deg for _, _, c in found]))
    constant = spread < CONSTANT_DEG and demo_dev < CONSTANT_DEG
    summary = {"deg": round(angle, 2), "about": describe_rotation(D), "spread_deg": round(spread, 2),
               "max_demo_deg": round(demo_dev, 2), "constant": bool(constant), "demos": len(found)}
    if angle <= OFFSET_DEG or constant:
        return summary, []
    worst = max(found, key=lambda w: w[2].offset_spread_deg)
    return summary, [f"{worst[0]}/obs/robot{worst[1]}_{key}: expected the observed orientations a fixed rotation of "
                     f"the actions' orientations, found them {angle:.1f} deg from them on average with frames "
                     f"{spread:.1f} deg (median) from that and demos up to {demo_dev:.1f} deg apart: the observed "
                     f"frame is not a fixed frame of the gripper (another body's orientation? a key read from "
                     f"another arm?)"]


def describe_offset(summary: dict | None) -> str:
    """One line on the ``orientation_offset`` summary of :func:`validate_file`."""
    if summary is None:
        return "no absolute actions to compare with"
    if summary["deg"] <= OFFSET_DEG:
        return (f"observed and commanded gripper frames agree ({summary['deg']:.1f} deg apart on average, "
                f"{summary['demos']} demo-arms)")
    key = summary.get("key", "eef_quat")
    if not summary["constant"]:
        return (f"obs/robot*_{key} is {summary['about']} from the actions' orientations on average, NOT constant "
                f"(frames {summary['spread_deg']:.1f} deg from the mean, demos up to {summary['max_demo_deg']:.1f} "
                f"deg apart)")
    others = summary.get("other_keys") or []
    other = f"; the file also has {', '.join(others)} (sdp train --orientation-key KEY reads one)" if others else ""
    return (f"obs/robot*_{key} is a constant {summary['about']} from the actions' orientations (frames within "
            f"{summary['spread_deg']:.1f} deg, demos within {summary['max_demo_deg']:.1f} deg): harmless for "
            f"gripper-relative policies when training and deployment observe the same frame{other}")


def episode_quaternion_problems(episodes) -> tuple[list[str], list[str]]:
    """Quaternion-convention findings on loaded episodes (:class:`sdp.data.episodes.Episode`: ``name``,
    ``ee_pos (T, A, 3)``, ``ee_rot (T, A, 3, 3)`` read as ``(x, y, z, w)``, ``action (T, A, 13)``):
    ``(messages backed by the actions, messages from the upright start only)``; both empty if none.

    The stored quaternion is recovered from ``ee_rot`` up to its sign, which changes neither reading.
    """
    from sdp.geometry.rotations import matrix_to_quat

    checks = []
    for e in episodes:
        for i in range(e.ee_rot.shape[1]):
            if not len(e):
                continue
            R_act = np.swapaxes(e.action[:, i, 3:12].reshape(-1, 3, 3), -1, -2).astype(np.float64)  # columns -> matrix
            c = quaternion_convention(matrix_to_quat(e.ee_rot[:, i].astype(np.float64)), e.ee_pos[:, i],
                                      e.action[:, i, :3], R_act)
            checks.append((e.name, i, c))
    return _convention_problems(checks, len(episodes))


def _env_args(data, report: FileReport) -> Any:
    """The ``env_args`` attribute of ``data`` parsed from JSON (the raw value, or None, with a warning otherwise)."""
    env_args = data.attrs.get("env_args")
    if env_args is None:
        report.warnings.append("data: attribute env_args missing (expected JSON: task, tilt, seed, ...)")
        return None
    try:
        return json.loads(env_args)
    except (TypeError, ValueError):
        report.warnings.append(f"data: attribute env_args is not JSON, found {str(env_args)[:80]!r}")
        return env_args


def _check_totals(data, lengths: list[int], report: FileReport) -> Any:
    """Warn when the ``total`` attribute disagrees with the demos or ``complete`` is False; returns ``complete``."""
    total = data.attrs.get("total")
    if total is not None and lengths and int(total) != sum(lengths):
        report.warnings.append(f"data: attribute total = {int(total)}, but the demos hold {sum(lengths)} steps")
    complete = data.attrs.get("complete")
    if complete is not None and not bool(complete):
        report.warnings.append("data: attribute complete = False (a collection that was interrupted or is running; "
                               "sdp collect --resume continues it)")
    return complete


def _quaternion_findings(stats: dict, n_demos: int, orientation_key: str, report: FileReport) -> tuple[Any, Any]:
    """The quaternion convention and orientation-offset findings of the collected checks: problems and warnings added
    to ``report``; returns the summary's ``quaternions`` and ``orientation_offset`` entries."""
    strong, weak = _convention_problems(stats["quat_checks"], n_demos, orientation_key)
    quat_problems = strong + weak
    report.problems.extend(quat_problems)
    quats = _convention_summary(stats["quat_checks"], quat_problems)
    offset, offset_warnings = _offset_findings(stats["quat_checks"], orientation_key)
    report.warnings.extend(offset_warnings)
    if offset is not None:
        offset["key"] = orientation_key
        offset["other_keys"] = sorted(k for k in stats["quat_keys"] if k != f"robot0_{orientation_key}")
    return quats, offset


def validate_file(path: str | Path, n_arms: int | None = None, orientation_key: str = "eef_quat") -> FileReport:
    """Check every demo of ``path`` and summarise it (see the module docstring); never raises for a bad file.

    Args:
        path: a robomimic-style hdf5 file (docs/interfaces.md).
        n_arms: arms expected (1 or 2); ``None`` takes the first demo's and requires the others to agree.
        orientation_key: the orientation read is ``obs/robot{i}_<orientation_key>`` (as the loader's option).
    """
    report = FileReport(str(path))
    try:
        f = open_demo_file(path)
    except OSError as e:
        report.problems.append(str(e))
        return report
    orientation_key = _episodes.check_orientation_key(orientation_key)
    stats = {"lengths": [], "points": _Counts(), "attrs": {}, "success": {}, "quat_checks": [], "quat_keys": set(),
             "rewards": {"demos": 0, "last_positive": 0},
             **{k: _Range() for k in ("ee_pos", "action_pos", "action_angle_deg", "gripper_command", "gripper_opening",
                                      "xyz", "rgb")}}
    with f:
        if "data" not in f:
            report.problems.append(f"{path}: missing group 'data' (expected robomimic layout data/demo_K/...), "
                                   f"found top-level keys {sorted(f.keys())}")
            return report
        data = f["data"]
        env_args = _env_args(data, report)
        stats["control_delta"] = _episodes.control_delta(env_args) if isinstance(env_args, dict) else None
        names = demo_names(data)
        if not names:
            report.problems.append(f"data: expected demos data/demo_K, found none (keys {sorted(data.keys())[:10]})")
        arms = None
        for name in names:
            a = _DemoChecker(report, data[name], f"data/{name}", stats, orientation_key).run(arms, n_arms)
            arms = a if arms is None else arms
        lengths = stats["lengths"]
        complete = _check_totals(data, lengths, report)
        counts = sorted(stats["points"].values)
        if len(counts) > 1:
            report.warnings.append(f"obs/point_cloud: point counts differ across demos {counts}; the dataset resamples "
                                   f"them to the policy's n_points")
        quats, offset = _quaternion_findings(stats, len(names), orientation_key, report)
    report.summary = {
        "demos": len(names), "steps": {"total": int(sum(lengths)), "min": min(lengths, default=0),
                                       "mean": round(float(np.mean(lengths)), 1) if lengths else 0.0,
                                       "max": max(lengths, default=0)},
        "arms": arms, "points": counts, "env_args": env_args,
        "complete": None if complete is None else bool(complete),
        "ranges": {k: stats[k].value() for k in ("ee_pos", "action_pos", "action_angle_deg", "gripper_command",
                                                  "gripper_opening", "xyz", "rgb")},
        "attributes": stats["attrs"], "success": stats["success"] or None, "rewards": stats["rewards"],
        "quaternions": quats, "control_delta": stats["control_delta"], "orientation_offset": offset,
    }
    return report
