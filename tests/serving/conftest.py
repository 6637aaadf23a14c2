"""Fixtures of the serving tests: a run folder holding the small fitted SDP, and ``sdp serve`` on it in a
subprocess."""

import subprocess
import sys
import time

import pytest
from serve_fixtures import save_run, stop


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return save_run(tmp_path_factory.mktemp("run"))


@pytest.fixture(scope="module")
def served(run_dir):
    """``sdp serve --port 0`` in a subprocess; yields its port. Stops after a bounded number of requests or here."""
    proc = subprocess.Popen([sys.executable, "-m", "sdp", "serve", "--run", str(run_dir), "--port", "0",
                             "--max-requests", "500", "--threads", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    line = ""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith("serving") or not line:
            break
    assert line.startswith("serving"), f"sdp serve did not start: {line!r}"
    port = int(line.strip().rsplit(":", 1)[1])
    yield port
    stop(proc)
