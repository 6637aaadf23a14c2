"""Spherical Diffusion Policy: an SE(3)-equivariant diffusion policy on point clouds.

Layers, bottom to top (imports flow one way): :mod:`sdp.so3` -> :mod:`sdp.encoders` / :mod:`sdp.denoisers` ->
:mod:`sdp.policies` -> :mod:`sdp.train` / :mod:`sdp.evaluate` -> :mod:`sdp.cli`. :mod:`sdp.envs` and :mod:`sdp.data`
stand apart from the models.
"""

from __future__ import annotations

import os

# MuJoCo picks GLFW when MUJOCO_GL is unset or empty, which fails on a machine without a display; software EGL works.
if not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"

_LAZY = {
    "SDPConfig": "sdp.policies.sdp",
    "SphericalDiffusionPolicy": "sdp.policies.sdp",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sdp' has no attribute {name!r}")
