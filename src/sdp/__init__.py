"""Spherical Diffusion Policy: an SE(3)-equivariant diffusion policy on point clouds.

The packages sit on floors, imports flowing one way: the table of floors is docs/design.md ("Layout"), and
``tests/test_layering.py`` checks it.
"""

from __future__ import annotations

import logging
import os

# PyOpenGL (MuJoCo's EGL binding) logs an INFO line on import when its optional accelerator is not installed.
logging.getLogger("OpenGL.acceleratesupport").setLevel(logging.WARNING)
# MuJoCo picks GLFW when MUJOCO_GL is unset or empty, which fails on a machine without a display; software EGL works.
if not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"

from . import _moved  # noqa: E402  (old module paths keep importing, with a warning)

_moved.install()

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
