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


# ---- the layout of the published EquiDiff / SDP point-cloud files (MimicGen tasks, `*_pc_abs.hdf5`) ----------------
# Written as robomimic's dataset_states_to_obs (with EquiDiff's point-cloud observations) and EquiDiff's conversion to
# absolute actions leave them: robomimic's keys, dtypes and attributes; `obs/point_cloud` (T, 1024, 6) float64, xyz
# in the world frame and rgb in [0, 1], gzip-compressed like every observation; images and voxels beside it; the
# conversion copies the file and rewrites only `actions`, so `env_args` still says `control_delta: true`.

PUBLISHED_ENV_ARGS = {
    "env_name": "Stack_D1", "env_version": "1.4.1", "type": 1,
    "env_kwargs": {
        "has_renderer": False, "has_offscreen_renderer": True, "ignore_done": True, "use_object_obs": True,
        "use_camera_obs": True, "control_freq": 20, "camera_depths": True,
        "camera_names": ["birdview", "agentview", "sideview", "robot0_eye_in_hand"], "camera_heights": 84,
        "camera_widths": 84, "reward_shaping": False, "robots": ["Panda"],
        "controller_configs": {
            "type": "OSC_POSE", "input_max": 1, "input_min": -1, "output_max": [0.05, 0.05, 0.05, 0.5, 0.5, 0.5],
            "output_min": [-0.05, -0.05, -0.05, -0.5, -0.5, -0.5], "kp": 150, "damping": 1, "impedance_mode": "fixed",
            "kp_limits": [0, 300], "damping_limits": [0, 10], "position_limits": None, "orientation_limits": None,
            "uncouple_pos_ori": True, "control_delta": True, "interpolation": None, "ramp_ratio": 0.2,
        },
    },
}


def published_demo(k: int, T: int, n_points: int = 1024, rng=None) -> dict[str, np.ndarray]:
    """Arrays of one demo: the gripper pointing down (its z axis along world -z) at a yaw that turns over the demo,
    moving above a table at z = 0.8 m; absolute actions = the next frame's pose (the controller's goal); a cloud of
    points on the table and a block, rgb in [0, 1]."""
    from sdp.geometry.rotations import matrix_to_axis_angle, matrix_to_quat

    rng = np.random.default_rng(k) if rng is None else rng
    t = np.arange(T, dtype=np.float64)
    pos = np.stack([-0.1 + 0.01 * t, 0.02 * k + 0.005 * t, 1.0 - 0.01 * t], -1)
    yaw = 0.3 * k + 0.02 * t
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.zeros((T, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    R = Rz @ np.diag([1.0, -1.0, -1.0])  # fingers down
    quat = matrix_to_quat(R)  # (x, y, z, w), robosuite's order
    nxt = np.r_[np.arange(1, T), T - 1]
    grip = np.where(t < T / 2, -1.0, 1.0)
    actions = np.concatenate([pos[nxt], matrix_to_axis_angle(R[nxt]), grip[:, None]], -1)
    opening = np.where(t < T / 2, 0.04, 0.02)
    xyz = np.concatenate([rng.uniform([-0.3, -0.3, 0.8], [0.3, 0.3, 0.8], (T, n_points - 200, 3)),
                          rng.uniform([0.0, 0.0, 0.8], [0.05, 0.05, 0.85], (T, 200, 3))], 1)
    rgb = np.concatenate([np.full((T, n_points - 200, 3), [0.6, 0.5, 0.4]), np.tile([0.9, 0.1, 0.1], (T, 200, 1))], 1)
    return {
        "actions": actions, "states": rng.normal(size=(T, 45)), "rewards": (t == T - 1).astype(np.float64),
        "dones": (t == T - 1).astype(np.int64),
        "obs/point_cloud": np.concatenate([xyz, rgb + rng.uniform(-0.05, 0.05, rgb.shape)], -1),
        "obs/robot0_eef_pos": pos, "obs/robot0_eef_quat": quat,
        "obs/robot0_gripper_qpos": np.stack([opening / 2, -opening / 2], -1),
        "obs/robot0_gripper_qvel": np.zeros((T, 2)), "obs/robot0_eef_vel_lin": np.zeros((T, 3)),
        "obs/robot0_eef_vel_ang": np.zeros((T, 3)), "obs/robot0_joint_pos": rng.normal(size=(T, 7)),
        "obs/robot0_joint_pos_cos": np.ones((T, 7)), "obs/robot0_joint_pos_sin": np.zeros((T, 7)),
        "obs/robot0_joint_vel": np.zeros((T, 7)), "obs/object": rng.normal(size=(T, 14)),
        "obs/agentview_image": rng.integers(0, 256, (T, 84, 84, 3), dtype=np.uint8),
        "obs/robot0_eye_in_hand_image": rng.integers(0, 256, (T, 84, 84, 3), dtype=np.uint8),
        "obs/voxels": np.zeros((T, 4, 64, 64, 64), dtype=np.uint8),
    }


def to_delta_actions(actions: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Robomimic's delta actions for the same motion: position and rotation steps over the controller's output limits
    (0.05 m, 0.5 rad), clipped to [-1, 1]."""
    d = np.zeros_like(actions)
    d[:, :3] = np.clip((actions[:, :3] - pos) / 0.05, -1, 1)
    d[:, 3:6] = np.clip(0.04 / 0.5, -1, 1)  # the small yaw step of published_demo, about world z
    d[:, 6] = actions[:, 6]
    return d


def write_published_file(path, lengths=(12, 9, 15), n_points: int = 1024, delta: bool = False, rgb_255: bool = False,
                         xyz_only: bool = False):
    """A file in the published layout; ``delta``: before EquiDiff's conversion (robomimic's delta actions),
    ``rgb_255``: colours in 0-255, ``xyz_only``: point clouds of xyz alone."""
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        for k, T in enumerate(lengths):
            g = data.create_group(f"demo_{k}")
            arrays = published_demo(k, T, n_points)
            if delta:
                arrays["actions"] = to_delta_actions(arrays["actions"], arrays["obs/robot0_eef_pos"])
            pc = arrays["obs/point_cloud"]
            if rgb_255:
                pc[..., 3:] = np.round(np.clip(pc[..., 3:], 0, 1) * 255)
            if xyz_only:
                arrays["obs/point_cloud"] = pc[..., :3]
            for key, arr in arrays.items():
                if key.startswith("obs/"):
                    g.create_dataset(key, data=arr, compression="gzip")
                else:
                    g.create_dataset(key, data=arr)
            g.attrs["num_samples"] = np.int64(T)
            g.attrs["model_file"] = f"<mujoco model='demo_{k}'><worldbody/></mujoco>"
        data.attrs["total"] = np.int64(sum(lengths))
        data.attrs["env_args"] = json.dumps(PUBLISHED_ENV_ARGS, indent=4)
        names = [f"demo_{k}".encode() for k in range(len(lengths))]
        f.create_dataset("mask/train", data=np.array(names[:-1], dtype="S8"))
        f.create_dataset("mask/valid", data=np.array(names[-1:], dtype="S8"))
    return path
