"""Reference implementations of the spherical layers: test oracles, written as the definitions.

Each function takes a layer and its input in the public layout ``(..., C, K)`` and computes what the layer's
``forward`` (and ``forward_cm``) must equal to float precision, by the plainest route: weights gathered per
coefficient, a temporal convolution one kernel tap at a time, the S2 grid without chunks or a custom backward. The
layers never call these; tests (tests/so3) compare the fast paths with them, values and gradients.
"""

from __future__ import annotations

import torch

from ._activation import S2Activation, _grid_apply
from ._layout import degree_of_coeff
from ._linear import SO3Linear
from ._temporal import SphericalConv1d

__all__ = ["s2_activation", "so3_linear", "spherical_conv1d"]


def so3_linear(layer: SO3Linear, x: torch.Tensor) -> torch.Tensor:
    """:class:`SO3Linear`: ``x (..., C_in, K) -> (..., C_out, K)``, the weights gathered per coefficient and one
    einsum, the bias added to degree 0."""
    layer._check(x)
    w = layer.weight[layer.degree_index]  # (K, C_out, C_in)
    y = torch.einsum("...ik,koi->...ok", x, w)  # (..., C_in, K) x (K, C_out, C_in) -> (..., C_out, K)
    if layer.bias is not None:
        y = y.clone()
        y[..., 0] = y[..., 0] + layer.bias
    return y


def spherical_conv1d(layer: SphericalConv1d, x: torch.Tensor) -> torch.Tensor:
    """:class:`SphericalConv1d`: ``x (B, T, C_in, K) -> (B, T', C_out, K)`` tap by tap: ``y[t'] = sum_j
    x[t' s + j - p] W_l[:, :, j]`` for a convolution, and for a transposed one every input step scattered to
    ``y[t s + j - p] += x[t] W_l[:, :, j]``."""
    layer._check(x)
    b, t, _, k = x.shape
    ks, s, p = layer.kernel_size, layer.stride, layer.padding
    # per coefficient: (K, C_out, C_in, ks) or (K, C_in, C_out, ks)
    w = layer.weight[degree_of_coeff(layer.lmax, x.device)]
    if layer.transposed:
        t_out = (t - 1) * s - 2 * p + ks + layer.output_padding
        full = x.new_zeros(b, (t - 1) * s + ks + layer.output_padding, layer.out_channels, k)  # before cropping p
        for j in range(ks):
            contrib = torch.einsum("btik,kio->btok", x, w[..., j])  # (B, T, C_out, K)
            full[:, j: j + (t - 1) * s + 1: s] += contrib
        y = full[:, p: p + t_out]
    else:
        t_out = (t + 2 * p - ks) // s + 1
        xp = torch.nn.functional.pad(x, (0, 0, 0, 0, p, p))
        y = x.new_zeros(b, t_out, layer.out_channels, k)
        for j in range(ks):
            y = y + torch.einsum("btik,koi->btok", xp[:, j: j + (t_out - 1) * s + 1: s], w[..., j])
    if layer.bias is not None:
        y = y.clone()
        y[..., 0] += layer.bias
    return y


def s2_activation(layer: S2Activation, x: torch.Tensor) -> torch.Tensor:
    """:class:`S2Activation` (and the separable one without ``scalars``): ``x (..., C, K) -> (..., C, K)``, to the
    grid and back in one product each, unchunked (autograd keeps the grid values)."""
    layer._check(x)
    A, B = layer._mats(x.dtype, x.device)
    return _grid_apply(x.reshape(-1, x.shape[-1]), A, B, layer.act, layer.separable).view(x.shape)
