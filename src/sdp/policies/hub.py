"""Saved policies on the Hugging Face Hub: a repo id wherever a saved policy folder is taken, and uploads.

A policy folder (``config.json``, ``model.safetensors``; :meth:`sdp.policies.base.BasePolicy.save_pretrained`) is also
the Hub layout: a model repository holding those files (and a ``README.md`` model card,
:mod:`sdp.workflows.model_card`) loads with ``load_policy("owner/name")`` or ``Class.from_pretrained("owner/name")``.
Downloads go through ``huggingface_hub``'s cache (``HF_HUB_CACHE``, or ``cache_dir``); with ``HF_HUB_OFFLINE=1`` (or
``local_files_only=True``) only the cache is read, so nothing here needs a network once a repository is cached.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

__all__ = ["POLICY_FILES", "is_repo_id", "resolve_pretrained", "push_folder"]

POLICY_FILES = ("config.json", "model.safetensors")
_REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")  # owner/name, as the Hub spells repository ids
_OFF = ("", "0", "false", "no", "off")


def is_repo_id(name: str | os.PathLike) -> bool:
    """Whether ``name`` reads as a Hub repository id (``owner/name``) rather than a local path: it is not an existing
    path, has exactly one slash, and neither starts with ``.``, ``/`` or ``~``."""
    s = os.fspath(name)
    return not Path(s).exists() and bool(_REPO_ID.match(s)) and not s.startswith((".", "~"))


def _offline() -> bool:
    return os.environ.get("HF_HUB_OFFLINE", "").strip().lower() not in _OFF


def resolve_pretrained(name_or_path: str | os.PathLike, *, revision: str | None = None,
                       cache_dir: str | os.PathLike | None = None, local_files_only: bool | None = None) -> Path:
    """The local folder of a saved policy: ``name_or_path`` itself when it is a folder, else the snapshot of the Hub
    repository ``owner/name`` (downloaded into the cache unless it is there; only the cache with
    ``local_files_only``, which defaults to ``HF_HUB_OFFLINE``)."""
    if not is_repo_id(name_or_path):
        return Path(name_or_path)
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import LocalEntryNotFoundError, RepositoryNotFoundError

    offline = _offline() if local_files_only is None else local_files_only
    cache_dir = cache_dir or os.environ.get("HF_HUB_CACHE") or None  # read now, not when huggingface_hub was imported
    try:
        folder = snapshot_download(str(name_or_path), revision=revision, cache_dir=cache_dir,
                                   local_files_only=offline, allow_patterns=[*POLICY_FILES, "README.md"])
    except LocalEntryNotFoundError as e:
        where = cache_dir or "the Hugging Face cache"
        raise FileNotFoundError(f"{name_or_path}: not a local folder, and no snapshot of the Hub repository "
                                f"{name_or_path!r}{f' at {revision!r}' if revision else ''} in {where}"
                                + (" (offline: HF_HUB_OFFLINE is set)" if offline else "")) from e
    except RepositoryNotFoundError as e:
        raise FileNotFoundError(f"{name_or_path}: not a local folder, and the Hub has no repository "
                                f"{name_or_path!r} that this token can read") from e
    return Path(folder)


def push_folder(folder: str | os.PathLike, repo_id: str, *, private: bool = False, token: str | None = None,
                commit_message: str | None = None) -> str:
    """Upload a saved policy folder (with its model card, if any) to the Hub model repository ``repo_id``, made if
    missing; returns the commit's URL. Needs a network and a token with write access (``HF_TOKEN`` or
    ``huggingface-cli login``)."""
    from huggingface_hub import HfApi

    folder = Path(folder)
    missing = [f for f in POLICY_FILES if not (folder / f).is_file()]
    if missing:
        raise FileNotFoundError(f"{folder}: not a saved policy folder (missing {missing})")
    if not _REPO_ID.match(repo_id):
        raise ValueError(f"repo id {repo_id!r}: expected owner/name")
    api = HfApi(token=token)
    api.create_repo(repo_id, repo_type="model", private=private, exist_ok=True)
    info = api.upload_folder(repo_id=repo_id, folder_path=str(folder), repo_type="model",
                             commit_message=commit_message or f"Upload {folder.name} (spherical-diffusion-policy)")
    return str(getattr(info, "commit_url", info))
