"""Sinusoidal embedding of the diffusion step, placed on degree 0 (the step is a rotation-invariant scalar)."""

from __future__ import annotations

import math

import torch
from torch import nn

from ._layout import num_coeffs

__all__ = ["sinusoidal_embedding", "TimestepEmbedding"]


def sinusoidal_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """Transformer-style embedding ``[sin(t f_i), cos(t f_i)]``: ``t (B,)`` -> ``(B, dim)``; ``dim`` must be even."""
    if dim % 2:
        raise ValueError(f"sinusoidal embedding dim must be even, got {dim}")
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float64, device=t.device)
                      / max(half - 1, 1))
    args = t.to(torch.float64)[:, None] * freqs[None, :]
    dtype = t.dtype if t.is_floating_point() else torch.get_default_dtype()
    return torch.cat([args.sin(), args.cos()], dim=-1).to(dtype)


class TimestepEmbedding(nn.Module):
    """Diffusion-step embedding as degree-0 spherical channels: sinusoid -> Linear -> Mish -> Linear (as Diffusion
    Policy).

    Args:
        dim: output channels ``C_t`` (and sinusoid size).
        lmax: degree of the output layout; degrees ``l > 0`` are zero.

    Shapes: ``t (B,)`` integer or float steps -> ``(B, C_t, K)``.
    """

    def __init__(self, dim: int, lmax: int):
        super().__init__()
        self.dim, self.lmax = dim, lmax
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.Mish(), nn.Linear(4 * dim, dim))

    def embed(self, t: torch.Tensor) -> torch.Tensor:
        """The degree-0 values alone: ``t (B,) -> (B, C_t)``."""
        if t.dim() != 1:
            raise ValueError(f"timesteps must have shape (B,), got {tuple(t.shape)}")
        return self.mlp(sinusoidal_embedding(t, self.dim).to(self.mlp[0].weight.dtype))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        e = self.embed(t)  # (B, C_t)
        out = e.new_zeros(*e.shape, num_coeffs(self.lmax))
        out[..., 0] = e
        return out
