"""Start a subprocess, wait (polling) until a condition holds, SIGKILL it: robust on a loaded machine."""

import os
import signal
import subprocess
import time


def run_until_then_kill(cmd, ready, env=None, timeout=120.0, poll=0.02):
    """Run ``cmd``; once ``ready()`` is true, SIGKILL it. Fails if it exits first or ``timeout`` seconds pass."""
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + timeout
    try:
        while not ready():
            if proc.poll() is not None:
                raise AssertionError(f"the process ended (code {proc.returncode}) before it was killed:\n"
                                     + proc.stderr.read().decode()[-3000:])
            if time.monotonic() > deadline:
                raise AssertionError(f"condition not reached within {timeout} s")
            time.sleep(poll)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL, proc.returncode


def once_then_after(condition, delay):
    """A ``ready()`` that turns true ``delay`` seconds after ``condition()`` was first seen true (a random moment of a
    run that has made progress)."""
    seen = {}

    def ready():
        if "t" not in seen and condition():
            seen["t"] = time.monotonic()
        return "t" in seen and time.monotonic() > seen["t"] + delay

    return ready
