r"""SO(2)-linear maps in the edge frame: the linear maps that commute with rotations about e3nn's polar axis ``y``.

A rotation by ``t`` about ``y`` acts on every degree-``l`` block so that the pair of orders ``(-m, +m)`` (indices
``l - m, l + m`` of the block) turns as ``[[cos mt, sin mt], [-sin mt, cos mt]]``, the same for every ``l``, and
``m = 0`` stays fixed. The maps that commute with all such rotations therefore mix, for each order ``m``, the
coefficients of all degrees ``l >= |m|`` (and all channels):

- ``m = 0``: any matrix ``W_0``;
- ``m > 0``: ``y_{-m} = W_1 x_{-m} - W_2 x_{+m}``, ``y_{+m} = W_2 x_{-m} + W_1 x_{+m}`` (complex multiplication, which
  commutes with the rotation of the pair).

Orders ``|m| > mmax`` are dropped. This is the eSCN / EquiformerV2 SO(2) convolution; composed with the Wigner-D
rotation of an edge onto ``y`` it equals a full tensor-product convolution with the edge direction.

**Packed layout.** The fast path works on edge-frame features ``(E, K', C)`` whose coefficient axis is ordered by order
(see :func:`m_major_index`): ``m = 0`` (``l = 0..L``), then for ``m = 1..mmax`` the ``-m`` coefficients (``l = m..L``)
followed by the ``+m`` ones. Every order's block is then a contiguous slab, so each ``m`` costs one matrix product over
all edges.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from sdp.so3._cache import constant_cache

__all__ = ["SO2Linear", "m_major_index", "m_major_order", "packed_degrees"]


@constant_cache
def m_major_order(lmax: int, mmax: int) -> tuple[int, ...]:
    """For every packed position, its index in the standard ``l*l + l + m`` layout (:func:`m_major_index` as a
    tuple)."""
    idx = [l * l + l for l in range(lmax + 1)]
    for m in range(1, mmax + 1):
        idx += [l * l + l - m for l in range(m, lmax + 1)]
        idx += [l * l + l + m for l in range(m, lmax + 1)]
    return tuple(idx)


def m_major_index(lmax: int, mmax: int, device: torch.device | None = None) -> torch.Tensor:
    """``(K',)`` long: for every packed position, its index in the standard ``l*l + l + m`` layout
    (``K' <= (L+1)**2``)."""
    return torch.tensor(m_major_order(lmax, mmax), dtype=torch.long, device=device)


def packed_degrees(lmax: int, mmax: int) -> torch.Tensor:
    """``(K',)`` long: the degree ``l`` of every packed coefficient."""
    return torch.tensor([int(math.isqrt(i)) for i in m_major_order(lmax, mmax)], dtype=torch.long)


class SO2Linear(nn.Module):
    r"""SO(2)-equivariant linear map on edge-frame features, optionally modulated per edge by radial weights.

    Args:
        in_channels: ``C_in``.
        out_channels: ``C_out``.
        lmax: maximum degree ``L``.
        mmax: maximum order kept (``<= L``).
        extra_m0: extra invariant outputs computed from the ``m = 0`` inputs (attention logits, gates), returned apart.
        bias: bias on the degree-0 output and on the extra outputs (never on ``l > 0``).

    ``forward(x, rad=None)``: ``x (E, K', C_in)`` packed (see module docstring), ``rad (E, radial_size)`` multiplies the
    inputs of every order block elementwise (shared by ``+m`` and ``-m``), i.e. ``W(|r|) = W diag(rad(|r|))``.
    Returns ``y (E, K', C_out)`` packed and ``extra (E, extra_m0)``.
    """

    def __init__(self, in_channels: int, out_channels: int, lmax: int, mmax: int | None = None, extra_m0: int = 0,
                 bias: bool = True):
        super().__init__()
        mmax = lmax if mmax is None else mmax
        if not 0 <= mmax <= lmax:
            raise ValueError(f"need 0 <= mmax <= lmax, got mmax={mmax}, lmax={lmax}")
        self.in_channels, self.out_channels, self.lmax = in_channels, out_channels, lmax
        self.mmax, self.extra_m0 = mmax, extra_m0
        n0 = lmax + 1
        # m = 0: ((L+1) C_in) -> ((L+1) C_out + extra); fan-in (L+1) C_in
        self.weight_m0 = nn.Parameter(torch.empty(n0 * in_channels, n0 * out_channels + extra_m0))
        nn.init.uniform_(self.weight_m0, -1 / math.sqrt(n0 * in_channels), 1 / math.sqrt(n0 * in_channels))
        # m > 0: [W_1 | W_2], each (n_m C_in) -> (n_m C_out), n_m = L - m + 1; fan-in 2 n_m C_in
        self.weight_m = nn.ParameterList()
        for m in range(1, mmax + 1):
            n = lmax - m + 1
            w = torch.empty(n * in_channels, 2 * n * out_channels)
            bound = 1 / math.sqrt(2 * n * in_channels)
            self.weight_m.append(nn.Parameter(w.uniform_(-bound, bound)))
        self.bias = nn.Parameter(torch.zeros(out_channels + extra_m0)) if bias else None
        self.packed_size = len(m_major_order(lmax, mmax))
        # radial weights: (L+1) C_in for m = 0, then n_m C_in per order m > 0
        self.radial_size = sum((lmax - m + 1) * in_channels for m in range(mmax + 1))

    def extra_repr(self) -> str:
        return (f"{self.in_channels} -> {self.out_channels}, lmax={self.lmax}, mmax={self.mmax}, "
                f"extra_m0={self.extra_m0}, bias={self.bias is not None}")

    def _check(self, x: torch.Tensor, rad: torch.Tensor | None) -> None:
        if x.dim() != 3 or x.shape[1:] != (self.packed_size, self.in_channels):
            raise ValueError(f"SO2Linear expects packed (E, {self.packed_size}, {self.in_channels}), "
                             f"got {tuple(x.shape)}")
        if rad is not None and rad.shape != (x.shape[0], self.radial_size):
            raise ValueError(f"radial weights must have shape ({x.shape[0]}, {self.radial_size}), "
                             f"got {tuple(rad.shape)}")

    def block_rows(self) -> list[int]:
        """Rows of every order block in the packed layout: ``[L+1, 2L, 2(L-1), ...]`` for ``m = 0..mmax``."""
        return [self.lmax + 1] + [2 * (self.lmax - m + 1) for m in range(1, self.mmax + 1)]

    def split(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Packed ``(E, K', C)`` -> views ``[(E, rows_m, C)]``, one per order ``m = 0..mmax``."""
        return list(torch.split(x, self.block_rows(), dim=1))

    def dense_weights(self) -> list[torch.Tensor]:
        """Per-order matrices acting on flattened blocks: ``W_0 ((L+1) C_in, (L+1) C_out + extra)`` and, for ``m > 0``,
        ``[[W_1, W_2], [-W_2, W_1]] (2 n_m C_in, 2 n_m C_out)`` on ``[x_{-m} | x_{+m}]`` (as many multiplies as
        EquiformerV2's two-row form)."""
        out = [self.weight_m0]
        for m, w in enumerate(self.weight_m, start=1):
            half = (self.lmax - m + 1) * self.out_channels
            w1, w2 = w[:, :half], w[:, half:]
            out.append(torch.cat([torch.cat([w1, w2], dim=1), torch.cat([-w2, w1], dim=1)], dim=0))
        return out

    def forward_blocks(self, blocks: list[torch.Tensor], rad: torch.Tensor | None = None
                       ) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Fast path on order blocks ``[(E, rows_m, C_in)]`` (views of a packed tensor are fine) -> output blocks
        ``[(E, rows_m, C_out)]`` and ``extra (E, extra_m0)``. One matrix product per order, no other pass over the edges
        than the radial scaling."""
        E, ci, co, n0 = blocks[0].shape[0], self.in_channels, self.out_channels, self.lmax + 1
        if rad is not None and rad.shape != (E, self.radial_size):
            raise ValueError(f"radial weights must have shape ({E}, {self.radial_size}), got {tuple(rad.shape)}")
        weights = self.dense_weights()
        # torch.split (not slicing): its backward is one concatenation instead of a zero-filled copy per slice
        rads = (torch.split(rad, [(self.lmax - m + 1) * ci for m in range(self.mmax + 1)], dim=1) if rad is not None
                else None)
        outs, extra = [], None
        for m, (xb, w) in enumerate(zip(blocks, weights)):
            n = self.lmax - m + 1
            if rads is not None:  # (E, 1 or 2 = (-m, +m), n C_in) * (E, 1, n C_in): one factor for +m and -m
                xb = (xb.reshape(E, -1, n * ci) * rads[m][:, None]).reshape(E, -1)
            else:
                xb = xb.reshape(E, -1)
            if m == 0 and self.bias is not None:
                b = torch.cat([self.bias[:co], self.bias.new_zeros(self.lmax * co), self.bias[co:]])
                y = torch.addmm(b, xb, w)  # (E, (L+1) C_out + extra)
            else:
                y = xb @ w  # (E, rows C_in) @ (rows C_in, rows C_out [+ extra]) -> (E, rows C_out [+ extra])
            if m == 0:
                y, extra = torch.split(y, [n0 * co, self.extra_m0], dim=1)
            outs.append(y.view(E, -1, co))
        return outs, extra

    def forward_scalar(self, x0: torch.Tensor,
                       rad0: torch.Tensor | None = None) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Special case of :meth:`forward_blocks` for inputs with degree 0 only: ``x0 (E, C_in)`` is the (l = 0, m = 0)
        coefficient (the only non-zero one in any edge frame), ``rad0 (E, C_in)`` its radial weights. Returns the single
        ``m = 0`` output block ``(E, L+1, C_out)`` (all other orders are exactly zero) and ``extra``."""
        E, ci, co, n0 = x0.shape[0], self.in_channels, self.out_channels, self.lmax + 1
        if x0.shape != (E, ci) or (rad0 is not None and rad0.shape != (E, ci)):
            raise ValueError(f"forward_scalar expects x0 and rad0 of shape (E, {ci}), got {tuple(x0.shape)}")
        x0 = x0 if rad0 is None else x0 * rad0
        w = self.weight_m0[:ci]  # rows of input degree 0
        if self.bias is not None:
            b = torch.cat([self.bias[:co], self.bias.new_zeros(self.lmax * co), self.bias[co:]])
            y = torch.addmm(b, x0, w)  # (E, C_in) @ (C_in, (L+1) C_out + extra)
        else:
            y = x0 @ w
        y, extra = torch.split(y, [n0 * co, self.extra_m0], dim=1)
        return [y.view(E, n0, co)], extra

    def forward(self, x: torch.Tensor, rad: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        self._check(x, rad)
        blocks, extra = self.forward_blocks(self.split(x), rad)
        return torch.cat(blocks, dim=1), extra
