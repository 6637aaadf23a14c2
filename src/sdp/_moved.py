"""Old module paths that still import: each name in :data:`MOVED` is an alias of the module that replaced it.

Importing an old path gives the new module itself (the same object, so ``isinstance`` checks and monkeypatching
agree) and a ``DeprecationWarning`` naming the new path. README's changelog lists the moves.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

__all__ = ["MOVED", "install"]

MOVED: dict[str, str] = {
    "sdp.data.rotations": "sdp.geometry.rotations",
    "sdp.data.pointcloud": "sdp.geometry.pointcloud",
    "sdp.policies.rotation": "sdp.geometry.poses",
    "sdp.encoders.vector_neurons": "sdp.so3.vector_neurons",
    "sdp.policies.equibot.vn_unet": "sdp.denoisers.vn_unet",
    "sdp.train": "sdp.training",
    "sdp.evaluate": "sdp.workflows.evaluation",
    "sdp.compare": "sdp.workflows.compare",
    "sdp.bench": "sdp.workflows.speed",
    "sdp.quickstart": "sdp.workflows.quickstart",
    "sdp.diagnose": "sdp.workflows.diagnose",
    "sdp.selfcheck": "sdp.workflows.selfcheck",
    **{f"sdp.envs.{m}": f"sdp.rollouts.{m}" for m in ("runner", "records", "collect", "pool", "recording", "controls")},
    "sdp.serving.protocol": "sdp_client.protocol",
    "sdp.serving.client": "sdp_client.client",
    "sdp._chunking": "sdp_client.chunking",
    "sdp._keys": "sdp_client.keys",
    "sdp.envs.experts": "sdp.experts",
    **{f"sdp.envs.experts.{m}": f"sdp.experts.{m}" for m in ("base", "primitives", "policy")},
}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds the old names only (so it costs nothing for every other import) and loads them as their new module."""

    def __init__(self) -> None:
        self._specs: dict = {}

    def find_spec(self, name, path=None, target=None):
        if name not in MOVED:
            return None
        return importlib.util.spec_from_loader(name, self)

    def create_module(self, spec):
        new = MOVED[spec.name]
        warnings.warn(f"{spec.name} moved to {new}; the old path will be removed", DeprecationWarning, stacklevel=2)
        module = importlib.import_module(new)
        self._specs[new] = module.__spec__
        return module

    def exec_module(self, module) -> None:
        """The new module is already executed; give it back its own spec (the import system set the alias's)."""
        module.__spec__ = self._specs[module.__name__]


def install() -> None:
    """Add the alias finder to ``sys.meta_path`` once, first: it answers only the old names, which no longer exist as
    files, and after the path finder a child of a moved package (``sdp.envs.experts.base``) would load a second copy
    of the new module from the new package's folder (its ``__path__``)."""
    if not any(isinstance(f, _Alias) for f in sys.meta_path):
        sys.meta_path.insert(0, _Alias())
