"""How observations, noise and actions transform under ``g = (R, t)``, and the whole-policy equivariance check.

Types for :func:`sdp.so3.testing.assert_equivariant`:

- ``point_cloud (..., N, 6)``: xyz rotated and translated, rgb unchanged;
- ``ee_pos`` points; ``ee_rot`` frames (``R @ M``); ``gripper`` invariant;
- world-frame actions ``(..., 13)``: position rotated and translated, rotation columns rotated, gripper invariant;
- internal (gripper-relative) noise ``(..., 13)``: the four 3-vectors rotated, nothing translated.
"""

from __future__ import annotations

import torch

from sdp.so3.testing import equivariance_error

__all__ = ["OBS_TYPES", "action_type", "noise_type", "policy_equivariance_error", "assert_policy_equivariant"]


def _point_cloud(x: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    return torch.cat([x[..., :3] @ R.T.to(x.dtype) + t.to(x.dtype), x[..., 3:]], dim=-1)


def _rotate_vectors13(x: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    v = x[..., :12].unflatten(-1, (4, 3)) @ R.T.to(x.dtype)
    return torch.cat([v.flatten(-2), x[..., 12:]], dim=-1)


def action_type(x: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """World-frame ``[p, r0, r1, r2, g]``: ``p -> R p + t``, ``r_i -> R r_i``."""
    y = _rotate_vectors13(x, R)
    return torch.cat([y[..., :3] + t.to(x.dtype), y[..., 3:]], dim=-1)


def noise_type(x: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Gripper-relative ``[p, r0, r1, r2, g]`` noise: every 3-vector rotated, no translation."""
    return _rotate_vectors13(x, R)


OBS_TYPES = {"point_cloud": _point_cloud, "ee_pos": "point", "ee_rot": "rot", "gripper": "scalar"}


def policy_equivariance_error(policy, obs: dict[str, torch.Tensor], noise: torch.Tensor, *, translate: bool = True,
                              rotate: bool = True, trials: int = 2, seed: int = 0) -> float:
    """Relative error of ``pi(g obs, g eps) - g pi(obs, eps)`` (DDIM must be deterministic: eta = 0).

    ``rotate=False`` checks translations alone (exact to float precision for a gripper-relative policy).
    """

    def predict(obs, noise):
        return policy.predict_action(obs, initial_noise=noise)["action"]

    errs = equivariance_error(predict, (obs, noise), (OBS_TYPES, noise_type), action_type,
                              translate=translate, rotate=rotate, trials=trials, seed=seed)
    return errs["output"]


def assert_policy_equivariant(policy, obs: dict[str, torch.Tensor], noise: torch.Tensor, tol: float, **kw) -> float:
    """Raise ``AssertionError`` when :func:`policy_equivariance_error` exceeds ``tol``; return the error."""
    err = policy_equivariance_error(policy, obs, noise, **kw)
    if not err <= tol:
        raise AssertionError(f"policy {getattr(policy, 'name', '?')!r} not equivariant: relative error {err:.3e} "
                             f"> {tol:.1e}")
    return err
