"""Reference implementation of SDP's loss and sampler: a test oracle, written as the definition.

The same policy (its weights, normaliser, frames and scheduler) with the encoder and the SDTU replaced by their plain
definitions (:func:`sdp.encoders.reference.spherical_encoder`, :func:`sdp.denoisers.reference.sdtu`): no trace, no
cached condition projection (the whole condition is projected in every residual block at every denoising step), no
coefficient-major layout. The policy never calls these; ``tests/test_performance_equivalence.py`` checks that
:meth:`SphericalDiffusionPolicy.compute_loss` and :meth:`~SphericalDiffusionPolicy.predict_action` equal them to float
precision, values and gradients.
"""

from __future__ import annotations

import functools

import torch

from sdp.denoisers.reference import sdtu
from sdp.encoders.reference import spherical_encoder

from .sdp import SphericalDiffusionPolicy
from .spherical_io import features_to_pose, pose_to_features

__all__ = ["compute_loss", "predict_action"]


def _scene(policy: SphericalDiffusionPolicy, can: dict[str, torch.Tensor]) -> torch.Tensor:
    """The scene condition ``(B, C_s, K)`` through the encoder's definition."""
    return policy._scene_condition(can, encode=functools.partial(spherical_encoder, policy.encoder))


def _denoise(policy: SphericalDiffusionPolicy, x: torch.Tensor, t: torch.Tensor, scene: torch.Tensor) -> torch.Tensor:
    """``x (B, H, A, 13)`` internal layout -> the SDTU's definition on the unprojected ``scene``, same layout."""
    f = sdtu(policy.denoiser, pose_to_features(x, policy.config.lmax), t, scene)
    return features_to_pose(f, policy.config.n_arms)


def compute_loss(policy: SphericalDiffusionPolicy, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """:meth:`SphericalDiffusionPolicy.compute_loss` (same random draws from the global generator, so the same
    noise and timesteps under the same seed)."""
    can, x0, noise, t, xt = policy._noised(batch)
    scene = policy.per_noise_sample(_scene(policy, can))
    pred = _denoise(policy, xt, t, scene)
    return policy.scheduler.loss(pred.to(x0.dtype), x0, noise, t, policy.config.loss_weighting)


@torch.no_grad()
def predict_action(policy: SphericalDiffusionPolicy, obs: dict[str, torch.Tensor],
                   initial_noise: torch.Tensor | None = None,
                   generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    """:meth:`SphericalDiffusionPolicy.predict_action` without a guide: ``{"action": (B, H, A, 13)}`` world."""
    can, initial_noise = policy._start(obs, initial_noise, generator)
    scene = _scene(policy, can)
    action = policy._finish(lambda x, t: _denoise(policy, x, t, scene), initial_noise, can, generator, None)
    return {"action": action}
