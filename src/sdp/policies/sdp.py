"""Spherical Diffusion Policy (SDP): spherical point-cloud encoder + SDTU denoiser, SE(3) equivariant end to end.

Pipeline of one prediction (frames in brackets):

1. canonicalise [world -> gripper-relative]: points relative to the mean current gripper position, every history
   step's gripper position relative to its current one (:mod:`sdp.policies.canonical`);
2. encode the latest ``n_cloud_steps`` point clouds once, pooling onto each gripper -> ``(B, A, C_enc, K)``;
3. scene condition = encoder features + end-effector state channels of every history step;
4. DDIM/DDPM from noise in ``rho_ee`` per arm, each step one SDTU call on the cached condition projection (the scene
   part of every SFiLM projected once per chunk, the timestep part of all steps in one batched call);
5. un-normalise, project each predicted rotation onto SO(3) (SVD, equivariant), add back the gripper positions [world].

Several environments' observations run as one batch (``B`` > 1): every step above is batched over samples.
``reference=True`` (:meth:`SphericalDiffusionPolicy.predict_action`, :meth:`~SphericalDiffusionPolicy.compute_loss`)
routes the encoder and the SDTU through their plain reference paths and projects the whole condition at every step: the
unoptimised function, which the fast path equals to float precision (``tests/test_performance_equivalence.py``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import torch

from sdp.denoisers import SDTU
from sdp.encoders import PRESET_N_POINTS, SphericalEncoder, encoder_preset
from sdp.geometry.poses import pose13_join
from sdp.so3 import full_precision

from ._traced import TraceCache
from .base import Policy
from .diffusion import LOSS_WEIGHTINGS, NoiseScheduler
from .diffusion_config import CPU_SMALL_SHARED, DiffusionConfig
from .gripper_frame import GripperRelativeFrames, gripper_relative_normalizer
from .guidance import PrefixGuide, guided_denoiser
from .normalizer import STATISTICS
from .spherical_io import CHANNELS_PER_ARM, features_to_pose, pose_to_features
from .validation import validate_batch

__all__ = ["SDPConfig", "SphericalDiffusionPolicy"]

_SCENE_KEYS = ("xyz", "rgb", "query", "ee_pos_rel", "ee_rot", "gripper")
"""Entries of the canonical observation that :meth:`SphericalDiffusionPolicy._scene_condition` reads."""


_ENCODER_FIELDS = {"lmax": "lmax", "channels": "encoder_channels", "out_channels": "encoder_out_channels",
                   "k": "encoder_k", "n_heads": "encoder_heads", "activation": "encoder_activation",
                   "s2_res": "encoder_s2_res"}
""":class:`~sdp.encoders.SphericalEncoder` argument -> :class:`SDPConfig` field (``lmax`` is the whole network's)."""


def _encoder_fields(name: str) -> dict[str, Any]:
    """The :class:`SDPConfig` fields of encoder preset ``name`` (:data:`sdp.encoders.ENCODER_PRESETS`, the one source
    of the encoder's numbers; its other arguments, such as ``n_rbf``, are no config fields: the encoder's defaults)."""
    preset = encoder_preset(name)
    return {field: preset[arg] for arg, field in _ENCODER_FIELDS.items()}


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

    # end-to-end equivariance error (float64, DDIM, untrained / briefly trained): cpu-small 1e-7 / 5e-10 with the
    # (10, 20) grids; the exact "gate" activation gives 6e-16.
    # "paper" keeps the published settings (epsilon prediction, the largest norm as position scale); "cpu-small" is
    # the CPU recipe of docs/learning.md: the root-mean-square position scale and v-prediction, which learned lift in
    # a fraction of the steps there. The encoder's numbers of both are the encoder presets of the same names.
    PRESETS: ClassVar[dict] = {
        "paper": {**_PAPER_ENCODER, "n_points": PRESET_N_POINTS["paper"], "n_cloud_steps": 2},
        "cpu-small": {**_encoder_fields("cpu-small"), **CPU_SMALL_SHARED, "unet_s2_res": (10, 20),
                      "position_scale": "rms", "prediction_type": "v_prediction"},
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


class SphericalDiffusionPolicy(GripperRelativeFrames, Policy):
    """SDP. See the module docstring for the pipeline and :mod:`sdp.policies.base` for the interface."""

    name = "sdp"
    config_class = SDPConfig

    def __init__(self, config: SDPConfig):
        super().__init__(config)
        c = config
        self.encoder = SphericalEncoder(**{arg: getattr(c, field) for arg, field in _ENCODER_FIELDS.items()})
        a = c.n_arms
        # condition per arm: encoder output of each encoded cloud step + [p_rel, r0, r1, r2, g] of every history step
        self.scene_channels = a * (c.n_cloud_steps * c.encoder_out_channels + CHANNELS_PER_ARM * c.n_obs_steps)
        self.denoiser = SDTU(
            CHANNELS_PER_ARM * a, CHANNELS_PER_ARM * a, self.scene_channels, lmax=c.lmax, dims=c.unet_dims,
            kernel_size=c.kernel_size, time_channels=c.time_channels, activation=c.unet_activation,
            s2_res=c.unet_s2_res, time_gain=c.time_gain,
        )
        self.normalizer = gripper_relative_normalizer(c.position_scale)
        self.scheduler = NoiseScheduler(c.num_train_timesteps, c.beta_schedule, c.prediction_type)
        self._traces = TraceCache()

    # ---- frames and normalisation: GripperRelativeFrames -------------------------------------------------------------
    def _scene_condition(self, can: dict[str, torch.Tensor], reference: bool = False) -> torch.Tensor:
        """Scene condition ``(B, C_s, K)``: encoder features per arm and cloud step, then end-effector state
        channels."""
        c = self.config
        s = c.n_cloud_steps
        xyz, rgb = can["xyz"][:, -s:], can["rgb"][:, -s:]  # (B, s, N, 3)
        b = xyz.shape[0]
        query = can["query"][:, None].expand(b, s, -1, -1)  # (B, s, A, 3)
        encode = self.encoder.forward_reference if reference else self.encoder
        feats = encode(xyz.flatten(0, 1), rgb.flatten(0, 1), query.flatten(0, 1))  # (B s, A, C_enc, K)
        feats = feats.unflatten(0, (b, s)).transpose(1, 2).flatten(1, 3)  # (B, A s C_enc, K)
        pos = self.normalizer.normalize("position", can["ee_pos_rel"])  # (B, To, A, 3)
        grip = self.normalizer.normalize("gripper_state", can["gripper"])
        state = pose13_join(pos, can["ee_rot"], grip)  # (B, To, A, 13)
        state = pose_to_features(state.transpose(1, 2).flatten(1, 2), c.lmax)  # (B, 5 A To, K)
        return torch.cat([feats, state], dim=1)

    def roundtrip_actions(self, obs: dict[str, torch.Tensor], action: torch.Tensor) -> torch.Tensor:
        """World actions -> the SDTU's feature layout (gripper-relative, normalised) -> world actions, by the same
        steps as a sampled chunk (:meth:`Policy.roundtrip_actions`)."""
        can = self._canonical(validate_batch(obs, self.config, with_action=False))
        x = self._to_internal(action, can["current"])
        x = features_to_pose(pose_to_features(x, self.config.lmax), self.config.n_arms)
        return self._to_world(x, can["current"])

    def _denoise(self, x: torch.Tensor, t: torch.Tensor, projected: list[torch.Tensor] | None,
                 time_projected: list[torch.Tensor] | None = None, scene: torch.Tensor | None = None) -> torch.Tensor:
        """``x (B, H, A, 13)`` internal layout -> predicted noise in the same layout. With ``projected=None`` the SDTU's
        reference path runs on the unprojected ``scene``."""
        f = pose_to_features(x, self.config.lmax)
        if projected is None:
            f = self.denoiser.forward_reference(f, t, scene)
        else:
            f = self.denoiser(f, t, projected=projected, time_projected=time_projected)
        return features_to_pose(f, self.config.n_arms)

    def _scene_projected(self, *parts: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The scene part of every SFiLM projection from the canonical observation entries ``_SCENE_KEYS`` (the traced
        first half of a chunk)."""
        scene = self._scene_condition(dict(zip(_SCENE_KEYS, parts)))
        return tuple(self.denoiser.project_condition(scene))

    def _denoise_projected(self, x: torch.Tensor, *parts: torch.Tensor) -> torch.Tensor:
        """:meth:`_denoise` on the projected condition, ``parts = (*scene parts, *timestep parts)`` (the traced
        step)."""
        n = len(parts) // 2
        return self._denoise(x, None, list(parts[:n]), list(parts[n:]))

    def _time_projections(self, batch: int, device: torch.device) -> dict[int, list[torch.Tensor]]:
        """The SDTU's timestep part of every SFiLM for every step the sampler will run, in one batched call:
        ``{t: [(B, 1, 2C) per residual block]}``."""
        c = self.config
        steps = self.scheduler.timesteps(c.num_inference_steps, c.sampler)
        t = torch.tensor(steps, device=device).repeat_interleave(batch)  # (S B,)
        parts = self.denoiser.project_time(t)  # [(S B, 1, 2C)]
        return {v: [p[i * batch:(i + 1) * batch] for p in parts] for i, v in enumerate(steps)}

    # ---- the interface ----------------------------------------------------------------------------------------------
    def compute_loss(self, batch: dict[str, torch.Tensor], reference: bool = False) -> torch.Tensor:
        """Denoising MSE (noise or clean sample, ``prediction_type``) on a training batch (keys of
        docs/interfaces.md, ``action (B, H, A, 13)`` world).

        ``reference=True`` runs the plain reference paths (same value and gradients, slower). With ``noise_samples``
        ``S > 1`` every window's chunk is noised ``S`` times (the batch of the SDTU is ``S B``; the encoder's ``B``)."""
        k = self.config.noise_samples
        with full_precision(self.device):  # frames, noise and loss in full precision under autocast (sdp.so3._autocast)
            batch = validate_batch(batch, self.config, with_action=True)
            can = self._canonical(batch)
            x0 = self._to_internal(batch["action"], can["current"])
            if k > 1:
                x0 = x0.repeat_interleave(k, dim=0)
            noise = torch.randn_like(x0)
            t = self.scheduler.sample_timesteps(x0.shape[0], x0.device)
            xt = self.scheduler.add_noise(x0, noise, t)
        scene = self._scene_condition(can, reference)
        if k > 1:
            scene = scene.repeat_interleave(k, dim=0)
        projected = None if reference else self.denoiser.project_condition(scene)
        pred = self._denoise(xt, t, projected, scene=scene)
        # in x0's dtype, also under autocast
        return self.scheduler.loss(pred.to(x0.dtype), x0, noise, t, self.config.loss_weighting)

    @torch.no_grad()
    def predict_action(self, obs: dict[str, torch.Tensor], initial_noise: torch.Tensor | None = None,
                       generator: torch.Generator | None = None, reference: bool = False,
                       guide: PrefixGuide | None = None) -> dict[str, torch.Tensor]:
        """Sample an action chunk ``{"action": (B, H, A, 13)}`` in the world frame (rotations on SO(3)).

        ``initial_noise (B, H, A, 13)`` is in the internal layout ``[p / s, r0, r1, r2, g~]`` (gripper-relative), so a
        caller can rotate it; with DDIM (``eta = 0``) the result is then a deterministic, equivariant function.
        ``B`` observations (e.g. one per environment) are sampled together. ``reference=True``: the unoptimised path
        (module docstring), equal to the default to float precision. ``guide``: agree with a previous plan (real-time
        chunking, :mod:`sdp.policies.guidance`).

        Runs under ``torch.inference_mode`` (less bookkeeping per operation than ``no_grad``; ``no_grad`` for a guide
        that needs the denoiser's Jacobian); the returned tensor is an ordinary one.
        """
        grad = guide is not None and guide.needs_grad
        with torch.no_grad() if grad else torch.inference_mode():
            action = self._sample(obs, initial_noise, generator, reference, guide)
        return {"action": action.clone()}

    def _sample(self, obs: dict[str, torch.Tensor], initial_noise: torch.Tensor | None,
                generator: torch.Generator | None, reference: bool, guide: PrefixGuide | None) -> torch.Tensor:
        """:meth:`predict_action`'s body: the world-frame action chunk ``(B, H, A, 13)``."""
        obs = validate_batch(obs, self.config, with_action=False)
        c = self.config
        can = self._canonical(obs)
        b = obs["ee_pos"].shape[0]
        shape = (b, c.horizon, c.n_arms, 13)
        if initial_noise is None:
            initial_noise = torch.randn(shape, generator=generator, dtype=obs["ee_pos"].dtype).to(obs["ee_pos"].device)
        elif tuple(initial_noise.shape) != shape:
            raise ValueError(f"initial_noise must have shape {shape}, got {tuple(initial_noise.shape)}")
        jit = c.jit_inference and not reference and not torch.is_grad_enabled()
        if jit:  # encoder and scene projections through one trace as well (same signature -> same trace)
            parts = tuple(can[k] for k in _SCENE_KEYS)
            projected = list(self._traces("scene", self, self._scene_projected, *parts))
            scene = None
        else:
            scene = self._scene_condition(can, reference)
        if reference:  # the whole condition projected at every step, the SDTU's plain path

            def denoise(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
                return self._denoise(x, t, None, scene=scene)
        else:
            if scene is not None:
                projected = self.denoiser.project_condition(scene)  # scene part: once per chunk
            times = self._time_projections(b, initial_noise.device)  # timestep part: every step in one call
            traced = None
            if jit and not (guide is not None and guide.needs_grad):  # one trace per signature and weights
                example = (initial_noise, *projected, *next(iter(times.values())))
                traced = self._traces.get("denoise", self, self._denoise_projected, example)

            def denoise(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
                key = int(t[0])
                tp = times.get(key) if bool((t == key).all()) else None
                if (traced is not None and tp is not None and x.shape == initial_noise.shape
                        and x.dtype == initial_noise.dtype):
                    return traced(x, *projected, *tp)
                return self._denoise(x, t, projected, tp)

        if guide is not None:
            guide.check(b, c.horizon, c.n_arms)
            target = self._to_internal(guide.actions.to(initial_noise), can["current"])
            denoise = guided_denoiser(self.scheduler, denoise, target, guide.weights, guide.method, guide.max_weight)
        x = self.scheduler.sample(denoise, initial_noise, c.num_inference_steps, c.sampler, generator=generator,
                                  clip=self._clip if c.clip_sample else None)
        action = self._to_world(x, can["current"])
        if not torch.isfinite(action).all():
            raise FloatingPointError("SDP produced NaN/inf actions; refusing to return them (check the checkpoint)")
        return action
