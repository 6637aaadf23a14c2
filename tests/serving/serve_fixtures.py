"""Shared by the serving tests: the small fitted SDP they serve (saved as a run folder) and stopping a served
subprocess (conftest.py's fixtures ``run_dir`` and ``served`` use them)."""

import pathlib
import subprocess
import sys

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "policies"))
from policy_fixtures import SMALL_SDP, make_batch  # noqa: E402

from sdp.policies.sdp import SDPConfig, SphericalDiffusionPolicy  # noqa: E402


def small_sdp() -> SphericalDiffusionPolicy:
    """The ``SMALL_SDP`` policy, seeded, its normaliser fitted on a random batch, in eval mode."""
    torch.manual_seed(0)
    policy = SphericalDiffusionPolicy(SDPConfig(**SMALL_SDP))
    policy.fit_normalizer({k: v.float() for k, v in make_batch(b=8).items()})
    return policy.eval()


def save_run(run: pathlib.Path) -> pathlib.Path:
    """``run/policy`` holds :func:`small_sdp`; returns ``run``."""
    small_sdp().save_pretrained(run / "policy")
    return run


def stop(proc: subprocess.Popen) -> None:
    """Terminate a served subprocess, killing it if it does not exit within 20 s."""
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
