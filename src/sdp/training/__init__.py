"""Training: one loop for every policy (:func:`train`), its config, EMA, schedule, augmentation and checkpoints.

``from sdp.training import TrainConfig, train``. The names load on first use, so that reading the config
(``sdp train --help``) does not import torch.
"""

from __future__ import annotations

import importlib

_LAZY = {"TrainConfig": "sdp.training.config", "TrainResult": "sdp.training.loop", "train": "sdp.training.loop"}

__all__ = list(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sdp.training' has no attribute {name!r}")
