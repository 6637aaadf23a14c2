"""The configuration of the EquiBot-style policy (:class:`EquiBotConfig`), apart from its model
(:mod:`sdp.policies.equibot.policy`): LeRobot's split of ``configuration`` and ``modeling``."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from sdp.encoders.vn_pointnet import POOLS

from ..diffusion_config import CPU_SMALL_SAMPLING, CPU_SMALL_SHARED, DiffusionConfig
from ..normalizer import STATISTICS

__all__ = ["EquiBotConfig"]


@dataclasses.dataclass
class EquiBotConfig(DiffusionConfig):
    """Configuration of :class:`EquiBotPolicy` (plus the shared fields of
    :class:`~sdp.policies.diffusion_config.DiffusionConfig`, whose defaults are EquiBot's published sampling: DDPM
    over 100 steps, ``epsilon`` prediction). ``unet_dims``: the VN U-net widths per level (vectors and scalars each).
    ``clip_sample`` clips the clean-sample estimate equivariantly: each 3-vector to norm <= 1 (positions: to the
    largest normalised norm of the data), the gripper to ``[-1, 1]`` (:func:`~sdp.policies.diffpo.clip_prediction`,
    :func:`clip_by_norm`).

    Attributes:
        relative_actions: gripper-relative positions (EquiBot Rel., SE(3) equivariant) or world-frame (EquiBot Abs.).
        encoder_channels: vector channels of the VN-PointNet's edge layer and per-point layers.
        encoder_out_channels: scene vectors per encoded cloud (128, the paper's encoded scene dimension).
        encoder_k: neighbours of the edge layer; encoder_pool: ``max`` or ``mean``.
        n_cloud_steps: how many of the latest observation steps' point clouds are encoded (1 .. n_obs_steps).
        kernel_size: temporal kernel; time_channels: diffusion-step embedding size;
        cond_invariants: invariant scalars drawn from the condition vectors; negative_slope: of the VN leaky ReLUs.
        position_scale: ``max`` or ``rms`` isotropic position scale, as SDP's (:class:`~sdp.policies.sdp.SDPConfig`).
    """

    relative_actions: bool = True
    encoder_channels: tuple[int, ...] = (64, 128, 128)
    encoder_out_channels: int = 128
    encoder_k: int = 16
    encoder_pool: str = "max"
    n_cloud_steps: int = 1
    kernel_size: int = 5
    time_channels: int = 128
    cond_invariants: int = 64
    negative_slope: float = 0.2
    position_scale: str = "max"

    PRESETS: ClassVar[dict] = {
        "paper": {},
        "cpu-small": {**CPU_SMALL_SHARED, **CPU_SMALL_SAMPLING, "encoder_channels": (16, 32, 64),
                      "encoder_out_channels": 32, "encoder_k": 8, "cond_invariants": 32},
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.encoder_channels) < 2 or min(self.encoder_channels) < 1 or self.encoder_out_channels < 1:
            raise ValueError(f"encoder_channels needs >= 2 widths >= 1, got {self.encoder_channels}")
        if self.encoder_pool not in POOLS:
            raise ValueError(f"encoder_pool must be one of {POOLS}, got {self.encoder_pool!r}")
        if self.encoder_k < 1:
            raise ValueError(f"encoder_k must be >= 1, got {self.encoder_k}")
        if not 1 <= self.n_cloud_steps <= self.n_obs_steps:
            raise ValueError(f"n_cloud_steps must be in [1, n_obs_steps={self.n_obs_steps}], got {self.n_cloud_steps}")
        if not self.unet_dims or min(self.unet_dims) < 1:
            raise ValueError(f"unet_dims must be non-empty and positive, got {self.unet_dims}")
        if self.time_channels < 2 or self.time_channels % 2:
            raise ValueError(f"time_channels must be even and >= 2, got {self.time_channels}")
        if self.cond_invariants < 1:
            raise ValueError(f"cond_invariants must be >= 1, got {self.cond_invariants}")
        if not 0.0 <= self.negative_slope < 1.0:
            raise ValueError(f"negative_slope must be in [0, 1), got {self.negative_slope}")
        if self.position_scale not in STATISTICS:
            raise ValueError(f"position_scale must be one of {STATISTICS}, got {self.position_scale!r}")
