"""Hub repository ids for saved policies: resolution through the cache, offline, and uploads (no network: the Hub
client is replaced)."""

import shutil
from pathlib import Path

import pytest
import torch

from sdp.policies import load_policy, make_policy
from sdp.policies.hub import is_repo_id, push_folder, resolve_pretrained
from sdp.policies.sdp import SphericalDiffusionPolicy

SHA = "0123456789abcdef0123456789abcdef01234567"


def _cache_repo(cache, repo_id, folder, sha=SHA):
    """Lay ``folder`` out as huggingface_hub's cache holds a downloaded snapshot of ``repo_id`` at ``main``."""
    root = cache / f"models--{repo_id.replace('/', '--')}"
    shutil.copytree(folder, root / "snapshots" / sha)
    (root / "refs").mkdir(parents=True)
    (root / "refs" / "main").write_text(sha)


@pytest.fixture
def saved(tmp_path, tiny_sdp_kwargs):
    torch.manual_seed(0)
    policy = make_policy("sdp", **tiny_sdp_kwargs)
    return policy, policy.save_pretrained(tmp_path / "saved")


def test_repo_ids_and_paths_are_told_apart(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert is_repo_id("owner/name") and is_repo_id("my-org/sdp_lift.v2")
    assert not is_repo_id("runs/lift/policy") and not is_repo_id("/abs/path") and not is_repo_id("./x/y")
    assert not is_repo_id("~/x") and not is_repo_id("name")
    (tmp_path / "owner" / "name").mkdir(parents=True)
    assert not is_repo_id("owner/name")  # an existing folder is a folder
    assert resolve_pretrained("owner/name").resolve() == (tmp_path / "owner" / "name").resolve()


def test_a_cached_repository_loads_offline(tmp_path, saved, monkeypatch):
    policy, folder = saved
    cache = tmp_path / "hub"
    _cache_repo(cache, "someone/sdp-tiny", folder)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(cache))
    for loaded in (load_policy("someone/sdp-tiny"), SphericalDiffusionPolicy.from_pretrained("someone/sdp-tiny")):
        a, b = policy.state_dict(), loaded.state_dict()
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert resolve_pretrained("someone/sdp-tiny", revision=SHA) == cache / "models--someone--sdp-tiny" / \
        "snapshots" / SHA


def test_a_repository_not_in_the_cache_offline_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "empty"))
    with pytest.raises(FileNotFoundError, match=r"no snapshot of the Hub repository 'nobody/missing'.*offline"):
        load_policy("nobody/missing")


def test_push_makes_the_repository_and_uploads_the_folder(saved, monkeypatch):
    import huggingface_hub

    _, folder = saved
    calls = []

    class FakeApi:
        def __init__(self, token=None):
            calls.append(("init", token))

        def create_repo(self, repo_id, **kw):
            calls.append(("create", repo_id, kw["private"], kw["exist_ok"]))

        def upload_folder(self, repo_id, folder_path, **kw):
            calls.append(("upload", repo_id, sorted(p.name for p in Path(folder_path).iterdir())))
            return type("Info", (), {"commit_url": f"https://huggingface.co/{repo_id}/commit/abc"})()

    monkeypatch.setattr(huggingface_hub, "HfApi", FakeApi)
    url = push_folder(folder, "someone/sdp-tiny", private=True, token="t")
    assert url.endswith("someone/sdp-tiny/commit/abc")
    assert calls == [("init", "t"), ("create", "someone/sdp-tiny", True, True),
                     ("upload", "someone/sdp-tiny", ["config.json", "model.safetensors"])]
    with pytest.raises(ValueError, match="owner/name"):
        push_folder(folder, "no-slash")
    with pytest.raises(FileNotFoundError, match="missing"):
        push_folder(folder.parent, "someone/x")
