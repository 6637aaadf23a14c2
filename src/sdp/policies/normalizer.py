"""Named normalisation steps, fitted from data and saved with the policy (buffers).

Kinds (chosen per field by the policy):

- ``"isotropic"``: one scale for a whole vector field, no offset: ``x / s`` with ``s`` the largest vector norm seen.
  Commutes with rotations (DESIGN.md rule 1); use it for every 3-vector of an equivariant policy.
- ``"minmax"``: per-coordinate affine map of ``[min, max]`` to ``[-1, 1]`` (Diffusion Policy's normaliser); breaks
  rotation equivariance when applied to vectors, so only non-equivariant baselines and invariant scalars use it.
- ``"identity"``: unchanged (unit vectors such as rotation-matrix columns).
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["Normalizer"]

KINDS = ("isotropic", "minmax", "identity")


class Normalizer(nn.Module):
    """A set of named fields, each ``(kind, dim)``; ``fit`` from data, then ``normalize`` / ``unnormalize``.

    Args:
        fields: ``{name: (kind, dim)}``; data for ``name`` has shape ``(..., dim)``.
        eps: floor for scales, so constant data does not divide by zero.
    """

    def __init__(self, fields: dict[str, tuple[str, int]], eps: float = 1e-6):
        super().__init__()
        self.kinds = {}
        self.eps = eps
        for name, (kind, dim) in fields.items():
            if kind not in KINDS:
                raise ValueError(f"normaliser field {name!r}: unknown kind {kind!r}; choose one of {KINDS}")
            self.kinds[name] = (kind, dim)
            n = 1 if kind == "isotropic" else dim
            self.register_buffer(f"{name}__scale", torch.ones(n))
            self.register_buffer(f"{name}__offset", torch.zeros(n))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    def extra_repr(self) -> str:
        return ", ".join(f"{k}: {v[0]}({v[1]})" for k, v in self.kinds.items())

    def _params(self, name: str) -> tuple[torch.Tensor, torch.Tensor]:
        if name not in self.kinds:
            raise KeyError(f"normaliser has no field {name!r}; fields: {sorted(self.kinds)}")
        return getattr(self, f"{name}__scale"), getattr(self, f"{name}__offset")

    @torch.no_grad()
    def fit(self, data: dict[str, torch.Tensor]) -> None:
        """Fit every field from ``data[name] (..., dim)``; missing fields raise."""
        for name, (kind, dim) in self.kinds.items():
            if name not in data:
                raise KeyError(f"normaliser.fit: no data for field {name!r}")
            x = data[name].detach().to(torch.float64).reshape(-1, data[name].shape[-1])
            if x.shape[-1] != dim:
                raise ValueError(f"normaliser.fit: {name!r} expects last axis {dim}, got shape {tuple(data[name].shape)}")
            if not torch.isfinite(x).all():
                raise ValueError(f"normaliser.fit: {name!r} contains NaN or inf")
            scale, offset = self._params(name)
            if kind == "isotropic":
                scale.fill_(max(x.norm(dim=-1).max().item(), self.eps))
                offset.zero_()
            elif kind == "minmax":
                lo, hi = x.min(0).values, x.max(0).values
                scale.copy_(((hi - lo) / 2).clamp_min(self.eps))
                offset.copy_((hi + lo) / 2)
            else:
                scale.fill_(1.0)
                offset.zero_()
        self.fitted.fill_(True)

    def normalize(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """``(x - offset) / scale`` (isotropic: ``x / s``)."""
        scale, offset = self._params(name)
        return (x - offset.to(x.dtype)) / scale.to(x.dtype)

    def unnormalize(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`normalize`."""
        scale, offset = self._params(name)
        return x * scale.to(x.dtype) + offset.to(x.dtype)
