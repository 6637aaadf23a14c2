"""How many points of the policy's cloud land on a single-cube task's cube (rs-lift, rs-lift-alt): a diagnostic.

    python scripts/object_points.py DEMOS.hdf5 [DEMOS.hdf5 ...] [--points 256] [--demos 20]

For the first ``--demos`` demos of each file, the cloud of the first step and of the middle step is resampled to
``--points`` by farthest-point sampling (the training loader's ``resample='fps'``) and the points inside the cube's box
(half-size 2.4 cm, its lowest 0.7 cm left out so that a table under it would not count) are counted in the cube's
own frame, read from the demo's simulator state (robosuite Lift: the cube's free joint at ``states[9:16]``, position
then quaternion ``w, x, y, z``). Prints the mean and the minimum per file, and the distinct points of a raw cloud.
"""

from __future__ import annotations

import argparse

import h5py
import numpy as np

from sdp.data.resample import resample_point_clouds
from sdp.geometry.rotations import quat_to_matrix


def cube_points(cloud: np.ndarray, state: np.ndarray) -> int:
    """Points of ``cloud (N, 3+)`` inside the cube whose pose is ``state[9:16]`` (position, quaternion w-first)."""
    R = quat_to_matrix(np.asarray(state[[13, 14, 15, 12]], dtype=np.float64))  # MuJoCo: w first
    q = (cloud[:, :3] - state[9:12]) @ R
    return int(((np.abs(q[:, 0]) < 0.024) & (np.abs(q[:, 1]) < 0.024) & (q[:, 2] > -0.017) & (q[:, 2] < 0.024)).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--points", type=int, default=256)
    ap.add_argument("--demos", type=int, default=20)
    args = ap.parse_args()
    for path in args.files:
        with h5py.File(path, "r") as f:
            first, middle, steps, distinct = [], [], [], []
            for name in list(f["data"])[:args.demos]:
                d = f["data"][name]
                states, clouds = d["states"][:], d["obs/point_cloud"]
                steps.append(len(states))
                distinct.append(len(np.unique(np.round(clouds[0][:, :3], 4), axis=0)))
                for t, out in ((0, first), (len(states) // 2, middle)):
                    out.append(cube_points(resample_point_clouds(clouds[t:t + 1], args.points, "fps")[0], states[t]))
        print(f"{path}: {len(steps)} demos, {np.mean(steps):.0f} steps; distinct points of a raw cloud "
              f"{np.mean(distinct):.0f}; cube points of {args.points}: first step {np.mean(first):.1f} "
              f"(min {min(first)}), middle step {np.mean(middle):.1f} (min {min(middle)})")


if __name__ == "__main__":
    main()
