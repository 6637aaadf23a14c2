"""Policies: one file (or folder) per policy, all behind the :class:`~sdp.policies.base.Policy` interface.

``POLICIES`` maps a name to ``"module:Class"``; classes are imported on first use so that importing this package
stays cheap. ``make_policy(name, preset, **overrides)`` builds one; ``load_policy(dir)`` loads any saved policy.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

__all__ = ["POLICIES", "policy_class", "make_policy", "load_policy"]

POLICIES: dict[str, str] = {
    "sdp": "sdp.policies.sdp:SphericalDiffusionPolicy",
    "diffpo": "sdp.policies.diffpo:DiffusionPolicyC",
    "dp3": "sdp.policies.dp3:DP3Policy",
    "equibot": "sdp.policies.equibot:EquiBotPolicy",
}


def policy_class(name: str):
    """The policy class registered under ``name``."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; known: {sorted(POLICIES)}")
    module, cls = POLICIES[name].split(":")
    return getattr(importlib.import_module(module), cls)


def make_policy(name: str, preset: str | None = None, **overrides: Any):
    """Build policy ``name`` from its config preset (or defaults) with ``overrides`` (strings are parsed by type)."""
    cls = policy_class(name)
    config = cls.config_class.preset(preset) if preset else cls.config_class()
    if overrides:
        config = config.with_overrides(overrides)
    return cls(config)


def load_policy(directory: str | Path, map_location: str = "cpu", revision: str | None = None):
    """Load any policy saved with ``save_pretrained`` (the class is read from ``config.json``): a folder, or a Hub
    repository id ``owner/name`` (:mod:`sdp.policies.hub`; ``revision`` a branch, tag or commit)."""
    from .hub import resolve_pretrained

    folder = resolve_pretrained(directory, revision=revision)
    meta_path = folder / "config.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"{meta_path} not found: not a saved policy folder")
    name = json.loads(meta_path.read_text()).get("policy")
    return policy_class(name).from_pretrained(folder, map_location=map_location)
