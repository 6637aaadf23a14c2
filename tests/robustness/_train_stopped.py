"""Run the ``sdp`` CLI (tiny test policy registered) and, optionally, stop dead inside the checkpoint writer, so that a
test can SIGKILL the process at exactly that point.

Environment:
    STOP_STEP:   the checkpoint (its step) to stop in; unset: never stop.
    STOP_STAGE:  ``mid-write`` (half of the bytes written to the temporary file, flushed to disk),
                 ``before-rename`` (temporary file complete, ``last.pt`` not replaced yet),
                 ``before-sidecar`` (``last.pt`` replaced, ``last.json`` not yet).
    STOP_MARKER: file created once stopped; the process then sleeps until it is killed.
"""

import io
import os
import pathlib
import sys
import time

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "training"))  # _tiny_policy

from sdp.cli import main  # noqa: E402
from sdp.policies import POLICIES  # noqa: E402

POLICIES["tiny"] = "_tiny_policy:TinyPolicy"
torch.set_num_threads(1)

STEP = int(os.environ.get("STOP_STEP", "-1"))
STAGE = os.environ.get("STOP_STAGE", "")
writing = {"step": None}


def _stop() -> None:
    pathlib.Path(os.environ["STOP_MARKER"]).write_text(f"{STAGE} at step {STEP}\n")
    time.sleep(600)  # the test kills the process here
    os._exit(3)


_save, _replace = torch.save, os.replace


def _slow_save(obj, f, *args, **kwargs):
    if isinstance(obj, dict) and "step" in obj and "optimizer" in obj:  # a training checkpoint
        writing["step"] = obj["step"]
        if STAGE == "mid-write" and obj["step"] == STEP:
            buf = io.BytesIO()
            _save(obj, buf, *args, **kwargs)
            data = buf.getvalue()
            f.write(data[: len(data) // 2])
            f.flush()
            os.fsync(f.fileno())
            _stop()
    return _save(obj, f, *args, **kwargs)


def _stopping_replace(src, dst, *args, **kwargs):
    name = pathlib.Path(dst).name
    if writing["step"] == STEP and ((STAGE == "before-rename" and name == "last.pt")
                                    or (STAGE == "before-sidecar" and name == "last.json")):
        _stop()
    return _replace(src, dst, *args, **kwargs)


torch.save = _slow_save
os.replace = _stopping_replace

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
