"""Real-time chunking: sample the next chunk consistently with the actions already committed.

While a chunk is being computed the robot goes on executing the previous one, so the first actions of the new chunk are
already decided when it arrives. Real-time chunking (Black, Galliker and Levine, 2025) treats this as inpainting: at
every denoising step the clean-sample estimate ``x0`` is pulled towards the previous plan ``y`` on a soft mask ``W``
over the chunk's steps (1 where the actions will surely execute, decaying over the rest of the overlap, 0 after it),
with no retraining. Two ways of pulling are offered (``method``):

- ``"guided"`` (the published method): pseudo-inverse guidance (Song et al. 2023, PiGDM) in the DDIM parametrisation.
  With ``e = W * (y - x0(x_t))`` and ``g = (d x0 / d x_t)^T e`` (one vector-Jacobian product through the denoiser),
  Tweedie's formula with the guided score ``grad log p(y | x_t) = g / r_t^2``, ``r_t^2 = 1 - abar_t``, gives
  ``x0' = x0 + lambda_t g`` with ``lambda_t = min(max_weight, 1 / sqrt(abar_t))``; ``max_weight`` is the paper's
  guidance clip ``beta`` (5 there). At the clean end ``lambda_t g -> e``: replacement of the committed part.
- ``"replace"``: ``x0' = x0 + e`` at every step: inpainting of the clean-sample estimate without the Jacobian (no
  backward pass, so the cost of a plain chunk).

Frames: the plan is given in the world frame ``(B, H, A, 13)`` and the policy turns it into its internal layout like a
training target. Equivariance: ``W`` weights whole time steps (every component of a step alike), so ``e`` rotates with
the scene; the vector-Jacobian product of an equivariant denoiser with an equivariant covector is equivariant, and
``lambda_t`` is a scalar. An equivariant policy stays equivariant with either method (tests/policies/test_guidance.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from sdp_client.chunking import soft_mask

from .diffusion import NoiseScheduler

__all__ = ["PrefixGuide", "GUIDE_METHODS", "prefix_weights", "guided_denoiser"]

GUIDE_METHODS = ("guided", "replace")


def prefix_weights(horizon: int, frozen: int, overlap: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """The soft mask ``(horizon,)`` of real-time chunking (:func:`sdp_client.chunking.soft_mask`): 1 on the first
    ``frozen`` steps, an exponential decay over ``frozen .. overlap - 1`` (the rest of the previous plan), 0 after."""
    return torch.from_numpy(soft_mask(horizon, frozen, overlap)).to(dtype)


@dataclass(frozen=True)
class PrefixGuide:
    """What the next chunk should agree with.

    Attributes:
        actions: ``(B, H, A, 13)`` world frame: the previous plan aligned with the new chunk's steps (index ``To - 1``
            is the action for the observation's step; steps without a plan may hold anything, their weight is 0).
        weights: ``(H,)`` or ``(B, H)`` in ``[0, 1]`` (:func:`prefix_weights`).
        method: ``"guided"`` or ``"replace"`` (module docstring).
        max_weight: the guidance clip ``beta`` of ``"guided"``.
    """

    actions: torch.Tensor
    weights: torch.Tensor
    method: str = "guided"
    max_weight: float = 5.0

    def check(self, batch: int, horizon: int, n_arms: int) -> None:
        """Raise a ValueError naming the field when a shape or value does not fit a policy's chunk."""
        want = (batch, horizon, n_arms, 13)
        if tuple(self.actions.shape) != want:
            raise ValueError(f"guide.actions must have shape {want} (world frame), got {tuple(self.actions.shape)}")
        if tuple(self.weights.shape) not in ((horizon,), (batch, horizon)):
            raise ValueError(f"guide.weights must have shape ({horizon},) or ({batch}, {horizon}), "
                             f"got {tuple(self.weights.shape)}")
        if not bool(torch.isfinite(self.actions).all()):
            raise ValueError("guide.actions must be finite")
        if not bool(((self.weights >= 0) & (self.weights <= 1)).all()):
            raise ValueError("guide.weights must lie in [0, 1]")
        if self.method not in GUIDE_METHODS:
            raise ValueError(f"guide.method must be one of {GUIDE_METHODS}, got {self.method!r}")
        if not (math.isfinite(self.max_weight) and self.max_weight > 0):
            raise ValueError(f"guide.max_weight must be a positive number, got {self.max_weight!r}")

    def denoiser(self, scheduler: NoiseScheduler, denoise: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
                 target: torch.Tensor) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
        """:func:`guided_denoiser` of this guide, ``target``: :attr:`actions` in the policy's internal layout."""
        return guided_denoiser(scheduler, denoise, target, self.weights, self.method, self.max_weight)

    @property
    def needs_grad(self) -> bool:
        """Whether sampling needs autograd through the denoiser (no inference mode, no frozen traces)."""
        return self.method == "guided"


def guided_denoiser(scheduler: NoiseScheduler, denoise: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
                    target: torch.Tensor, weights: torch.Tensor, method: str = "guided",
                    max_weight: float = 5.0) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """``denoise(x, t)`` with every prediction replaced by the one whose clean-sample estimate is pulled towards
    ``target`` (module docstring); a drop-in ``denoise`` for :meth:`NoiseScheduler.sample`.

    ``target`` is in the layout of ``x (B, H, ...)``; ``weights (H,)`` or ``(B, H)`` broadcast over the rest."""
    w = weights.to(dtype=target.dtype, device=target.device)
    w = w.reshape(*((1,) if w.dim() == 1 else ()), *w.shape, *([1] * (target.dim() - 2)))

    def pulled(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        if method == "replace":
            pred = denoise(x, t)
            x0 = scheduler.clean_estimate(pred, x, t)
            return scheduler.prediction_from_clean(x0 + w * (target - x0), x, t)
        with torch.enable_grad():
            xg = x.detach().requires_grad_(True)
            x0 = scheduler.clean_estimate(denoise(xg, t), xg, t)
            e = w * (target - x0.detach())
            (g,) = torch.autograd.grad(x0, xg, grad_outputs=e)
        lam = scheduler.signal_level(t, x).rsqrt().clamp(max=max_weight)
        return scheduler.prediction_from_clean(x0.detach() + lam * g, x, t)

    return pulled
