"""The configuration of DiffPo-C (:class:`DiffPoConfig`), apart from its model (:mod:`sdp.policies.diffpo`):
LeRobot's split of ``configuration`` and ``modeling``."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from .diffusion_config import CPU_SMALL_SAMPLING, CPU_SMALL_SHARED, DiffusionConfig

__all__ = ["DiffPoConfig"]


@dataclasses.dataclass
class DiffPoConfig(DiffusionConfig):
    """Configuration of :class:`DiffusionPolicyC` (plus the shared fields of
    :class:`~sdp.policies.diffusion_config.DiffusionConfig`, whose defaults are Diffusion Policy's published sampling:
    DDPM over 100 steps, ``epsilon`` prediction). ``unet_dims``: the U-net widths per level (Diffusion Policy: 256,
    512, 1024; its image configs and DP3: 512, 1024, 2048). ``clip_sample`` clips the clean-sample estimate to
    ``[-1, 1]`` per coordinate (published; see :func:`clip_prediction`).

    Attributes:
        use_rgb: feed colour to the PointNet (xyz + rgb, 6 inputs per point) or xyz only.
        encoder_channels: widths of the PointNet's per-point MLP.
        encoder_out_channels: scene feature per observation step (128, the paper's encoded scene dimension).
        encoder_layer_norm: LayerNorm in the PointNet (per point and after the projection).
        state_mlp: widths of an MLP on the normalised robot state of all steps; ``()`` concatenates it unchanged
            (Diffusion Policy), ``(64, 64)`` is DP3's.
        kernel_size, n_groups: temporal kernel and GroupNorm groups of the U-net.
        time_channels: diffusion-step embedding size.
        film_scale: FiLM with scale and bias (else bias only).
        jit_inference: run each denoising step of ``predict_action`` through a frozen TorchScript trace
            (:mod:`sdp.policies._traced`), as SDP does; ``False``: plain eager steps.
    """

    use_rgb: bool = True
    encoder_channels: tuple[int, ...] = (64, 128, 256)
    encoder_out_channels: int = 128
    encoder_layer_norm: bool = False
    state_mlp: tuple[int, ...] = ()
    kernel_size: int = 5
    n_groups: int = 8
    time_channels: int = 128
    film_scale: bool = True
    jit_inference: bool = True

    PRESETS: ClassVar[dict] = {
        "paper": {},
        "cpu-small": {**CPU_SMALL_SHARED, **CPU_SMALL_SAMPLING, "encoder_channels": (32, 64, 128),
                      "encoder_out_channels": 64},
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.encoder_channels or min(self.encoder_channels) < 1 or self.encoder_out_channels < 1:
            raise ValueError(f"encoder widths must be >= 1, got {self.encoder_channels} -> {self.encoder_out_channels}")
        if any(w < 1 for w in self.state_mlp):
            raise ValueError(f"state_mlp widths must be >= 1, got {self.state_mlp}")
        if not self.unet_dims or any(d % self.n_groups for d in self.unet_dims):
            raise ValueError(f"unet_dims {self.unet_dims} must be non-empty and divisible by n_groups={self.n_groups}")
        if self.time_channels < 2 or self.time_channels % 2:
            raise ValueError(f"time_channels must be even and >= 2, got {self.time_channels}")
