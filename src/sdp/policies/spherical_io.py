"""Maps between the 13-number end-effector layout ``rho_ee = rho_1^4 + rho_0`` and spherical feature channels.

Per arm, ``[p, r0, r1, r2, g]`` becomes five channels: four degree-1 channels (position and the three rotation
columns, written straight into slots 1:4 because ``D^1(R) = R`` in e3nn's basis) and one degree-0 channel (gripper).
"""

from __future__ import annotations

import torch

from sdp.so3 import num_coeffs

__all__ = ["CHANNELS_PER_ARM", "pose_to_features", "features_to_pose"]

CHANNELS_PER_ARM = 5


def pose_to_features(x: torch.Tensor, lmax: int) -> torch.Tensor:
    """``x (..., A, 13)`` -> ``(..., 5 A, K)``: channels ``[p, r0, r1, r2]`` of arm 0, ..., then the ``A`` grippers."""
    if x.shape[-1] != 13:
        raise ValueError(f"expected the 13-number layout [p, r0, r1, r2, g] on the last axis, got {tuple(x.shape)}")
    a = x.shape[-2]
    vecs = x[..., :12].unflatten(-1, (4, 3)).flatten(-3, -2)  # (..., 4A, 3)
    out = x.new_zeros(*x.shape[:-2], 5 * a, num_coeffs(lmax))
    out[..., : 4 * a, 1:4] = vecs
    out[..., 4 * a:, 0] = x[..., 12]
    return out


def features_to_pose(f: torch.Tensor, arms: int) -> torch.Tensor:
    """Inverse layout of :func:`pose_to_features`: ``(..., 5 A, K)`` -> ``(..., A, 13)`` (reads degree 1 and
    degree 0)."""
    if f.shape[-2] != CHANNELS_PER_ARM * arms:
        raise ValueError(f"expected {CHANNELS_PER_ARM * arms} channels for {arms} arm(s), got shape {tuple(f.shape)}")
    vecs = f[..., : 4 * arms, 1:4].unflatten(-2, (arms, 4)).flatten(-2)  # (..., A, 12)
    grip = f[..., 4 * arms:, 0:1]  # (..., A, 1)
    return torch.cat([vecs, grip], dim=-1)
