"""Mixing-channel temporal convolution on spherical features (the paper's SDTU convolution), and temporal resampling.

``h^o_{l,m,t} = sum_j sum_i h^i_{l,m,j} w^{i,o}_{l,j-t}``: one Conv1d kernel per degree ``l``, shared across the orders
``m`` of that degree, so it commutes with Wigner-D rotations; bias on degree 0 only.

Fast path (:meth:`~SphericalConv1d.forward_cm`, the SDTU's): on the coefficient-major layout ``(K, B, T, C)``
(:mod:`sdp.so3._coeff_major`) the time windows are unfolded once and each degree is one matrix product with its kernel
(no copy of the weights per order; a transposed convolution is a zero insertion followed by the same product with the
flipped kernel); on the CPU this beats a grouped convolution over the ``K`` coefficients at batch 1
(docs/performance.md).
:meth:`~SphericalConv1d.forward` (public layout): one native ``conv1d`` / ``conv_transpose1d`` per degree with the
orders folded into the batch. Reference path: the definition, one kernel tap at a time.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from ._coeff_major import cached, degree_matmul
from ._layout import num_coeffs

__all__ = ["SphericalConv1d", "SphericalDownsample1d", "SphericalUpsample1d"]


class SphericalConv1d(nn.Module):
    """Per-degree temporal convolution of spherical features over the time axis.

    Args:
        in_channels, out_channels: ``C_in``, ``C_out``.
        lmax: maximum degree ``L``.
        kernel_size, stride, padding: as in ``nn.Conv1d`` (``padding=None`` gives ``kernel_size // 2``).
        transposed: use a transposed convolution (for temporal up-sampling); ``output_padding`` as in PyTorch.
        bias: learnable bias on degree 0.

    Shapes: ``x (B, T, C_in, K) -> (B, T', C_out, K)``; ``T'`` follows PyTorch's Conv1d / ConvTranspose1d formulas.
    :meth:`forward_cm`: coefficient-major ``(K, B, T, C_in) -> (K, B, T', C_out)``.
    """

    def __init__(self, in_channels: int, out_channels: int, lmax: int, kernel_size: int = 5, stride: int = 1,
                 padding: int | None = None, transposed: bool = False, output_padding: int = 0, bias: bool = True):
        super().__init__()
        self.in_channels, self.out_channels, self.lmax = in_channels, out_channels, lmax
        self.kernel_size, self.stride = kernel_size, stride
        self.padding = kernel_size // 2 if padding is None else padding
        self.transposed, self.output_padding = transposed, output_padding
        fan_in = (out_channels if transposed else in_channels) * kernel_size
        bound = 1.0 / math.sqrt(fan_in)
        shape = (in_channels, out_channels, kernel_size) if transposed else (out_channels, in_channels, kernel_size)
        self.weight = nn.Parameter(torch.empty(lmax + 1, *shape).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(out_channels).uniform_(-bound, bound)) if bias else None

    def extra_repr(self) -> str:
        kind = "transposed, " if self.transposed else ""
        return (f"{self.in_channels}x(0..{self.lmax}) -> {self.out_channels}x(0..{self.lmax}), {kind}"
                f"kernel={self.kernel_size}, stride={self.stride}, padding={self.padding}")

    def _check(self, x: torch.Tensor) -> None:
        if x.dim() != 4 or x.shape[-2:] != (self.in_channels, num_coeffs(self.lmax)):
            raise ValueError(
                f"SphericalConv1d expects (B, T, {self.in_channels}, {num_coeffs(self.lmax)}), got {tuple(x.shape)}"
            )

    def _conv(self, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        if self.transposed:
            return F.conv_transpose1d(x, w, None, self.stride, self.padding, self.output_padding)
        return F.conv1d(x, w, None, self.stride, self.padding)

    def _correlation_weights(self) -> list[torch.Tensor]:
        """Per-degree kernels as ``(C_in * kernel, C_out)`` matrices of a plain correlation (flipped if transposed)."""
        if self.transposed:  # conv_transpose == zero insertion + correlation with the flipped, transposed kernel
            w = self.weight.flip(-1).transpose(1, 2)  # (L+1, C_out, C_in, ks)
        else:
            w = self.weight
        return [w[l].flatten(1).t() for l in range(self.lmax + 1)]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, T, C_in, K) -> (B, T', C_out, K)``: one native (transposed) convolution per degree with the orders
        folded into the batch. In this layout that is the fastest path on the CPU at the SDTU's sizes (``bench_so3.py``;
        an unfold + GEMM version was slower in backward, docs/performance.md); the SDTU itself runs
        :meth:`forward_cm`."""
        self._check(x)
        b, t, c, _ = x.shape
        blocks, sizes = [], [2 * l + 1 for l in range(self.lmax + 1)]
        for l, (n, xl) in enumerate(zip(sizes, torch.split(x, sizes, dim=-1))):  # xl (B, T, C, 2l+1)
            xl = xl.permute(0, 3, 2, 1).reshape(b * n, c, t)
            yl = self._conv(xl, self.weight[l])  # (B*n, C_out, T')
            blocks.append(yl.reshape(b, n, self.out_channels, -1).permute(0, 3, 2, 1))
        if self.bias is not None:
            blocks[0] = blocks[0] + self.bias[:, None]  # degree 0 only
        return torch.cat(blocks, dim=-1)

    def forward_cm(self, z: torch.Tensor) -> torch.Tensor:
        """Coefficient-major ``z (K, B, T, C_in) -> (K, B, T', C_out)``; equals :meth:`forward` in the other layout.

        Pad (and zero-insert, if transposed) the time axis, unfold the windows into ``(K, B T', C_in ks)`` rows (the
        only copy), then one product per degree with the cached ``(C_in ks, C_out)`` kernels and the bias fused into
        degree 0.
        """
        k, ks = num_coeffs(self.lmax), self.kernel_size
        if z.dim() != 4 or z.shape[0] != k or z.shape[-1] != self.in_channels:
            raise ValueError(f"SphericalConv1d.forward_cm expects ({k}, B, T, {self.in_channels}), "
                             f"got {tuple(z.shape)}")
        if self.transposed:
            _, b, t, c = z.shape
            if self.stride > 1:  # insert stride-1 zeros between time steps
                zi = z.new_zeros(k, b, t, self.stride, c)
                zi[:, :, :, 0] = z
                z = zi.flatten(2, 3)[:, :, : (t - 1) * self.stride + 1]
            lo = ks - 1 - self.padding
            zp, stride = F.pad(z, (0, 0, lo, lo + self.output_padding)), 1
        else:
            zp = F.pad(z, (0, 0, self.padding, self.padding)) if self.padding else z
            stride = self.stride
        win = zp.unfold(2, ks, stride)  # (K, B, T', C_in, ks), a view
        b, tp = win.shape[1:3]
        cols = win.reshape(k, b * tp, self.in_channels * ks)  # im2col rows, (C_in, ks) flattened as the kernels are
        weights = cached(self, "correlation", lambda: tuple(self._correlation_weights()), [self.weight])
        return degree_matmul(cols, weights, self.bias).view(k, b, tp, self.out_channels)


class SphericalDownsample1d(SphericalConv1d):
    """Halve the time axis: per-degree convolution with kernel 3, stride 2, padding 1.
    ``(B, T, C, K) -> (B, ceil(T/2), C, K)``."""

    def __init__(self, channels: int, lmax: int):
        super().__init__(channels, channels, lmax, kernel_size=3, stride=2, padding=1)


class SphericalUpsample1d(SphericalConv1d):
    """Double the time axis: per-degree transposed convolution with kernel 4, stride 2, padding 1. ``T -> 2T``."""

    def __init__(self, channels: int, lmax: int):
        super().__init__(channels, channels, lmax, kernel_size=4, stride=2, padding=1, transposed=True)
