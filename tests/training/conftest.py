import pytest

from sdp.policies import POLICIES


@pytest.fixture(autouse=True)
def tiny_policy_registered(monkeypatch):
    """Register the test policy as ``"tiny"`` (module ``_tiny_policy`` beside this file)."""
    monkeypatch.setitem(POLICIES, "tiny", "_tiny_policy:TinyPolicy")
    yield
