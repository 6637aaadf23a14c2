"""Train any registered policy on robomimic-style hdf5 demonstrations: ``train(TrainConfig(data=..., out=...))``.

Single process, or data-parallel under ``accelerate launch`` / ``torchrun`` with the same code. See
:mod:`sdp.training.loop` for the loop and the run-folder layout, :class:`TrainConfig` for every setting, and
docs/training.md for the workflow.
"""

from sdp.training.config import TrainConfig
from sdp.training.loop import TrainResult, train

__all__ = ["TrainConfig", "TrainResult", "train"]
