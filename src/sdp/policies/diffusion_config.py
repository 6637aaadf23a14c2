"""The configuration every diffusion policy shares: training schedule, sampler, clipping and the U-net's depth.

:class:`DiffusionConfig` holds these fields and checks them once; each policy's config subclasses it, keeps only its
own fields and checks, and redeclares a shared field where its default differs (SDP samples with DDIM in 8 steps,
DP3 with DDIM in 10, Diffusion Policy and EquiBot with DDPM over all 100 training steps).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from sdp.encoders import PRESET_N_POINTS

from .config import PolicyConfig
from .diffusion import FLOW_SAMPLERS, PREDICTION_TYPES, SAMPLERS

__all__ = ["DiffusionConfig", "CPU_SMALL_SHARED", "CPU_SMALL_SAMPLING"]

CPU_SMALL_SHARED: dict[str, Any] = dict(n_points=PRESET_N_POINTS["cpu-small"], unet_dims=(32, 64, 128),
                                         time_channels=32)
"""Settings every diffusion policy's ``cpu-small`` preset shares: the point count of the encoders' ``cpu-small`` preset
and a small U-net (every policy here has ``time_channels``, its diffusion-step embedding size)."""

CPU_SMALL_SAMPLING: dict[str, Any] = dict(sampler="ddim", num_inference_steps=8)
"""The ``cpu-small`` sampling of the policies published with DDPM over all training steps: DDIM in 8 steps, as SDP."""


@dataclasses.dataclass
class DiffusionConfig(PolicyConfig):
    """Fields every diffusion policy has (plus the shared fields of :class:`PolicyConfig`).

    The defaults are Diffusion Policy's published sampling (DDPM over all 100 training steps of the cosine schedule,
    noise prediction); a policy's config redeclares a field to change its default.

    Attributes:
        num_train_timesteps: diffusion steps ``T`` of training (timesteps ``0 .. T-1``).
        beta_schedule: ``diffusers`` noise schedule of training (``squaredcos_cap_v2``: the cosine schedule).
        prediction_type: what the denoiser regresses, one of :data:`~sdp.policies.diffusion.PREDICTION_TYPES`:
            ``epsilon`` (the noise), ``sample`` (the clean action chunk), ``v_prediction``
            (``v = sqrt(abar) eps - sqrt(1 - abar) x0``) or ``flow`` (rectified flow's velocity, with ``sampler``
            ``euler``; :mod:`sdp.policies.diffusion`).
        num_inference_steps: denoising steps at inference, ``1 .. num_train_timesteps``; the timesteps they visit are
            :meth:`NoiseScheduler.timesteps <sdp.policies.diffusion.NoiseScheduler.timesteps>`.
        sampler: ``ddim`` (eta 0: deterministic given the initial noise), ``ddpm`` (fresh noise at every step) or,
            for ``flow``, ``euler`` (deterministic).
        clip_sample: clip the clean-sample estimate of every denoising step
            (:meth:`NoiseScheduler.clip_prediction <sdp.policies.diffusion.NoiseScheduler.clip_prediction>`); how
            (per coordinate or by vector norm) is the policy's choice. Why clip: :mod:`sdp.policies.diffusion`.
        unet_dims: widths per level of the temporal U-net denoiser. Every level after the first halves the time axis,
            so ``horizon`` must be divisible by ``2**(len(unet_dims) - 1)``.
    """

    num_train_timesteps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "epsilon"
    num_inference_steps: int = 100
    sampler: str = "ddpm"
    clip_sample: bool = True
    unet_dims: tuple[int, ...] = (256, 512, 1024)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.horizon % 2 ** (len(self.unet_dims) - 1):
            raise ValueError(f"horizon={self.horizon} must be divisible by 2**(len(unet_dims)-1)")
        if self.prediction_type not in PREDICTION_TYPES:
            raise ValueError(f"prediction_type must be one of {PREDICTION_TYPES}, got {self.prediction_type!r}")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {SAMPLERS}, got {self.sampler!r}")
        if (self.prediction_type == "flow") != (self.sampler in FLOW_SAMPLERS):
            raise ValueError(f"sampler {self.sampler!r} does not sample prediction_type {self.prediction_type!r}: "
                             f"'flow' takes {FLOW_SAMPLERS}, the diffusion targets 'ddim' or 'ddpm'")
        if not 1 <= self.num_inference_steps <= self.num_train_timesteps:
            raise ValueError(
                f"num_inference_steps must be in [1, {self.num_train_timesteps}], got {self.num_inference_steps}"
            )
