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
:mod:`sdp.policies.reference` is the same policy through the encoder's and the SDTU's plain definitions, the whole
condition projected at every step: the unoptimised function, the test oracle that the fast path equals to float
precision (``tests/test_performance_equivalence.py``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from sdp.denoisers import SDTU
from sdp.encoders import SphericalEncoder
from sdp.geometry.poses import pose13_join
from sdp.so3 import full_precision

from ._traced import TraceCache
from .base import Policy
from .configuration_sdp import ENCODER_FIELDS, SDPConfig
from .diffusion import NoiseScheduler
from .gripper_frame import GripperRelativeFrames, gripper_relative_normalizer
from .guidance import PrefixGuide
from .spherical_io import CHANNELS_PER_ARM, features_to_pose, pose_to_features
from .validation import validate_batch

__all__ = ["SDPConfig", "SphericalDiffusionPolicy"]

_SCENE_KEYS = ("xyz", "rgb", "query", "ee_pos_rel", "ee_rot", "gripper")
"""Entries of the canonical observation that :meth:`SphericalDiffusionPolicy._scene_condition` reads."""


class SphericalDiffusionPolicy(GripperRelativeFrames, Policy):
    """SDP. See the module docstring for the pipeline and :mod:`sdp.policies.base` for the interface."""

    name = "sdp"
    config_class = SDPConfig

    def __init__(self, config: SDPConfig):
        super().__init__(config)
        c = config
        self.encoder = SphericalEncoder(**{arg: getattr(c, field) for arg, field in ENCODER_FIELDS.items()})
        a = c.n_arms
        # condition per arm: encoder output of each encoded cloud step + [p_rel, r0, r1, r2, g] of every history step
        self.scene_channels = a * (c.n_cloud_steps * c.encoder_out_channels + CHANNELS_PER_ARM * c.n_obs_steps)
        self.denoiser = SDTU(
            CHANNELS_PER_ARM * a, CHANNELS_PER_ARM * a, self.scene_channels, lmax=c.lmax, dims=c.unet_dims,
            kernel_size=c.kernel_size, time_channels=c.time_channels, activation=c.unet_activation,
            s2_res=c.unet_s2_res, time_gain=c.time_gain,
        )
        self.encoder.checkpoint_blocks = self.denoiser.checkpoint_blocks = c.activation_checkpointing
        self.normalizer = gripper_relative_normalizer(c.position_scale)
        self.scheduler = NoiseScheduler(c.num_train_timesteps, c.beta_schedule, c.prediction_type)
        self._traces = TraceCache()

    # ---- frames and normalisation: GripperRelativeFrames -------------------------------------------------------------
    def _scene_condition(self, can: dict[str, torch.Tensor], encode: Callable | None = None) -> torch.Tensor:
        """Scene condition ``(B, C_s, K)``: encoder features per arm and cloud step, then end-effector state
        channels. ``encode(xyz, rgb, query)`` stands for the encoder (the reference passes its oracle)."""
        c = self.config
        s = c.n_cloud_steps
        xyz, rgb = can["xyz"][:, -s:], can["rgb"][:, -s:]  # (B, s, N, 3)
        b = xyz.shape[0]
        query = can["query"][:, None].expand(b, s, -1, -1)  # (B, s, A, 3)
        encode = self.encoder if encode is None else encode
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

    def _denoise(self, x: torch.Tensor, t: torch.Tensor, projected: list[torch.Tensor],
                 time_projected: list[torch.Tensor] | None = None) -> torch.Tensor:
        """``x (B, H, A, 13)`` internal layout -> predicted noise in the same layout, on the projected condition."""
        f = self.denoiser(pose_to_features(x, self.config.lmax), t, projected=projected, time_projected=time_projected)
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
    def compute_loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Denoising MSE (noise or clean sample, ``prediction_type``) on a training batch (keys of
        docs/interfaces.md, ``action (B, H, A, 13)`` world).

        With ``noise_samples`` ``S > 1`` every window's chunk is noised ``S`` times (the batch of the SDTU is ``S B``;
        the encoder's ``B``)."""
        can, x0, noise, t, xt = self._noised(batch)
        scene = self.per_noise_sample(self._scene_condition(can))
        pred = self._denoise(xt, t, self.denoiser.project_condition(scene))
        # in x0's dtype, also under autocast
        return self.scheduler.loss(pred.to(x0.dtype), x0, noise, t, self.config.loss_weighting)

    def per_noise_sample(self, x: torch.Tensor) -> torch.Tensor:
        """``x (B, ...)`` repeated for each of the ``noise_samples`` noisings of a window, ``(S B, ...)``; ``x`` itself
        (no copy) for one."""
        k = self.config.noise_samples
        return x if k == 1 else x.repeat_interleave(k, dim=0)

    def _noised(self, batch: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], torch.Tensor, ...]:
        """The loss's inputs: ``(can, x0, noise, t, xt)``, the canonical batch and the internal-layout chunks
        ``(S B, H, A, 13)`` (``S = noise_samples``) clean, their noise, timesteps ``(S B,)`` and noised."""
        with full_precision(self.device):  # frames, noise and loss in full precision under autocast (sdp.so3._autocast)
            batch = validate_batch(batch, self.config, with_action=True)
            can = self._canonical(batch)
            x0 = self.per_noise_sample(self._to_internal(batch["action"], can["current"]))
            noise = torch.randn_like(x0)
            t = self.scheduler.sample_timesteps(x0.shape[0], x0.device)
            xt = self.scheduler.add_noise(x0, noise, t)
        return can, x0, noise, t, xt

    @torch.no_grad()
    def predict_action(self, obs: dict[str, torch.Tensor], initial_noise: torch.Tensor | None = None,
                       generator: torch.Generator | None = None,
                       guide: PrefixGuide | None = None) -> dict[str, torch.Tensor]:
        """Sample an action chunk ``{"action": (B, H, A, 13)}`` in the world frame (rotations on SO(3)).

        ``initial_noise (B, H, A, 13)`` is in the internal layout ``[p / s, r0, r1, r2, g~]`` (gripper-relative), so a
        caller can rotate it; with DDIM (``eta = 0``) the result is then a deterministic, equivariant function.
        ``B`` observations (e.g. one per environment) are sampled together. ``guide``: agree with a previous plan
        (real-time chunking, :mod:`sdp.policies.guidance`).

        Runs under ``torch.inference_mode`` (less bookkeeping per operation than ``no_grad``; ``no_grad`` for a guide
        that needs the denoiser's Jacobian); the returned tensor is an ordinary one.
        """
        grad = guide is not None and guide.needs_grad
        with torch.no_grad() if grad else torch.inference_mode():
            action = self._sample(obs, initial_noise, generator, guide)
        return {"action": action.clone()}

    def _sample(self, obs: dict[str, torch.Tensor], initial_noise: torch.Tensor | None,
                generator: torch.Generator | None, guide: PrefixGuide | None) -> torch.Tensor:
        """:meth:`predict_action`'s body: the world-frame action chunk ``(B, H, A, 13)``."""
        can, initial_noise = self._start(obs, initial_noise, generator)
        c = self.config
        jit = c.jit_inference and not torch.is_grad_enabled()
        if jit:  # encoder and scene projections through one trace as well (same signature -> same trace)
            parts = tuple(can[k] for k in _SCENE_KEYS)
            projected = list(self._traces("scene", self, self._scene_projected, *parts))
        else:
            projected = self.denoiser.project_condition(self._scene_condition(can))  # scene part: once per chunk
        times = self._time_projections(initial_noise.shape[0], initial_noise.device)  # timestep part: one call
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

        return self._finish(denoise, initial_noise, can, generator, guide)

    def _start(self, obs: dict[str, torch.Tensor], initial_noise: torch.Tensor | None,
               generator: torch.Generator | None) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """A chunk's start: the canonical observation and the initial noise ``(B, H, A, 13)`` (drawn, or checked)."""
        obs = validate_batch(obs, self.config, with_action=False)
        c = self.config
        can = self._canonical(obs)
        shape = (obs["ee_pos"].shape[0], c.horizon, c.n_arms, 13)
        if initial_noise is None:
            initial_noise = torch.randn(shape, generator=generator, dtype=obs["ee_pos"].dtype).to(obs["ee_pos"].device)
        elif tuple(initial_noise.shape) != shape:
            raise ValueError(f"initial_noise must have shape {shape}, got {tuple(initial_noise.shape)}")
        return can, initial_noise

    def _finish(self, denoise: Callable, initial_noise: torch.Tensor, can: dict[str, torch.Tensor],
                generator: torch.Generator | None, guide: PrefixGuide | None) -> torch.Tensor:
        """Run the sampler with ``denoise(x, t)`` from ``initial_noise`` (pulled towards the guide's plan, if any)
        and return the world-frame chunk ``(B, H, A, 13)``."""
        c = self.config
        if guide is not None:
            guide.check(initial_noise.shape[0], c.horizon, c.n_arms)
            target = self._to_internal(guide.actions.to(initial_noise), can["current"])
            denoise = guide.denoiser(self.scheduler, denoise, target)
        x = self.scheduler.sample(denoise, initial_noise, c.num_inference_steps, c.sampler, generator=generator,
                                  clip=self._clip if c.clip_sample else None)
        action = self._to_world(x, can["current"])
        if not torch.isfinite(action).all():
            raise FloatingPointError("SDP produced NaN/inf actions; refusing to return them (check the checkpoint)")
        return action
