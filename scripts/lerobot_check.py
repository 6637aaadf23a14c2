"""One-off checks, by hand, of ``sdp convert`` against LeRobot's own ``LeRobotDataset`` (docs/lerobot.md has their
output). Not tests: ``lerobot`` cannot be installed beside this project's torch.

Run in a scratch environment with ``lerobot`` installed with ``--no-deps`` beside ``datasets``, ``pandas`` and
``pyarrow``, and this project's torch and ``src`` on the path::

    python scripts/lerobot_check.py read FOLDER SOURCE.hdf5   # LeRobot reads a folder that sdp convert wrote
    python scripts/lerobot_check.py write FOLDER              # LeRobot writes a small dataset for sdp convert to read

``torchvision``, ``av``, ``torchcodec`` and ``cv2`` are stubbed (no torchvision works with this torch); LeRobot
imports them at the top of its dataset modules, and a dataset without videos or images never calls them.
"""

import importlib.abc
import importlib.machinery
import sys
from unittest import mock

STUBBED = ("torchvision", "av", "torchcodec", "cv2", "imageio_ffmpeg")


class _Stubs(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports of the stubbed packages give mocks."""

    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in STUBBED:
            return importlib.machinery.ModuleSpec(name, self, is_package=True)
        return None

    def create_module(self, spec):
        module = mock.MagicMock(name=spec.name)
        module.__path__, module.__spec__ = [], spec
        return module

    def exec_module(self, module):
        pass


def read(folder: str, source: str) -> None:
    """Open ``folder`` with LeRobot and compare its values with the hdf5 ``source`` it was converted from."""
    import h5py
    import numpy as np
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/sdp", root=folder)
    print("episodes", ds.num_episodes, "frames", ds.num_frames, "fps", ds.fps)
    print("features", {k: v["shape"] for k, v in ds.features.items()})
    item = ds[7]
    print({k: (tuple(v.shape), str(v.dtype)) if hasattr(v, "shape") else v for k, v in item.items()})
    print("stats keys", {k: sorted(v) for k, v in ds.meta.stats.items()})
    print("stats pc mean shape", np.asarray(ds.meta.stats["observation.point_cloud"]["mean"]).shape)
    print("tasks", ds.meta.tasks)
    window = {"action": [i / ds.fps for i in range(16)], "observation.point_cloud": [-1 / ds.fps, 0.0],
              "observation.state": [-1 / ds.fps, 0.0]}  # two observations and sixteen actions, as SDP asks
    chunk = LeRobotDataset("local/sdp", root=folder, delta_timestamps=window)[3]
    print("chunked", tuple(chunk["action"].shape), tuple(chunk["observation.point_cloud"].shape),
          chunk["action_is_pad"].tolist()[:4])
    e = ds.meta.episodes[1]
    rows = range(e["dataset_from_index"], e["dataset_to_index"])
    with h5py.File(source, "r") as f:
        actions, cloud = f["data/demo_1/actions"][()], f["data/demo_1/obs/point_cloud"][()]
    print("actions equal to hdf5 (float32):", np.abs(np.stack([ds[i]["action"].numpy() for i in rows]) - actions).max())
    pc = np.stack([ds[i]["observation.point_cloud"].numpy() for i in rows])
    print("point clouds equal:", np.array_equal(pc, cloud))


def write(folder: str) -> None:
    """Write two short random episodes with LeRobot's ``LeRobotDataset.create`` / ``add_frame`` / ``save_episode``,
    with the features ``sdp convert`` reads, and save the second episode's actions beside it
    (``FOLDER_actions.npy``)."""
    import numpy as np
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from sdp.data.lerobot import action_names, state_names

    features = {"observation.point_cloud": {"dtype": "float32", "shape": (32, 6), "names": None},
                "observation.state": {"dtype": "float32", "shape": (9,), "names": state_names(1)},
                "action": {"dtype": "float32", "shape": (7,), "names": action_names(1)}}
    ds = LeRobotDataset.create("local/made", fps=20, root=folder, features=features, use_videos=False)
    rng = np.random.default_rng(0)
    for ep in range(2):
        for _ in range(10 + ep):
            pos = rng.normal(size=3) * 0.1
            q = rng.normal(size=4)
            ds.add_frame({"observation.point_cloud": rng.random((32, 6)).astype(np.float32),
                          "observation.state": np.concatenate([pos, q / np.linalg.norm(q), [0.02, -0.02]]
                                                              ).astype(np.float32),
                          "action": np.concatenate([pos + 0.005, [3.0, 0.1, 0.0], [1.0]]).astype(np.float32),
                          "task": "lift the cube"})
        ds.save_episode()
    ds.finalize()
    np.save(f"{folder}_actions.npy", np.stack([ds[i]["action"].numpy() for i in range(10, 21)]))
    print("written", ds.num_episodes, "episodes", ds.num_frames, "frames")


if __name__ == "__main__":
    sys.meta_path.insert(0, _Stubs())
    {"read": read, "write": write}[sys.argv[1]](*sys.argv[2:])
