"""The configuration of DP3 (:class:`DP3Config`), apart from its model (:mod:`sdp.policies.dp3`): LeRobot's split of
``configuration`` and ``modeling``."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from .configuration_diffpo import DiffPoConfig
from .diffusion_config import CPU_SMALL_SHARED

__all__ = ["DP3Config"]


@dataclasses.dataclass
class DP3Config(DiffPoConfig):
    """Configuration of :class:`DP3Policy`: :class:`~sdp.policies.diffpo.DiffPoConfig` with DP3's defaults, and

    Attributes:
        canonical: work in the current gripper frame (DP3-canonical, SE(3) invariant) instead of the world frame.
    """

    use_rgb: bool = False
    encoder_channels: tuple[int, ...] = (64, 128, 256)
    encoder_out_channels: int = 64
    encoder_layer_norm: bool = True
    state_mlp: tuple[int, ...] = (64, 64)
    unet_dims: tuple[int, ...] = (512, 1024, 2048)
    prediction_type: str = "sample"
    num_inference_steps: int = 10
    sampler: str = "ddim"
    canonical: bool = False

    PRESETS: ClassVar[dict] = {
        "paper": {},
        "cpu-small": {**CPU_SMALL_SHARED, "encoder_channels": (32, 64, 128), "state_mlp": (32, 32)},
    }
