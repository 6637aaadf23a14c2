"""Writing and reading robomimic-style hdf5 demonstrations (docs/design.md section 6, docs/interfaces.md).

Layout written by :class:`DemoWriter` (``A`` arms, ``T`` steps, ``N`` points; world frame, metres)::

    data.attrs["env_args"]   JSON: {"env_name", "type", "env_kwargs": {task, tilt_deg, n_points, ...}, "task",
                             "tilt_deg", "seed"}
    data.attrs["total"]      total number of samples (steps) over all demos
    data.attrs["complete"]   False while a collection is running, True once it finished
    data/demo_K/obs/point_cloud          (T, N, 6) float32   xyz, rgb in [0, 1]
    data/demo_K/obs/robot{i}_eef_pos     (T, 3)    float64
    data/demo_K/obs/robot{i}_eef_quat    (T, 4)    float64   (x, y, z, w)
    data/demo_K/obs/robot{i}_gripper_qpos (T, 2)   float64   finger joints, opening = q0 - q1
    data/demo_K/actions                  (T, 7 A)  float64   per arm: absolute position, axis-angle, gripper command
    data/demo_K/rewards, dones           (T,)
    data/demo_K/states                   (T, S)    float64   simulator state (optional)
    data/demo_K.attrs["num_samples"] = T, plus anything given (seed, drawn tilt, ...; JSON for non-scalars)

Crash safety: the file is closed after every demo (and reopened for the next), so between demos it is always a
complete, consistent hdf5 file; a process killed at any time loses at most the demo being written. A demo's group is
created, filled and flushed in one short step. Readers may open the file while a collection runs: the writer waits
for their (shared) hdf5 lock before it appends.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DemoWriter", "read_demo", "demo_seeds", "list_demos", "read_env_args", "actions_to_env", "env_to_actions"]


def _attr_value(v: Any):
    if isinstance(v, (bool, int, float, str, np.integer, np.floating, np.bool_)):
        return v
    return json.dumps(v)


def _open(path: Path, mode: str, timeout: float = 30.0):
    """``h5py.File(path, mode)``, waiting while another process (a reader looking at a running collection) holds its
    lock."""
    import time

    import h5py

    deadline = time.monotonic() + timeout
    while True:
        try:
            return h5py.File(path, mode)
        except OSError as e:
            if "lock" not in str(e).lower() or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def env_to_actions(env_actions: np.ndarray) -> np.ndarray:
    """Env actions ``(T, A, 13)`` ``[p, R cols, g]`` -> file actions ``(T, 7 A)`` (position, axis-angle, gripper per
    arm)."""
    from sdp.geometry.rotations import matrix_to_axis_angle, project_to_rotation

    a = np.asarray(env_actions, dtype=np.float64)
    if a.ndim != 3 or a.shape[-1] != 13:
        raise ValueError(f"env actions must be (T, A, 13), got {a.shape}")
    R = project_to_rotation(np.swapaxes(a[..., 3:12].reshape(*a.shape[:2], 3, 3), -1, -2))
    out = np.concatenate([a[..., :3], matrix_to_axis_angle(R), a[..., 12:13]], axis=-1)  # (T, A, 7)
    return out.reshape(a.shape[0], -1)


def actions_to_env(file_actions: np.ndarray, n_arms: int) -> np.ndarray:
    """File actions ``(T, 7 A)`` -> env actions ``(T, A, 13)`` (inverse of :func:`env_to_actions`)."""
    from sdp.geometry.rotations import axis_angle_to_matrix

    a = np.asarray(file_actions, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 7 * n_arms:
        raise ValueError(f"file actions must be (T, {7 * n_arms}), got {a.shape}")
    a = a.reshape(a.shape[0], n_arms, 7)
    R = axis_angle_to_matrix(a[..., 3:6])
    cols = np.swapaxes(R, -1, -2).reshape(*a.shape[:2], 9)
    return np.concatenate([a[..., :3], cols, a[..., 6:7]], axis=-1)


class DemoWriter:
    """Appends demonstrations to a robomimic-style hdf5 file, one complete, flushed demo at a time.

    Args:
        path: the hdf5 file.
        env_args: environment description stored as ``data.attrs["env_args"]`` (JSON).
        attrs: extra attributes of ``data`` (JSON for non-scalars), for example camera intrinsics.
        mode: ``"w"`` new file (fails if it exists unless ``overwrite``), ``"a"`` resume an existing file (its
            ``env_args`` must match) or create it.
        compression: hdf5 filter for the point clouds (``None``, ``"gzip"`` or ``"lzf"``).
    """

    def __init__(self, path: str | os.PathLike, env_args: Mapping[str, Any], attrs: Mapping[str, Any] | None = None,
                 mode: str = "w", overwrite: bool = False, compression: str | None = None):
        import h5py

        self.path = Path(path)
        self.compression = compression
        self.env_args = dict(env_args)
        if mode not in ("w", "a"):
            raise ValueError(f"mode must be 'w' or 'a', got {mode!r}")
        if mode == "w" and self.path.exists() and not overwrite:
            raise FileExistsError(f"{self.path} exists; pass overwrite=True (--overwrite) or resume it (--resume)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if mode == "a" and self.path.exists():
            with h5py.File(self.path, "r") as f:
                old = json.loads(f["data"].attrs["env_args"])
                if old != json.loads(json.dumps(self.env_args)):
                    raise ValueError(f"{self.path} was collected with env_args {old}, not {self.env_args}")
                self.n_demos = len([k for k in f["data"] if k.startswith("demo_")])
                self.total = int(f["data"].attrs.get("total", 0))
            with _open(self.path, "a") as f:
                f["data"].attrs["complete"] = False
            return
        with h5py.File(self.path, "w") as f:
            data = f.create_group("data")
            data.attrs["env_args"] = json.dumps(self.env_args)
            data.attrs["total"] = 0
            data.attrs["complete"] = False
            for k, v in (attrs or {}).items():
                data.attrs[k] = _attr_value(v)
        self.n_demos, self.total = 0, 0

    def add(self, obs: Mapping[str, np.ndarray], actions: np.ndarray, attrs: Mapping[str, Any] | None = None,
            states: np.ndarray | None = None, rewards: np.ndarray | None = None) -> str:
        """Write one demo (``obs`` keys as in the module docstring, each with ``T`` rows; ``actions (T, 7 A)``); returns
        its name."""
        actions = np.asarray(actions, dtype=np.float64)
        T = actions.shape[0]
        for k, v in obs.items():
            if np.asarray(v).shape[0] != T:
                raise ValueError(f"obs[{k!r}] has {np.asarray(v).shape[0]} rows, actions have {T}")
        name = f"demo_{self.n_demos}"
        with _open(self.path, "a") as f:
            g = f["data"].create_group(name)
            og = g.create_group("obs")
            for k, v in obs.items():
                v = np.asarray(v)
                if k == "point_cloud":
                    og.create_dataset(k, data=v.astype(np.float32), compression=self.compression,
                                      chunks=(1, *v.shape[1:]) if T > 0 else None)
                else:
                    og.create_dataset(k, data=v.astype(np.float64))
            g.create_dataset("actions", data=actions)
            r = np.zeros(T) if rewards is None else np.asarray(rewards, dtype=np.float64)
            g.create_dataset("rewards", data=r)
            dones = np.zeros(T, dtype=np.int64)
            if T:
                dones[-1] = 1
            g.create_dataset("dones", data=dones)
            if states is not None:
                g.create_dataset("states", data=np.asarray(states, dtype=np.float64))
            g.attrs["num_samples"] = T
            for k, v in (attrs or {}).items():
                g.attrs[k] = _attr_value(v)
            self.total += T
            f["data"].attrs["total"] = self.total
            f.flush()
        self.n_demos += 1
        return name

    def finish(self) -> None:
        """Mark the collection complete."""
        with _open(self.path, "a") as f:
            f["data"].attrs["complete"] = True
            f["data"].attrs["total"] = self.total


def list_demos(path: str | os.PathLike) -> list[str]:
    """Demo names in ``path`` sorted by index (``demo_0``, ``demo_1``, ...)."""
    import h5py

    with h5py.File(path, "r") as f:
        names = [k for k in f["data"] if k.startswith("demo_")]
    return sorted(names, key=lambda n: int(n.split("_")[1]))


def read_env_args(path: str | os.PathLike) -> dict:
    """``data.attrs["env_args"]`` of a demo file, parsed."""
    import h5py

    with h5py.File(path, "r") as f:
        return json.loads(f["data"].attrs["env_args"])


def demo_seeds(path: str | os.PathLike) -> dict[str, int | None]:
    """``{demo name: episode seed}`` of a file written by ``sdp collect`` (``None`` where a demo has no ``seed``
    attribute), in demo order."""
    import h5py

    with h5py.File(path, "r") as f:
        names = sorted((k for k in f["data"] if k.startswith("demo_")), key=lambda n: int(n.split("_")[1]))
        return {n: (int(f["data"][n].attrs["seed"]) if "seed" in f["data"][n].attrs else None) for n in names}


def read_demo(path: str | os.PathLike, name: str) -> dict[str, Any]:
    """One demo as a dict: ``obs`` (dict of arrays), ``actions``, ``rewards``, ``dones``, ``states`` (if any),
    ``attrs``."""
    import h5py

    with h5py.File(path, "r") as f:
        g = f["data"][name]
        out = {"obs": {k: g["obs"][k][()] for k in g["obs"]}, "actions": g["actions"][()],
               "rewards": g["rewards"][()], "dones": g["dones"][()], "attrs": dict(g.attrs)}
        if "states" in g:
            out["states"] = g["states"][()]
    return out
