"""Named normalisation steps, fitted from data and saved with the policy (buffers).

Kinds (chosen per field by the policy):

- ``"isotropic"``: one scale for a whole vector field, no offset: ``x / s``. Commutes with rotations (docs/design.md
  rule 1); use it for every 3-vector of an equivariant policy. ``s`` is a rotation-invariant statistic of the vector
  norms (the field's third entry): ``"max"`` (the largest norm: normalised vectors lie in the unit ball) or ``"rms"``
  (the root mean square norm: normalised vectors have unit mean square norm, like unit-variance data in every direction
  at once, which is the scale the diffusion noise is drawn at).
- ``"minmax"``: per-coordinate affine map of ``[min, max]`` to ``[-1, 1]`` (Diffusion Policy's normaliser); breaks
  rotation equivariance when applied to vectors, so only non-equivariant baselines and invariant scalars use it.
- ``"identity"``: unchanged (unit vectors such as rotation-matrix columns).
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["Normalizer"]

KINDS = ("isotropic", "minmax", "identity")
STATISTICS = ("max", "rms")


class Normalizer(nn.Module):
    """A set of named fields, each ``(kind, dim)`` or ``("isotropic", dim, statistic)``; ``fit`` from data, then
    ``normalize`` / ``unnormalize``.

    Every field also records ``bound``: the largest norm of a normalised vector seen in the data (isotropic fields; 1
    for ``"max"``) or the largest absolute normalised coordinate (the others; 1 for ``"minmax"``), so that samplers can
    clip to the range of the data (:meth:`bound`).

    Args:
        fields: ``{name: (kind, dim[, statistic])}``; data for ``name`` has shape ``(..., dim)``; ``statistic``
            (isotropic fields only, default ``"max"``) is one of :data:`STATISTICS`.
        eps: floor for scales, so constant data does not divide by zero.
    """

    def __init__(self, fields: dict[str, tuple[str, int]], eps: float = 1e-6):
        super().__init__()
        self.kinds = {}
        self.eps = eps
        self.statistics = {}
        for name, spec in fields.items():
            kind, dim, *rest = spec
            if kind not in KINDS:
                raise ValueError(f"normaliser field {name!r}: unknown kind {kind!r}; choose one of {KINDS}")
            statistic = rest[0] if rest else "max"
            if statistic not in STATISTICS or (rest and kind != "isotropic") or len(rest) > 1:
                raise ValueError(f"normaliser field {name!r}: {spec!r}; a statistic ({STATISTICS}) is only for "
                                 f"isotropic fields, as their third entry")
            self.kinds[name] = (kind, dim)
            self.statistics[name] = statistic
            n = 1 if kind == "isotropic" else dim
            self.register_buffer(f"{name}__scale", torch.ones(n))
            self.register_buffer(f"{name}__offset", torch.zeros(n))
            self.register_buffer(f"{name}__bound", torch.ones(()))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # policies saved before bounds were recorded: their fields were "max" / "minmax" / "identity", bound 1
        for name in self.kinds:
            state_dict.setdefault(f"{prefix}{name}__bound", torch.ones(()))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def extra_repr(self) -> str:
        return ", ".join(f"{k}: {v[0]}({v[1]}{', ' + self.statistics[k] if v[0] == 'isotropic' else ''})"
                         for k, v in self.kinds.items())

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
                raise ValueError(f"normaliser.fit: {name!r} expects last axis {dim}, "
                                 f"got shape {tuple(data[name].shape)}")
            if not torch.isfinite(x).all():
                raise ValueError(f"normaliser.fit: {name!r} contains NaN or inf")
            scale, offset = self._params(name)
            bound = getattr(self, f"{name}__bound")
            if kind == "isotropic":
                norms = x.norm(dim=-1)
                stat = norms.max() if self.statistics[name] == "max" else norms.square().mean().sqrt()
                scale.fill_(max(stat.item(), self.eps))
                offset.zero_()
                bound.fill_(norms.max().item() / scale.item())
            elif kind == "minmax":
                lo, hi = x.min(0).values, x.max(0).values
                scale.copy_(((hi - lo) / 2).clamp_min(self.eps))
                offset.copy_((hi + lo) / 2)
                bound.fill_(((x - offset) / scale).abs().max().item())
            else:
                scale.fill_(1.0)
                offset.zero_()
                bound.fill_(x.abs().max().item())
        self.fitted.fill_(True)

    def bound(self, name: str) -> float:
        """Largest normalised norm (isotropic) or absolute coordinate (other kinds) of the fitted data."""
        self._params(name)
        return float(getattr(self, f"{name}__bound"))

    def normalize(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """``(x - offset) / scale`` (isotropic: ``x / s``)."""
        scale, offset = self._params(name)
        return (x - offset.to(x.dtype)) / scale.to(x.dtype)

    def unnormalize(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`normalize`."""
        scale, offset = self._params(name)
        return x * scale.to(x.dtype) + offset.to(x.dtype)
