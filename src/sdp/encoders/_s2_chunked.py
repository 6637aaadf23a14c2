r"""The S2 grid activation, evaluated in cache-sized chunks and recomputed in the backward pass instead of stored.

Same function as :class:`sdp.so3.S2Activation` (``act(x @ A) @ B``) and :class:`sdp.so3.SeparableS2Activation` (degree 0
through ``act`` directly). The grid values ``(..., C, G)`` are ``G / K`` times larger than the features (``G = 200``,
``K = 9`` by default), so the plain path streams them through memory several times and keeps two copies for the
backward pass. Here they live only chunk by chunk (about a megabyte at a time) and the backward pass recomputes them,
so training stores only the input. :meth:`ChunkedS2Activation.forward_reference` is the plain path.
"""

from __future__ import annotations

import torch
from torch import nn

from sdp.so3 import ACTIVATIONS, num_coeffs, s2_grid_matrices

__all__ = ["ChunkedS2Activation"]


def _apply(x: torch.Tensor, A: torch.Tensor, B: torch.Tensor, act: nn.Module, separable: bool) -> torch.Tensor:
    """Rows ``x (M, K)`` -> ``(M, K)``."""
    y = act(x @ A) @ B  # (M, K) @ (K, G) -> (M, G) -> (M, K)
    if separable:
        y = torch.cat([act(x[:, :1]), y[:, 1:]], dim=1)
    return y


class _ChunkedS2(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, A, B, act, separable, rows):  # x (M, K)
        y = torch.empty_like(x)
        for i in range(0, x.shape[0], rows):
            y[i: i + rows] = _apply(x[i: i + rows], A, B, act, separable)
        ctx.save_for_backward(x, A, B)
        ctx.act, ctx.separable, ctx.rows = act, separable, rows
        return y

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy):
        x, A, B = ctx.saved_tensors
        gx = torch.empty_like(x)
        with torch.enable_grad():
            for i in range(0, x.shape[0], ctx.rows):
                xc = x[i: i + ctx.rows].detach().requires_grad_(True)
                yc = _apply(xc, A, B, ctx.act, ctx.separable)
                (gx[i: i + ctx.rows],) = torch.autograd.grad(yc, xc, gy[i: i + ctx.rows])
        return gx, None, None, None, None, None


class ChunkedS2Activation(nn.Module):
    """S2 activation (``separable=False``) or EquiformerV2's separable one, chunked; see the module docstring.

    Args:
        lmax: maximum degree ``L``.
        res: grid ``(res_beta, res_alpha)`` (see :func:`sdp.so3.s2_grid_matrices`).
        act: pointwise function name (``silu``, ``gelu``, ...).
        separable: degree 0 through ``act`` directly, degrees ``l > 0`` through the grid.
        chunk_values: grid values per chunk on the CPU (rows per chunk = ``chunk_values // G``; 64 times more on an
            accelerator).

    Shapes: ``x (..., C, K) -> (..., C, K)``.
    """

    def __init__(self, lmax: int, res: tuple[int, int] = (10, 20), act: str = "silu", separable: bool = False,
                 chunk_values: int = 1 << 18):
        super().__init__()
        if act not in ACTIVATIONS:
            raise ValueError(f"unknown activation {act!r}; choose one of {sorted(ACTIVATIONS)}")
        self.lmax, self.res, self.act_name, self.separable = lmax, tuple(res), act, separable
        self.act = ACTIVATIONS[act]()
        A, B = s2_grid_matrices(lmax, self.res)
        self.register_buffer("to_grid", A.float(), persistent=False)  # (K, G)
        self.register_buffer("from_grid", B.float(), persistent=False)  # (G, K)
        self.rows = max(1, chunk_values // A.shape[1])

    def extra_repr(self) -> str:
        return f"lmax={self.lmax}, res={self.res}, act={self.act_name}, separable={self.separable}, rows/chunk={self.rows}"

    def _mats(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if x.dtype == torch.float64:  # buffers are float32; use the float64 originals
            return s2_grid_matrices(self.lmax, self.res, torch.float64, x.device)
        return self.to_grid.to(x.dtype), self.from_grid.to(x.dtype)

    def _check(self, x: torch.Tensor) -> None:
        if x.shape[-1] != num_coeffs(self.lmax):
            raise ValueError(f"ChunkedS2Activation(lmax={self.lmax}) expects (..., C, {num_coeffs(self.lmax)}), got {tuple(x.shape)}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        A, B = self._mats(x)
        flat = x.reshape(-1, x.shape[-1])
        rows = self.rows if x.device.type == "cpu" else 64 * self.rows  # accelerators: fewer, larger launches
        return _ChunkedS2.apply(flat, A, B, self.act, self.separable, rows).view(x.shape)

    def forward_reference(self, x: torch.Tensor) -> torch.Tensor:
        """Plain, unchunked path (autograd stores the grid values); equals :meth:`forward`."""
        self._check(x)
        A, B = self._mats(x)
        return _apply(x.reshape(-1, x.shape[-1]), A, B, self.act, self.separable).view(x.shape)
