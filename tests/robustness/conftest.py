"""Fixtures of the robustness tests: the hand-made demo files and the tiny policy of tests/training, a demo file."""

import pathlib
import sys

import pytest

HERE = pathlib.Path(__file__).resolve().parent
# _demo_files, _tiny_policy, _run_cli; policy_fixtures
for helpers in (HERE.parent / "training", HERE.parent / "policies"):
    if str(helpers) not in sys.path:
        sys.path.insert(0, str(helpers))

from sdp.policies import POLICIES  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def tiny_policy_registered():
    """Register the test policy of tests/training as ``"tiny"`` (session-wide: module fixtures train with it)."""
    had = POLICIES.get("tiny")
    POLICIES["tiny"] = "_tiny_policy:TinyPolicy"
    yield
    if had is None:
        POLICIES.pop("tiny", None)
    else:
        POLICIES["tiny"] = had


@pytest.fixture(scope="session")
def collected_lift(tmp_path_factory):
    """Three expert demos of ``lift`` at tilt level 15 (seeds 0, 1, 2; 64 points), collected with the simulator."""
    from sdp.rollouts.collect import collect_demos

    path = tmp_path_factory.mktemp("collected") / "lift.hdf5"
    collect_demos("lift", 3, 15.0, path, seed=0, n_points=64, progress=False)
    return path
