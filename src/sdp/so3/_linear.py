"""Per-degree linear layer on spherical features (an e3nn ``o3.Linear`` restricted to ``C x (0..L)`` layouts)."""

from __future__ import annotations

import math

import torch
from torch import nn

from ._coeff_major import cached, degree_matmul
from ._layout import degree_of_coeff, num_coeffs

__all__ = ["SO3Linear"]


class SO3Linear(nn.Module):
    r"""Channel mixing within each degree: ``y_{o,l,m} = \sum_i W_l[o, i] x_{i,l,m} + [l = 0] b_o``.

    One weight matrix per degree, shared by the ``2l+1`` orders of that degree (Schur's lemma makes this the most
    general equivariant linear map between such layouts); bias on degree 0 only.

    Args:
        in_channels: ``C_in``.
        out_channels: ``C_out``.
        lmax: maximum degree ``L``.
        bias: add a learnable bias to degree 0.

    Shapes: ``x (..., C_in, K) -> (..., C_out, K)``, ``K = (L+1)**2``; :meth:`forward_cm` does the same on the
    coefficient-major layout ``(K, ..., C)`` (:mod:`sdp.so3._coeff_major`).
    """

    def __init__(self, in_channels: int, out_channels: int, lmax: int, bias: bool = True):
        super().__init__()
        self.in_channels, self.out_channels, self.lmax = in_channels, out_channels, lmax
        bound = 1.0 / math.sqrt(in_channels)
        self.weight = nn.Parameter(torch.empty(lmax + 1, out_channels, in_channels).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        self.register_buffer("degree_index", degree_of_coeff(lmax), persistent=False)

    def extra_repr(self) -> str:
        return (f"{self.in_channels}x(0..{self.lmax}) -> {self.out_channels}x(0..{self.lmax}), "
                f"bias={self.bias is not None}")

    def _check(self, x: torch.Tensor) -> None:
        if x.dim() < 2 or x.shape[-2] != self.in_channels or x.shape[-1] != num_coeffs(self.lmax):
            raise ValueError(
                f"SO3Linear expects (..., {self.in_channels}, {num_coeffs(self.lmax)}), got {tuple(x.shape)}"
            )

    def forward(self, x: torch.Tensor, with_bias: bool = True) -> torch.Tensor:
        """``(..., C_in, K) -> (..., C_out, K)``; ``with_bias=False`` skips the degree-0 bias (for split
        projections)."""
        self._check(x)
        xt = x.transpose(-1, -2)  # (..., K, C_in)
        # torch.split, not slicing: the backward is one concatenation instead of a zero-filled copy per degree
        blocks = torch.split(xt, [2 * l + 1 for l in range(self.lmax + 1)], dim=-2)
        outs = [b @ self.weight[l].t() for l, b in enumerate(blocks)]  # one GEMM per degree, no copy of the weights
        if with_bias and self.bias is not None:  # degree 0 only: on its own (..., 1, C_out) block, not the whole output
            outs[0] = outs[0] + self.bias
        return torch.cat(outs, dim=-2).transpose(-1, -2)  # (..., C_out, K)

    def matmul_weights(self) -> tuple[torch.Tensor, ...]:
        """Per-degree ``(C_in, C_out)`` matrices ``W_l^T`` (cached, contiguous, while autograd is not recording)."""
        return cached(self, "weight_t", lambda: tuple(self.weight.transpose(1, 2).unbind(0)), [self.weight])

    def forward_cm(self, z: torch.Tensor, with_bias: bool = True) -> torch.Tensor:
        """Coefficient-major ``(K, ..., C_in) -> (K, ..., C_out)``: one product per degree; equals :meth:`forward`."""
        k = num_coeffs(self.lmax)
        if z.dim() < 2 or z.shape[0] != k or z.shape[-1] != self.in_channels:
            raise ValueError(f"SO3Linear.forward_cm expects ({k}, ..., {self.in_channels}), got {tuple(z.shape)}")
        bias = self.bias if with_bias else None
        y = degree_matmul(z.reshape(k, -1, self.in_channels), self.matmul_weights(), bias)
        return y.view(*z.shape[:-1], self.out_channels)
