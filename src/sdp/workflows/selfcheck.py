"""Equivariance self-check: every spherical layer (and, when available, the whole policy) under random rotations.

Used by ``sdp selfcheck``; returns plain rows so that callers decide how to print them.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sdp import so3
from sdp.so3.testing import default_tolerance, equivariance_error

__all__ = ["CheckRow", "so3_layer_checks", "format_table"]


@dataclass
class CheckRow:
    name: str
    error: float
    tolerance: float
    exact: bool

    @property
    def ok(self) -> bool:
        return self.error <= self.tolerance


def so3_layer_checks(lmax: int = 2, channels: int = 16, seed: int = 0,
                     s2_grids: tuple[tuple[int, int], ...] = ((8, 16), (12, 24), (16, 32), (20, 40))) -> list[CheckRow]:
    """Relative equivariance error of every ``sdp.so3`` layer in float64 (random inputs, 3 random rotations)."""
    torch.manual_seed(seed)
    d = torch.float64
    k = so3.num_coeffs(lmax)
    x = torch.randn(4, 16, channels, k, dtype=d)  # (B, T, C, K)
    c = torch.randn(4, 1, channels, k, dtype=d)
    exact = default_tolerance(d)
    layers = {
        "SO3Linear": (so3.SO3Linear(channels, channels, lmax).double(), (x,), ("sph",)),
        "SO3RMSNorm": (so3.SO3RMSNorm(channels, lmax).double(), (x,), ("sph",)),
        "GatedActivation": (so3.GatedActivation(channels, lmax).double(), (x,), ("sph",)),
        "SphericalFiLM": (so3.SphericalFiLM(channels, channels, lmax).double(), (x, c), ("sph", "sph")),
        "SphericalConv1d(k=5)": (so3.SphericalConv1d(channels, channels, lmax).double(), (x,), ("sph",)),
        "SphericalDownsample1d": (so3.SphericalDownsample1d(channels, lmax).double(), (x,), ("sph",)),
        "SphericalUpsample1d": (so3.SphericalUpsample1d(channels, lmax).double(), (x,), ("sph",)),
    }
    rows = []
    for name, (m, args, types) in layers.items():
        err = equivariance_error(m, args, types, "sph", seed=seed)["output"]
        rows.append(CheckRow(name, err, exact, True))
    for res in s2_grids:
        err = equivariance_error(so3.S2Activation(lmax, res), (x,), ("sph",), "sph", seed=seed)["output"]
        rows.append(CheckRow(f"S2Activation res={res}", err, 1.0, False))
    return rows


def format_table(rows: list[CheckRow]) -> str:
    """Fixed-width table: name, relative error, tolerance, status (approximate layers are reported, not judged)."""
    width = max(len(r.name) for r in rows)
    lines = [f"{'layer':<{width}}  {'rel. error':>10}  {'tolerance':>9}  status", "-" * (width + 32)]
    for r in rows:
        status = ("ok" if r.ok else "FAIL") if r.exact else "approx."
        tol = f"{r.tolerance:9.0e}" if r.exact else f"{'-':>9}"
        lines.append(f"{r.name:<{width}}  {r.error:10.2e}  {tol}  {status}")
    return "\n".join(lines)
