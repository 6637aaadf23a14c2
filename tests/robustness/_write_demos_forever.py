"""Append hand-made demos to an hdf5 file (sdp.data.demos.DemoWriter) until killed; after each, write the count to
``PROGRESS`` (argv[2]). Every demo ``k`` holds values that encode ``k``, so a reader can check each one."""

import pathlib
import sys

import numpy as np

from sdp.data.demos import DemoWriter

path, progress = sys.argv[1], pathlib.Path(sys.argv[2])
writer = DemoWriter(path, {"task": "handmade", "tilt_deg": 0.0})
k = 0
while True:
    T = 20 + k % 7
    t = np.arange(T, dtype=np.float64)
    pc = np.full((T, 256, 6), 0.5, dtype=np.float32)
    pc[:, :, 0], pc[:, :, 1] = k, np.linspace(0.0, 0.3, 256)  # x encodes the demo, y the point
    obs = {"point_cloud": pc, "robot0_eef_pos": np.stack([t, t * 0 + k, t * 0], -1),
           "robot0_eef_quat": np.tile([1.0, 0.0, 0.0, 0.0], (T, 1)),
           "robot0_gripper_qpos": np.tile([0.04, -0.04], (T, 1))}
    actions = np.concatenate([obs["robot0_eef_pos"], np.tile([np.pi, 0.0, 0.0], (T, 1)), np.ones((T, 1))], -1)
    writer.add(obs, actions, attrs={"k": k})
    k += 1
    progress.write_text(str(k))
