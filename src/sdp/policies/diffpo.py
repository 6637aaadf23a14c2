"""Diffusion Policy with the 1-D conditional U-net (DiffPo-C, Chi et al. 2023) on point clouds: a non-equivariant
baseline.

Pipeline of one prediction (frames in brackets):

1. express the observation in the policy's frame [world; DP3-canonical: the current gripper frame, see
   :mod:`sdp.policies.dp3`];
2. encode every history step's point cloud with a PointNet (:class:`~sdp.encoders.pointnet.PointNetEncoder`) and
   concatenate the min-max normalised robot state of every step -> global condition ``(B, G)``;
3. DDPM (published: 100 steps) or DDIM from Gaussian noise in the internal layout, each step one
   :class:`~sdp.denoisers.unet1d.ConditionalUnet1D` call;
4. un-normalise, turn the 6-D rotation back into a rotation by Gram-Schmidt (SVD fallback for a degenerate pair),
   return to the world frame.

Internal action layout per arm (10 numbers, as Diffusion Policy's absolute actions): ``[p~ (3), r0 (3), r1 (3), g~]``
with ``p~`` per-axis min-max normalised positions, ``r0, r1`` the first two rotation columns (left as they are,
already in ``[-1, 1]``) and ``g~`` the min-max normalised gripper command. Per-axis min-max of positions breaks rotation
equivariance (docs/design.md rule 1): that is the point of this baseline.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F

from sdp.denoisers.unet1d import ConditionalUnet1D
from sdp.encoders.pointnet import PointNetEncoder, StateMLP
from sdp.geometry.poses import gram_schmidt, pose13_join, pose13_split, project_to_so3
from sdp.so3 import full_precision

from ._traced import TraceCache
from .base import Policy
from .configuration_diffpo import DiffPoConfig
from .diffusion import PREDICTION_TYPES, NoiseScheduler
from .guidance import PrefixGuide
from .normalizer import Normalizer
from .validation import validate_batch

__all__ = ["DiffPoConfig", "DiffusionPolicyC", "INTERNAL_PER_ARM", "PREDICTION_TYPES", "clip_prediction"]

INTERNAL_PER_ARM = 10


def clip_prediction(scheduler: NoiseScheduler, pred: torch.Tensor, x: torch.Tensor, t: torch.Tensor,
                    clip: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
    """Diffusion Policy's ``clip_sample``: see :meth:`sdp.policies.diffusion.NoiseScheduler.clip_prediction`."""
    return scheduler.clip_prediction(pred, x, t, clip)


class DiffusionPolicyC(Policy):
    """DiffPo-C. See the module docstring for the pipeline and :mod:`sdp.policies.base` for the interface.

    Subclasses change the frame the policy works in by overriding :meth:`_frame` (DP3-canonical).
    """

    name = "diffpo"
    config_class = DiffPoConfig

    def __init__(self, config: DiffPoConfig):
        super().__init__(config)
        c = config
        a, to = c.n_arms, c.n_obs_steps
        self.encoder = PointNetEncoder(6 if c.use_rgb else 3, c.encoder_channels, c.encoder_out_channels,
                                       layer_norm=c.encoder_layer_norm, final_norm=c.encoder_layer_norm)
        self.state_encoder = StateMLP(to * a * INTERNAL_PER_ARM, c.state_mlp)
        cond_dim = to * c.encoder_out_channels + self.state_encoder.out_channels
        self.denoiser = ConditionalUnet1D(a * INTERNAL_PER_ARM, cond_dim, c.unet_dims, c.kernel_size, c.n_groups,
                                          c.time_channels, c.film_scale)
        self.normalizer = Normalizer({"action_position": ("minmax", 3 * a), "action_gripper": ("minmax", a),
                                      "state_position": ("minmax", 3 * a), "state_gripper": ("minmax", a)})
        self.scheduler = NoiseScheduler(c.num_train_timesteps, c.beta_schedule, c.prediction_type)
        self._traces = TraceCache()

    # ---- frames -----------------------------------------------------------------------------------------------------
    def _frame(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """The policy's frame in world coordinates: origin ``(B, 3)`` and axes ``(B, 3, 3)`` (columns); here the
        world."""
        ee = obs["ee_pos"]
        eye = torch.eye(3, dtype=ee.dtype, device=ee.device).expand(ee.shape[0], 3, 3)
        return torch.zeros_like(ee[:, 0, 0]), eye

    @staticmethod
    def _points_in(x: torch.Tensor, origin: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
        """World points ``x (B, ..., 3)`` -> frame coordinates ``axes^T (x - origin)``."""
        shape = (x.shape[0],) + (1,) * (x.dim() - 2) + (3,)
        flat = (x - origin.reshape(shape)).reshape(x.shape[0], -1, 3)
        return torch.einsum("bnj,bji->bni", flat, axes).reshape(x.shape)  # (B, n, 3) @ (B, 3, 3): R^T (x - o)

    @staticmethod
    def _rotations_in(M: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
        """World frames ``M (B, ..., 3, 3)`` -> ``axes^T M`` in the policy's frame."""
        flat = M.reshape(M.shape[0], -1, 3, 3)
        return torch.einsum("bji,bnjk->bnik", axes, flat).reshape(M.shape)  # (B, 3, 3)^T @ (B, n, 3, 3)

    # ---- normalisation and layouts ----------------------------------------------------------------------------------
    def fit_normalizer(self, batch: dict[str, torch.Tensor]) -> None:
        """Per-axis min-max of action and state positions and of the gripper values, in the policy's frame."""
        origin, axes = self._frame(batch)
        act_p = self._points_in(batch["action"][..., :3], origin, axes)
        state_p = self._points_in(batch["ee_pos"], origin, axes)
        self.normalizer.fit({
            "action_position": act_p.flatten(-2), "action_gripper": batch["action"][..., 12],
            "state_position": state_p.flatten(-2), "state_gripper": batch["gripper"][..., 0],
        })

    def _pose10(self, p: torch.Tensor, R: torch.Tensor, g: torch.Tensor, kind: str) -> torch.Tensor:
        """``p (B, T, A, 3)``, ``R (B, T, A, 3, 3)``, ``g (B, T, A, 1)`` in the frame -> normalised
        ``(B, T, A, 10)``."""
        pn = self.normalizer.normalize(f"{kind}_position", p.flatten(-2)).unflatten(-1, (-1, 3))
        gn = self.normalizer.normalize(f"{kind}_gripper", g[..., 0])[..., None]
        return torch.cat([pn, R[..., :, 0], R[..., :, 1], gn], dim=-1)

    def _to_internal(self, action: torch.Tensor, origin: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
        """World actions ``(B, H, A, 13)`` -> internal layout ``(B, H, A, 10)``."""
        p, R, g = pose13_split(action)
        return self._pose10(self._points_in(p, origin, axes), self._rotations_in(R, axes), g, "action")

    def _to_world(self, x: torch.Tensor, origin: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
        """Internal ``(B, H, A, 10)`` -> world actions ``(B, H, A, 13)`` with proper rotations (Gram-Schmidt)."""
        p = self.normalizer.unnormalize("action_position", x[..., :3].flatten(-2)).unflatten(-1, (-1, 3))
        g = self.normalizer.unnormalize("action_gripper", self.executed_gripper(x[..., 9]))[..., None]
        # 6-D rotation -> Gram-Schmidt; the SVD projection only changes degenerate (parallel or zero) column pairs
        R = project_to_so3(gram_schmidt(x[..., 3:6], x[..., 6:9]))  # (B, H, A, 3, 3) in the frame
        b = x.shape[0]
        p_world = torch.einsum("bij,bnj->bni", axes, p.reshape(b, -1, 3)).reshape(p.shape) + origin[:, None, None]
        R_world = torch.einsum("bij,bnjk->bnik", axes, R.reshape(b, -1, 3, 3)).reshape(R.shape)  # (B,3,3) @ (B,n,3,3)
        return pose13_join(p_world, R_world, g)

    def roundtrip_actions(self, obs: dict[str, torch.Tensor], action: torch.Tensor) -> torch.Tensor:
        """World actions -> internal layout in the policy's frame -> world actions
        (:meth:`Policy.roundtrip_actions`)."""
        origin, axes = self._frame(validate_batch(obs, self.config, with_action=False))
        return self._to_world(self._to_internal(action, origin, axes), origin, axes)

    def _condition(self, obs: dict[str, torch.Tensor], origin: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
        """Global condition ``(B, G)``: PointNet feature of every history step, then the encoded robot state."""
        pc = obs["point_cloud"]
        with full_precision(pc.device):  # frame changes in full precision under autocast (sdp.so3._autocast)
            xyz = self._points_in(pc[..., :3], origin, axes)
            pts = torch.cat([xyz, pc[..., 3:6]], dim=-1) if self.config.use_rgb else xyz  # (B, To, N, 6 or 3)
            state = self._pose10(self._points_in(obs["ee_pos"], origin, axes), self._rotations_in(obs["ee_rot"], axes),
                                 obs["gripper"], "state")  # (B, To, A, 10)
        b, to = pts.shape[:2]
        scene = self.encoder(pts.flatten(0, 1)).reshape(b, to * self.config.encoder_out_channels)  # (B, To C_enc)
        return torch.cat([scene, self.state_encoder(state.flatten(1))], dim=-1)

    # ---- the interface ----------------------------------------------------------------------------------------------
    def compute_loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Diffusion loss (MSE to the noise or the clean sample) on a training batch of docs/interfaces.md."""
        with full_precision(self.device):  # frames, noise and loss in full precision under autocast
            batch = validate_batch(batch, self.config, with_action=True)  # checked, repaired on a copy
            origin, axes = self._frame(batch)
            x0 = self._to_internal(batch["action"], origin, axes).flatten(2)  # (B, H, 10 A)
            noise = torch.randn_like(x0)
            t = self.scheduler.sample_timesteps(x0.shape[0], x0.device)
        pred = self.denoiser(self.scheduler.add_noise(x0, noise, t), t, self._condition(batch, origin, axes))
        return F.mse_loss(pred.to(x0.dtype), self.scheduler.target(x0, noise, t))  # in x0's dtype, also under autocast

    @torch.no_grad()
    def predict_action(self, obs: dict[str, torch.Tensor], initial_noise: torch.Tensor | None = None,
                       generator: torch.Generator | None = None,
                       guide: PrefixGuide | None = None) -> dict[str, torch.Tensor]:
        """Sample an action chunk ``{"action": (B, H, A, 13)}`` in the world frame (rotations on SO(3)).

        ``initial_noise (B, H, A, 10)`` is in the internal layout ``[p~, r0, r1, g~]`` of the policy's frame.
        ``guide``: agree with a previous plan (:mod:`sdp.policies.guidance`).
        """
        obs = validate_batch(obs, self.config, with_action=False)
        c = self.config
        origin, axes = self._frame(obs)
        b = obs["ee_pos"].shape[0]
        shape = (b, c.horizon, c.n_arms, INTERNAL_PER_ARM)
        if initial_noise is None:
            initial_noise = torch.randn(shape, generator=generator, dtype=obs["ee_pos"].dtype).to(obs["ee_pos"].device)
        elif tuple(initial_noise.shape) != shape:
            raise ValueError(f"initial_noise must have shape {shape} (internal layout [p, r0, r1, g] per arm), "
                             f"got {tuple(initial_noise.shape)}")
        cond = self._condition(obs, origin, axes)  # once per chunk

        def step(x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
            pred = self.denoiser(x, t, cond)
            return clip_prediction(self.scheduler, pred, x, t, lambda x0: x0.clamp(-1, 1)) if c.clip_sample else pred

        x0 = initial_noise.flatten(2)
        traced = None
        if c.jit_inference and not torch.is_grad_enabled() and not (guide is not None and guide.needs_grad):
            traced = self._traces.get(f"denoise-{c.clip_sample}", self, step,
                                      (x0, torch.zeros(b, dtype=torch.long, device=x0.device), cond))

        def denoise(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            if traced is not None and x.shape == x0.shape and x.dtype == x0.dtype and t.shape == (b,):
                return traced(x, t, cond)
            return step(x, t, cond)

        if guide is not None:
            guide.check(b, c.horizon, c.n_arms)
            target = self._to_internal(guide.actions.to(x0), origin, axes).flatten(2)
            denoise = guide.denoiser(self.scheduler, denoise, target)
        x = self.scheduler.sample(denoise, x0, c.num_inference_steps, c.sampler, generator=generator)
        action = self._to_world(x.unflatten(2, (c.n_arms, INTERNAL_PER_ARM)), origin, axes)
        if not torch.isfinite(action).all():
            raise FloatingPointError(f"{self.name} produced NaN/inf actions; refusing to return them "
                                     f"(check the checkpoint)")
        return {"action": action}
