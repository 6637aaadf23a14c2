"""The configuration of SDP (:class:`SDPConfig`), apart from its model (:mod:`sdp.policies.sdp`): LeRobot's split of
``configuration`` and ``modeling``. Its presets (``paper``, ``cpu-small``) and training recipes live here too."""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

from sdp.encoders import PRESET_N_POINTS, encoder_preset

from .diffusion import LOSS_WEIGHTINGS
from .diffusion_config import CPU_SMALL_SHARED, DiffusionConfig
from .normalizer import STATISTICS

__all__ = ["SDPConfig", "ENCODER_FIELDS"]


ENCODER_FIELDS = {"lmax": "lmax", "channels": "encoder_channels", "out_channels": "encoder_out_channels",
                   "k": "encoder_k", "n_heads": "encoder_heads", "activation": "encoder_activation",
                   "s2_res": "encoder_s2_res"}
""":class:`~sdp.encoders.SphericalEncoder` argument -> :class:`SDPConfig` field (``lmax`` is the whole network's)."""


def _encoder_fields(name: str) -> dict[str, Any]:
    """The :class:`SDPConfig` fields of encoder preset ``name`` (:data:`sdp.encoders.ENCODER_PRESETS`, the one source
    of the encoder's numbers; its other arguments, such as ``n_rbf``, are no config fields: the encoder's defaults)."""
    preset = encoder_preset(name)
    return {field: preset[arg] for arg, field in ENCODER_FIELDS.items()}


_PAPER_ENCODER = _encoder_fields("paper")


@dataclasses.dataclass
class SDPConfig(DiffusionConfig):
    """Configuration of :class:`SphericalDiffusionPolicy` (plus the shared fields of
    :class:`~sdp.policies.diffusion_config.DiffusionConfig`). The encoder's defaults are the encoder preset ``paper``
    (:data:`sdp.encoders.ENCODER_PRESETS`); sampling defaults to DDIM in 8 steps, ``unet_dims`` (the SDTU's widths
    per level) to the published 200, 400, 800. ``prediction_type``: ``epsilon`` as the paper; ``clip_sample`` clips by
    vector norm (positions to the unit ball of the normalised data, rotation columns to norm 1, gripper to [-1, 1]),
    which is equivariant, and needed: without it the first step (``abar`` about 2.4e-7) amplifies the
    noise-prediction error about 2000-fold.

    Attributes:
        lmax: maximum degree of every spherical feature.
        encoder_channels: widths of the encoder levels (published: 16, 32, 64, 128, 256).
        encoder_out_channels: scene channels per arm produced by the encoder (published: 128).
        encoder_k: neighbours per point in the encoder graphs.
        encoder_heads: attention heads of the encoder.
        encoder_activation: ``s2`` / ``separable`` / ``gate`` inside the encoder.
        encoder_s2_res: S2 grid of the encoder activations.
        n_cloud_steps: how many of the latest observation steps' point clouds are encoded (1 .. n_obs_steps).
        kernel_size: temporal kernel of the SDTU.
        time_channels: diffusion-step embedding size.
        unet_activation: ``s2`` (full grid activation, geometry reaches the gripper output) / ``gate`` (exact) /
            ``separable``.
        unet_s2_res: S2 grid of the SDTU activations.
        relative_actions: gripper-relative (translation-invariant) positions; ``False`` is the paper's absolute
            ablation.
        position_scale: the isotropic position scale (one number, so equivariant): ``max`` (the largest relative
            position norm of the training data: normalised positions in the unit ball) or ``rms`` (the root mean
            square norm: normalised positions as spread as the unit-variance diffusion noise). The clip of
            ``clip_sample`` then bounds positions by the largest normalised norm of the data.
        time_gain: let the diffusion step scale every degree ``l >= 1`` feature in the SDTU's SFiLM (an invariant
            gain per channel and degree; exactly equivariant). Without it only the scene's degree-``l`` part does.
        noise_samples: noise draws (and diffusion steps) per training window in :meth:`compute_loss`: the scene is
            encoded once per window and the SDTU denoises ``noise_samples`` noisy copies of its chunk, which averages
            the diffusion loss's noise at a fraction of the encoder's cost.
        loss_weighting: ``none`` (plain mean squared error) or ``min_snr`` (:meth:`NoiseScheduler.loss`).
        jit_inference: run each denoising step of :meth:`~SphericalDiffusionPolicy.predict_action` through a frozen
            TorchScript trace (:mod:`sdp.policies._traced`; the same operations with less interpreter time per
            operation, which matters most at batch 1 on a CPU: docs/performance.md; traced again after any weight
            change), the encoder and the scene projections through another.
            ``False``: plain eager steps.
        activation_checkpointing: recompute each encoder level and SDTU residual block in the backward pass instead
            of keeping their activations (``torch.utils.checkpoint``): the same loss and gradients, less training
            memory for more compute (docs/performance.md). Training only; sampling is unchanged.
    """

    num_inference_steps: int = 8
    sampler: str = "ddim"
    unet_dims: tuple[int, ...] = (200, 400, 800)
    lmax: int = _PAPER_ENCODER["lmax"]
    encoder_channels: tuple[int, ...] = _PAPER_ENCODER["encoder_channels"]
    encoder_out_channels: int = _PAPER_ENCODER["encoder_out_channels"]
    encoder_k: int = _PAPER_ENCODER["encoder_k"]
    encoder_heads: int = _PAPER_ENCODER["encoder_heads"]
    encoder_activation: str = _PAPER_ENCODER["encoder_activation"]
    encoder_s2_res: tuple[int, int] = _PAPER_ENCODER["encoder_s2_res"]
    n_cloud_steps: int = 1
    kernel_size: int = 5
    time_channels: int = 128
    unet_activation: str = "s2"
    unet_s2_res: tuple[int, int] = (12, 24)
    relative_actions: bool = True
    position_scale: str = "max"
    time_gain: bool = False
    noise_samples: int = 1
    loss_weighting: str = "none"
    jit_inference: bool = True
    activation_checkpointing: bool = False

    # end-to-end equivariance error (float64, DDIM, untrained / briefly trained): cpu-small 1e-7 / 5e-10 with the
    # (10, 20) grids; the exact "gate" activation gives 6e-16.
    # "paper" keeps the published settings (epsilon prediction, the largest norm as position scale); "cpu-small" is
    # the CPU recipe of docs/learning.md: the root-mean-square position scale and v-prediction, which learned lift in
    # a fraction of the steps there, and a 32-step horizon of which 16 actions are executed per chunk, which was at
    # least level with 16 / 8 on every task it was re-run on (docs/learning.md, "The chunk length"; rs-square not
    # re-run). The encoder's numbers of both are the encoder presets of the same names.
    PRESETS: ClassVar[dict] = {
        "paper": {**_PAPER_ENCODER, "n_points": PRESET_N_POINTS["paper"], "n_cloud_steps": 2},
        "cpu-small": {**_encoder_fields("cpu-small"), **CPU_SMALL_SHARED, "unet_s2_res": (10, 20),
                      "position_scale": "rms", "prediction_type": "v_prediction",
                      "horizon": 32, "n_action_steps": 16},
    }
    # training settings of `sdp train --preset P` for what the command line does not give (TrainConfig.recipe);
    # cpu-small: the CPU recipe of docs/learning.md (its training time: docs/training.md)
    TRAIN_RECIPES: ClassVar[dict] = {
        "cpu-small": dict(steps=2400, batch_size=8, lr=1e-3, threads=1),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.lmax < 1:
            raise ValueError(f"lmax must be >= 1 (positions and rotations are degree 1), got {self.lmax}")
        if not 1 <= self.n_cloud_steps <= self.n_obs_steps:
            raise ValueError(f"n_cloud_steps must be in [1, n_obs_steps={self.n_obs_steps}], got {self.n_cloud_steps}")
        for name in ("encoder_activation", "unet_activation"):
            if getattr(self, name) not in ("s2", "separable", "gate"):
                raise ValueError(f"{name} must be 's2', 'separable' or 'gate', got {getattr(self, name)!r}")
        if self.position_scale not in STATISTICS:
            raise ValueError(f"position_scale must be one of {STATISTICS}, got {self.position_scale!r}")
        if self.loss_weighting not in LOSS_WEIGHTINGS:
            raise ValueError(f"loss_weighting must be one of {LOSS_WEIGHTINGS}, got {self.loss_weighting!r}")
        if self.noise_samples < 1:
            raise ValueError(f"noise_samples must be >= 1, got {self.noise_samples}")
