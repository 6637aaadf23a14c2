"""Layer normalisation over a few features per row (the per-edge radial MLPs and attention logits), for training.

PyTorch's fused layer-norm backward is slow on rows of 4 or 8 features (hundreds of thousands of edges times heads),
and slower still with two threads than with one. :func:`layer_norm` runs such small rows through
:class:`_SmallRowsLayerNorm`, whose backward is the closed form in a handful of whole-tensor operations; wider rows
(where PyTorch's kernel is the faster one), and calls without a graph, use :func:`torch.nn.functional.layer_norm`.
Same function either way (checked with ``gradcheck`` in the tests). Timings: docs/performance.md.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["layer_norm", "SMALL_ROWS"]

SMALL_ROWS = 8
"""Rows up to this many features take the closed-form path while autograd records."""


class _SmallRowsLayerNorm(torch.autograd.Function):
    r"""``y = w (x - mu) / sqrt(var + eps) + b`` over the last axis; backward
    ``gx = rstd (g - mean(g) - x_hat mean(g x_hat))`` with ``g = gy w``."""

    @staticmethod
    def forward(ctx, x, weight, bias, eps):  # x (..., D); weight, bias (D,)
        xc = x - x.mean(-1, keepdim=True)
        rstd = xc.square().mean(-1, keepdim=True).add_(eps).rsqrt_()
        xhat = xc.mul_(rstd)
        ctx.save_for_backward(xhat, rstd, weight)
        return torch.addcmul(bias, xhat, weight)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy):
        xhat, rstd, weight = ctx.saved_tensors
        d = xhat.shape[-1]
        gw = (gy * xhat).reshape(-1, d).sum(0) if ctx.needs_input_grad[1] else None
        gb = gy.reshape(-1, d).sum(0) if ctx.needs_input_grad[2] else None
        gx = None
        if ctx.needs_input_grad[0]:
            g = gy * weight
            gx = g.sub_(g.mean(-1, keepdim=True)).sub_(xhat * (g * xhat).mean(-1, keepdim=True)).mul_(rstd)
        return gx, gw, gb, None


def layer_norm(x: torch.Tensor, norm: nn.LayerNorm) -> torch.Tensor:
    """``norm(x)`` for an affine :class:`torch.nn.LayerNorm` over the last axis; small rows in training through the
    closed-form backward (module docstring)."""
    d = x.shape[-1]
    if torch.is_autocast_enabled(x.device.type) and x.dtype in (torch.float16, torch.bfloat16):
        x = x.float()  # under autocast a layer norm runs in float32, as autocast runs its own (sdp.so3._autocast)
    recording = torch.is_grad_enabled() and (x.requires_grad or norm.weight.requires_grad)
    recording = recording and not torch.compiler.is_compiling()  # a compiler derives its own backward
    if (recording and d <= SMALL_ROWS and norm.weight is not None and norm.bias is not None
            and norm.normalized_shape == (d,)):
        return _SmallRowsLayerNorm.apply(x, norm.weight, norm.bias, norm.eps)
    return F.layer_norm(x, norm.normalized_shape, norm.weight, norm.bias, norm.eps)
