"""EquiBot-style policy (after Yang et al., 2024): vector-neuron encoder and denoiser, SO(3) equivariant with degree 1
only.

It follows SDP's pipeline (:mod:`sdp.policies.sdp`) with every spherical feature of degree <= 2 replaced by
vector-neuron features (3-vectors plus invariant scalars), which is what the SDP paper's "EquiBot Rel." and
"EquiBot Abs." ablations measure:

1. canonicalise [world -> gripper-relative] (:mod:`sdp.policies.canonical`); with ``relative_actions=False`` the world
   origin is the reference instead (EquiBot Abs.: rotation equivariant about the world origin, not translation
   invariant);
2. encode the latest ``n_cloud_steps`` point clouds with :class:`~sdp.encoders.vn_pointnet.VNPointNetEncoder`
   (xyz divided by the isotropic position scale) -> condition vectors, plus the state vectors ``[p, r0, r1, r2]`` of
   every history step and arm; the gripper openings are invariant condition scalars;
3. DDIM/DDPM from noise in the internal layout, each step one :class:`~.vn_unet.VNUnet1D` call;
4. un-normalise, project each rotation onto SO(3) (SVD, equivariant), add back the reference positions [world].

Internal layout per arm: ``[p / s, r0, r1, r2, g~]`` (13 numbers, the same as SDP's), so
:func:`sdp.policies.equivariance.policy_equivariance_error` checks it with the same rotated noise.
Differences from the published EquiBot: no SIM(3) scale canonicalisation (the scene scale is fixed in this benchmark),
no object segmentation (the whole cloud is encoded), and the encoder is our VN-PointNet.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from sdp.denoisers.vn_unet import VNUnet1D
from sdp.encoders.vn_pointnet import VNPointNetEncoder
from sdp.so3 import full_precision

from ..base import Policy
from ..diffpo import clip_prediction
from ..diffusion import NoiseScheduler, clip_pose13
from ..gripper_frame import GripperRelativeFrames, gripper_relative_normalizer
from ..guidance import PrefixGuide
from ..validation import validate_batch
from .configuration import EquiBotConfig

__all__ = ["EquiBotConfig", "EquiBotPolicy", "clip_by_norm"]


clip_by_norm = clip_pose13  # the shared equivariant clip of the 13-number layout


class EquiBotPolicy(GripperRelativeFrames, Policy):
    """EquiBot-style (Rel. / Abs.). See the module docstring and :mod:`sdp.policies.base` for the interface."""

    name = "equibot"
    config_class = EquiBotConfig

    def __init__(self, config: EquiBotConfig):
        super().__init__(config)
        c = config
        a, to = c.n_arms, c.n_obs_steps
        self.encoder = VNPointNetEncoder(c.encoder_channels, c.encoder_out_channels, c.encoder_k, c.encoder_pool,
                                         c.negative_slope)
        cond_vectors = c.n_cloud_steps * c.encoder_out_channels + 4 * a * to
        self.denoiser = VNUnet1D(4 * a, a, cond_vectors, a * to, c.unet_dims, c.kernel_size, c.time_channels,
                                 c.cond_invariants, c.negative_slope)
        self.normalizer = gripper_relative_normalizer(c.position_scale)
        self.scheduler = NoiseScheduler(c.num_train_timesteps, c.beta_schedule, c.prediction_type)

    # ---- frames and normalisation: GripperRelativeFrames -------------------------------------------------------------
    def _condition(self, can: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Condition vectors ``(B, G_v, 3)`` (scene, then state ``[p, r0, r1, r2]`` per step and arm) and scalars
        ``(B, To A)``."""
        c = self.config
        s = c.n_cloud_steps
        xyz = self.normalizer.normalize("position", can["xyz"][:, -s:])  # (B, s, N, 3), isotropic: equivariant
        b = xyz.shape[0]
        scene = self.encoder(xyz.flatten(0, 1)).reshape(b, s * c.encoder_out_channels, 3)
        pos = self.normalizer.normalize("position", can["ee_pos_rel"])  # (B, To, A, 3)
        R = can["ee_rot"]  # (B, To, A, 3, 3), columns r0 r1 r2
        state = torch.cat([pos[..., None, :], R.transpose(-1, -2)], dim=-2)  # (B, To, A, 4, 3)
        grip = self.normalizer.normalize("gripper_state", can["gripper"])  # (B, To, A, 1)
        return torch.cat([scene, state.reshape(b, -1, 3)], dim=-2), grip.reshape(b, -1)

    def roundtrip_actions(self, obs: dict[str, torch.Tensor], action: torch.Tensor) -> torch.Tensor:
        """World actions -> internal layout -> world actions (:meth:`Policy.roundtrip_actions`)."""
        can = self._canonical(validate_batch(obs, self.config, with_action=False))
        return self._to_world(self._to_internal(action, can["current"]), can["current"])

    def _denoise(self, x: torch.Tensor, t: torch.Tensor, cond: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """``x (B, H, A, 13)`` internal layout -> prediction in the same layout."""
        b, h, a, _ = x.shape
        v = x[..., :12].reshape(b, h, 4 * a, 3)  # [p, r0, r1, r2] of arm 0, then arm 1
        v_out, s_out = self.denoiser(v, x[..., 12], t, cond[0], cond[1])
        return torch.cat([v_out.reshape(b, h, a, 12), s_out[..., None]], dim=-1)

    # ---- the interface ----------------------------------------------------------------------------------------------
    def compute_loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Denoising MSE (noise or clean sample) on a training batch (keys of docs/interfaces.md,
        ``action (B, H, A, 13)``)."""
        # all in full precision, also under autocast (--mixed-precision): the vector-neuron layers work on point
        # coordinates and their differences, and in bf16 their gradients lose all precision (default config: relative
        # error 1.0 against float32 for the direction weights and the edge layer); see sdp.so3._autocast
        with full_precision(self.device):
            batch = validate_batch(batch, self.config, with_action=True)  # checked, repaired on a copy
            can = self._canonical(batch)
            x0 = self._to_internal(batch["action"], can["current"])
            noise = torch.randn_like(x0)
            t = self.scheduler.sample_timesteps(x0.shape[0], x0.device)
            pred = self._denoise(self.scheduler.add_noise(x0, noise, t), t, self._condition(can))
            return F.mse_loss(pred, self.scheduler.target(x0, noise, t))

    @torch.no_grad()
    def predict_action(self, obs: dict[str, torch.Tensor], initial_noise: torch.Tensor | None = None,
                       generator: torch.Generator | None = None,
                       guide: PrefixGuide | None = None) -> dict[str, torch.Tensor]:
        """Sample ``{"action": (B, H, A, 13)}`` in the world frame (rotations on SO(3)).

        ``initial_noise (B, H, A, 13)`` is in the internal layout ``[p / s, r0, r1, r2, g~]``; rotate its vectors with
        the scene and, with DDIM (eta 0), the output rotates the same way. ``guide``: agree with a previous plan
        (:mod:`sdp.policies.guidance`).
        """
        obs = validate_batch(obs, self.config, with_action=False)
        c = self.config
        can = self._canonical(obs)
        shape = (obs["ee_pos"].shape[0], c.horizon, c.n_arms, 13)
        if initial_noise is None:
            initial_noise = torch.randn(shape, generator=generator, dtype=obs["ee_pos"].dtype).to(obs["ee_pos"].device)
        elif tuple(initial_noise.shape) != shape:
            raise ValueError(f"initial_noise must have shape {shape}, got {tuple(initial_noise.shape)}")
        cond = self._condition(can)  # once per chunk

        def denoise(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            pred = self._denoise(x, t, cond)
            return clip_prediction(self.scheduler, pred, x, t, self._clip) if c.clip_sample else pred

        if guide is not None:
            guide.check(shape[0], c.horizon, c.n_arms)
            target = self._to_internal(guide.actions.to(initial_noise), can["current"])
            denoise = guide.denoiser(self.scheduler, denoise, target)
        x = self.scheduler.sample(denoise, initial_noise, c.num_inference_steps, c.sampler, generator=generator)
        action = self._to_world(x, can["current"])
        if not torch.isfinite(action).all():
            raise FloatingPointError("equibot produced NaN/inf actions; refusing to return them (check the checkpoint)")
        return {"action": action}
