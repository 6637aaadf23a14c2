"""Hand-made robomimic-style hdf5 files for the tests (no simulator), with values that encode demo and frame.

For demo ``d``, frame ``t`` and arm ``i``:

- ``robot{i}_eef_pos = (t, d, i)``, ``robot{i}_eef_quat``: rotation by ``0.1 t`` about z, ``(x, y, z, w)``;
- ``robot{i}_gripper_qpos = (0.01 t, -0.01 t)`` (opening ``0.02 t``);
- ``actions`` per arm: position ``(t + 0.5, d, i)``, axis-angle ``(0, 0, 0.1 t + 0.05)``, gripper ``+1`` if ``t`` odd
  else ``-1``;
- ``point_cloud[t, n] = (t, n, d, 0.5, 0.5, 0.5)`` (so a point's x says its frame and y its index).
"""

from __future__ import annotations

import json

import h5py
import numpy as np


def demo_arrays(d: int, T: int, n_points: int, n_arms: int) -> dict[str, np.ndarray]:
    t = np.arange(T, dtype=np.float64)
    out = {}
    acts = []
    for i in range(n_arms):
        out[f"obs/robot{i}_eef_pos"] = np.stack([t, np.full(T, d), np.full(T, i)], -1)
        half = 0.05 * t
        out[f"obs/robot{i}_eef_quat"] = np.stack([0 * t, 0 * t, np.sin(half), np.cos(half)], -1)
        out[f"obs/robot{i}_gripper_qpos"] = np.stack([0.01 * t, -0.01 * t], -1)
        acts.append(np.stack([t + 0.5, np.full(T, d), np.full(T, i), 0 * t, 0 * t, 0.1 * t + 0.05,
                              np.where(t % 2 == 1, 1.0, -1.0)], -1))
    out["actions"] = np.concatenate(acts, -1)
    pc = np.zeros((T, n_points, 6))
    pc[:, :, 0] = t[:, None]
    pc[:, :, 1] = np.arange(n_points)[None, :]
    pc[:, :, 2] = d
    pc[:, :, 3:] = 0.5
    out["obs/point_cloud"] = pc
    return out


def write_demo_file(path, lengths=(5, 7), n_points: int = 32, n_arms: int = 1, drop: str | None = None,
                    point_noise: float = 0.0, seed: int = 0, dtype=np.float32):
    """Write demos ``demo_0 ...`` of the given lengths; ``drop`` names a key of demo 0 to leave out (error tests)."""
    rng = np.random.default_rng(seed)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        for d, T in enumerate(lengths):
            g = data.create_group(f"demo_{d}")
            g.attrs["num_samples"] = T
            for key, arr in demo_arrays(d, T, n_points, n_arms).items():
                if d == 0 and key == drop:
                    continue
                if key == "obs/point_cloud" and point_noise:
                    arr = arr + point_noise * rng.normal(size=arr.shape) * np.r_[1, 1, 1, 0, 0, 0]
                g.create_dataset(key, data=arr.astype(dtype))
        data.attrs["total"] = int(sum(lengths))
        data.attrs["env_args"] = json.dumps({"task": "handmade", "tilt_deg": 0.0})
    return path
