"""Training: one loop for every policy (:func:`train`), its config, EMA, schedule, augmentation and checkpoints.

The public entry point is :mod:`sdp.training` (``from sdp.training import TrainConfig, train``).
"""

from .config import TrainConfig
from .loop import TrainResult, train

__all__ = ["TrainConfig", "TrainResult", "train"]
