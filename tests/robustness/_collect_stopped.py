"""Run the ``sdp`` CLI (``collect``) and stop dead at a chosen point, so that a test can SIGKILL the collection there.

Environment:
    STOP_AT:      ``episode`` (control step 10 of attempt STOP_EPISODE) or ``write`` (inside the writer, while demo
                  STOP_EPISODE is being written: its group and observations created, ``actions`` not yet).
    STOP_EPISODE: 0-based attempt / demo index.
    STOP_MARKER:  file created once stopped; the process then sleeps until it is killed.
"""

import os
import pathlib
import sys
import time

import h5py

import sdp  # noqa: F401  - MUJOCO_GL before MuJoCo loads
from sdp.cli import main
from sdp.envs.env import TiltedTableEnv

AT, EPISODE = os.environ["STOP_AT"], int(os.environ["STOP_EPISODE"])
count = {"resets": -1, "steps": 0}


def _stop() -> None:
    pathlib.Path(os.environ["STOP_MARKER"]).write_text(f"{AT} {EPISODE}\n")
    time.sleep(600)  # the test kills the process here
    os._exit(3)


_reset, _step, _create = TiltedTableEnv.reset, TiltedTableEnv.step, h5py.Group.create_dataset


def reset(self, *args, **kwargs):
    count["resets"] += 1
    count["steps"] = 0
    return _reset(self, *args, **kwargs)


def step(self, action):
    count["steps"] += 1
    if AT == "episode" and count["resets"] == EPISODE and count["steps"] == 10:
        _stop()
    return _step(self, action)


def create_dataset(self, name, *args, **kwargs):
    if AT == "write" and name == "actions" and self.name == f"/data/demo_{EPISODE}":
        _stop()
    return _create(self, name, *args, **kwargs)


TiltedTableEnv.reset, TiltedTableEnv.step, h5py.Group.create_dataset = reset, step, create_dataset

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
