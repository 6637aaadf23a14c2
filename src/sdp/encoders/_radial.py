"""Radial functions of edge length: a Gaussian radial basis and the small MLP that turns it into per-edge weights.

Everything here is a function of invariants only (edge length in metres, degree-0 features of the two end points),
so it may modulate any equivariant map.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ._layer_norm import layer_norm

__all__ = ["GaussianRBF", "RadialMLP"]


class GaussianRBF(nn.Module):
    r"""Gaussians in log-distance: ``phi_i(d) = exp(-((log d - mu_i) / sigma)^2 / 2)``, ``mu_i`` evenly spaced on
    ``[log r_min, log r_max]``, ``sigma`` their spacing.

    Log spacing resolves every scale of a hierarchy (millimetre neighbours at the first level, metres at the origin
    convolution) with a few functions: ``n = 32`` on ``[5 mm, 2 m]`` steps by 21 %. Lengths outside the range decay
    smoothly to zero features. Shapes: ``d (...)`` metres (positive) -> ``(..., n)``.
    """

    def __init__(self, n: int, r_min: float, r_max: float):
        super().__init__()
        if n < 2 or not 0 < r_min < r_max:
            raise ValueError(f"GaussianRBF needs n >= 2 and 0 < r_min < r_max, got n={n}, range=({r_min}, {r_max})")
        self.n, self.r_min, self.r_max = n, float(r_min), float(r_max)
        lo, hi = math.log(r_min), math.log(r_max)
        self.sigma = (hi - lo) / (n - 1)
        # phi = exp(-(a log d - b_i)^2 / 2) with a = 1 / sigma, b_i = mu_i / sigma
        self.register_buffer("offsets", torch.linspace(lo, hi, n, dtype=torch.float64) / self.sigma, persistent=False)

    def extra_repr(self) -> str:
        return f"n={self.n}, range=({self.r_min}, {self.r_max}) m, log-spaced"

    def forward(self, d: torch.Tensor) -> torch.Tensor:
        z = torch.log(d)[..., None] / self.sigma - self.offsets.to(d.dtype)  # (..., n)
        # the exponent is floored at -60 (values below 1e-26 are noise): an unbounded one makes subnormal floats,
        # which are far slower to produce and to multiply on CPUs
        if d.requires_grad:
            return torch.exp((-0.5 * z.square()).clamp_min(-60.0))
        return z.square_().mul_(-0.5).clamp_min_(-60.0).exp_()  # same, in place (no graph to keep)


class RadialMLP(nn.Module):
    r"""Per-edge weights ``w = W_3 silu(W_2 silu(LN(W_1 phi(|r|) + U s_tgt + V s_src)))`` (one hidden size).

    ``s_tgt``, ``s_src`` are degree-0 features of the edge's target and source (invariant), projected per node before
    the gather, so their cost is per node, not per edge. The last layer starts at weights ``* 0.1`` and bias 1, so the
    weights start near 1 and do not shrink the messages at initialisation.

    Shapes: ``rbf (..., n_rbf)``, ``src_term``, ``tgt_term`` broadcastable to ``(..., hidden)`` ->
    ``(..., out_features)``.
    """

    def __init__(self, n_rbf: int, node_channels: int, hidden: int, out_features: int, use_target: bool = True):
        super().__init__()
        self.lin_rbf = nn.Linear(n_rbf, hidden)
        self.lin_src = nn.Linear(node_channels, hidden, bias=False)
        self.lin_tgt = nn.Linear(node_channels, hidden, bias=False) if use_target else None
        self.norm = nn.LayerNorm(hidden)
        self.lin_hidden = nn.Linear(hidden, hidden)
        self.lin_out = nn.Linear(hidden, out_features)
        with torch.no_grad():
            self.lin_out.weight.mul_(0.1)
            self.lin_out.bias.fill_(1.0)

    def node_terms(self, s_src: torch.Tensor, s_tgt: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Per-node projections: ``s_src (B, S, C) -> (B, S, hidden)``, ``s_tgt (B, T, C) -> (B, T, hidden)`` (or
        None)."""
        tgt = self.lin_tgt(s_tgt) if (self.lin_tgt is not None and s_tgt is not None) else None
        return self.lin_src(s_src), tgt

    def forward(self, rbf: torch.Tensor, src_term: torch.Tensor, tgt_term: torch.Tensor | None) -> torch.Tensor:
        h = self.lin_rbf(rbf) + src_term
        if tgt_term is not None:
            h = h + tgt_term
        h = nn.functional.silu(layer_norm(h, self.norm))
        h = nn.functional.silu(self.lin_hidden(h))
        return self.lin_out(h)
