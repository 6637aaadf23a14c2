"""Nonlinearities on spherical features: S2 grid activations (approximately equivariant) and a gate (exact).

The S2 activation evaluates each channel's signal on a grid of the sphere, applies a pointwise function, and projects
back onto degrees ``0..L``. On a finite grid this is only approximately equivariant; the error shrinks as the grid grows
(``benchmarks/bench_so3.py`` and the tests measure it). :class:`GatedActivation` is exactly equivariant.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ._autocast import compute_dtype, full_precision
from ._coeff_major import cached, recording
from ._layout import block_norms, degree_of_coeff, num_coeffs
from ._s2grid import s2_grid_matrices

__all__ = ["S2Activation", "SeparableS2Activation", "GatedActivation", "make_activation", "ACTIVATIONS"]

ACTIVATIONS = {"silu": nn.SiLU, "gelu": nn.GELU, "mish": nn.Mish, "relu": nn.ReLU, "tanh": nn.Tanh}


def _act(name: str) -> nn.Module:
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r}; choose one of {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]()


def _grid_apply(x: torch.Tensor, A: torch.Tensor, B: torch.Tensor, act: nn.Module, separable: bool) -> torch.Tensor:
    """Rows ``x (M, K)`` -> ``(M, K)``: ``act(x @ A) @ B``; separable: degree 0 is ``act(x_0)`` instead."""
    y = act(x @ A) @ B  # (M, K) @ (K, G) -> (M, G) -> (M, K)
    if separable:
        y = torch.cat([act(x[:, :1]), y[:, 1:]], dim=1)
    return y


def _grid_rows(x: torch.Tensor, A: torch.Tensor, B: torch.Tensor, act: nn.Module, separable: bool,
               rows: int) -> torch.Tensor:
    """:func:`_grid_apply` on ``x (M, K)``, ``rows`` rows at a time (the grid values of one chunk stay in cache)."""
    y = torch.empty_like(x)
    for i in range(0, x.shape[0], rows):
        y[i: i + rows] = _grid_apply(x[i: i + rows], A, B, act, separable)
    return y


class _ChunkedGrid(torch.autograd.Function):
    """The grid activation chunk by chunk; the backward pass recomputes each chunk's grid values instead of storing
    them.

    The grid values ``(M, G)`` are ``G / K`` times larger than the features (22x at (10, 20), 57x at (16, 32)): the
    plain path streams them through memory several times and autograd keeps two copies. Chunks of about a megabyte stay
    in cache, and training stores only the input. Backward per chunk: ``z = x A``, ``gx = (act'(z) * (gy B^T)) A^T``
    (three products and one elementwise pass; the separable form's degree 0 adds ``act'(x_0) gy_0``).
    """

    @staticmethod
    def forward(ctx, x, A, B, act, separable, rows, name="silu"):  # x (M, K)
        y = _grid_rows(x, A, B, act, separable, rows)
        ctx.save_for_backward(x, A, B)
        ctx.act, ctx.separable, ctx.rows, ctx.name = act, separable, rows, name
        return y

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy):
        x, A, B = ctx.saved_tensors
        gx = torch.empty_like(x)
        At, Bt = A.t(), B.t()
        for i in range(0, x.shape[0], ctx.rows):
            xc, gc = x[i: i + ctx.rows], gy[i: i + ctx.rows]
            if ctx.separable:  # the grid's degree-0 output is replaced: no gradient flows back through it
                gc = torch.cat([torch.zeros_like(gc[:, :1]), gc[:, 1:]], dim=1)
            gz = _act_backward(ctx.name, ctx.act, gc @ Bt, xc @ A)  # (m, K) @ (K, G) -> (m, G), z = (m, K) @ (K, G)
            g = torch.mm(gz, At, out=gx[i: i + ctx.rows])  # (m, G) @ (G, K) -> (m, K)
            if ctx.separable:
                g[:, :1] += _act_backward(ctx.name, ctx.act, gy[i: i + ctx.rows, :1], xc[:, :1])
        return gx, None, None, None, None, None, None


def _act_inplace(name: str, act: nn.Module, z: torch.Tensor) -> torch.Tensor:
    """``act(z)``, overwriting ``z`` where the function has an in-place form (a fresh tensor of grid values)."""
    if name == "silu":
        return F.silu(z, inplace=True)
    if name == "relu":
        return z.relu_()
    if name == "tanh":
        return z.tanh_()
    return act(z)


def _act_backward(name: str, act: nn.Module, grad: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """``grad * act'(z)``: SiLU's own backward kernel (one pass), other functions through autograd on ``act`` alone."""
    if name == "silu":
        return torch.ops.aten.silu_backward(grad, z)
    with torch.enable_grad():
        zz = z.detach().requires_grad_(True)
        (gz,) = torch.autograd.grad(act(zz), zz, grad)
    return gz


def _grid_columns(x: torch.Tensor, At: torch.Tensor, Bt: torch.Tensor, name: str, act: nn.Module,
                  cols: int) -> torch.Tensor:
    """``B^T act(A^T x)`` on ``x (K, M)``, ``cols`` columns at a time (grid values of one chunk stay in cache)."""
    M = x.shape[1]
    if M <= cols:
        return Bt @ _act_inplace(name, act, At @ x)  # (K, G) @ act((G, K) @ (K, M)) -> (K, M)
    y = torch.empty_like(x)
    for i in range(0, M, cols):
        g = _act_inplace(name, act, At @ x[:, i: i + cols])  # (G, K) @ (K, c) -> (G, c) grid values
        torch.mm(Bt, g, out=y[:, i: i + cols])  # (K, G) @ (G, c) -> (K, c)
    return y


class _ChunkedGridColumns(torch.autograd.Function):
    """Coefficient-major grid activation ``y = B^T act(A^T x)`` on ``x (K, M)``, chunk by chunk over the columns.

    The backward pass recomputes each chunk's grid values ``z = A^T x`` and applies ``gx = A (act'(z) * (B gy))``:
    three products and one elementwise pass per chunk (the plain path's autograd would also redo ``act(z)`` and its
    product with ``B^T``).
    """

    @staticmethod
    def forward(ctx, x, A, B, At, Bt, name, act, cols):  # x (K, M); A (K, G), B (G, K), At = A^T, Bt = B^T
        ctx.save_for_backward(x, A, B, At)
        ctx.name, ctx.act, ctx.cols = name, act, cols
        return _grid_columns(x, At, Bt, name, act, cols)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy):
        x, A, B, At = ctx.saved_tensors
        gx = torch.empty_like(x)
        for i in range(0, x.shape[1], ctx.cols):
            z = At @ x[:, i: i + ctx.cols]  # (G, c)
            gz = _act_backward(ctx.name, ctx.act, B @ gy[:, i: i + ctx.cols], z)  # (G, K) @ (K, c) -> (G, c)
            torch.mm(A, gz, out=gx[:, i: i + ctx.cols])  # (K, G) @ (G, c) -> (K, c)
        return gx, None, None, None, None, None, None, None


class S2Activation(nn.Module):
    """S2 activation ``act(x @ A) @ B`` with precomputed to-grid ``A (K, G)`` and from-grid ``B (G, K)`` matrices.

    Args:
        lmax: maximum degree ``L`` of input and output.
        res: grid resolution ``(res_beta, res_alpha)``; the error falls fast with it when ``res_alpha = 2 res_beta``
            (Gauss grid, SiLU, unit-variance inputs: (8, 16) 2e-4, (12, 24) 3e-6, (16, 32) 4e-8 relative).
        act: pointwise function name (``silu``, ``gelu``, ``mish``, ``relu``, ``tanh``).
        quadrature: ``"gauss"`` (Gauss-Legendre polar nodes) or ``"soft"`` (e3nn's equispaced grid); see
            :func:`~sdp.so3.s2_grid_matrices`.
        chunk_values: grid values per chunk and CPU thread of the fast path (times the torch thread count, up to 8;
            64 times more on an accelerator). 2^16 values (256 KB) per thread stay in a core's L2 cache: at the SDTU's
            size faster than 2^18 on one thread and no slower on two (docs/performance.md).

    Shapes: ``x (..., C, K) -> (..., C, K)``. Every output degree, degree 0 included, depends on every input degree.
    :meth:`forward` is chunked with recomputation (see :class:`_ChunkedGrid`); :meth:`forward_cm` does the same on the
    coefficient-major layout ``(K, ..., C)`` as two plain products per chunk (no transposes);
    :func:`sdp.so3.reference.s2_activation` is the plain definition, equal to both.
    """

    separable = False

    def __init__(self, lmax: int, res: tuple[int, int] = (16, 32), act: str = "silu", quadrature: str = "gauss",
                 chunk_values: int = 1 << 16):
        super().__init__()
        self.lmax, self.res, self.act_name, self.quadrature = lmax, tuple(res), act, quadrature
        self.act = _act(act)
        A, B = s2_grid_matrices(lmax, self.res, quadrature=quadrature)
        self.register_buffer("to_grid", A.float(), persistent=False)  # (K, G)
        self.register_buffer("from_grid", B.float(), persistent=False)  # (G, K)
        self.rows = max(1, chunk_values // A.shape[1])  # per thread

    def extra_repr(self) -> str:
        return (f"lmax={self.lmax}, res={self.res}, act={self.act_name}, quadrature={self.quadrature}, "
                f"separable={self.separable}")

    def _chunk(self, device: torch.device) -> int:
        """Rows (columns) per chunk: ``rows`` per CPU thread; accelerators take fewer, larger launches."""
        if device.type != "cpu":
            return 64 * self.rows
        return self.rows * max(1, min(8, torch.get_num_threads()))

    def _mats(self, dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
        if dtype == torch.float64:  # buffers are stored in float32; use the float64 originals
            return s2_grid_matrices(self.lmax, self.res, torch.float64, device, self.quadrature)
        return self.to_grid.to(dtype), self.from_grid.to(dtype)

    def _check(self, x: torch.Tensor) -> None:
        if x.shape[-1] != num_coeffs(self.lmax):
            raise ValueError(f"{type(self).__name__}(lmax={self.lmax}) expects (..., C, {num_coeffs(self.lmax)}), "
                             f"got {tuple(x.shape)}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        dtype = compute_dtype(x)  # under autocast: its dtype throughout, forward and backward (sdp.so3._autocast)
        A, B = self._mats(dtype, x.device)
        flat = x.reshape(-1, x.shape[-1]).to(dtype)
        with full_precision(x.device):
            # one plain graph for the compiler to fuse (no chunks, no custom backward)
            if torch.compiler.is_compiling():
                return _grid_apply(flat, A, B, self.act, self.separable).view(x.shape)
            rows = self._chunk(x.device)
            if not recording(flat):  # no graph: the chunk loop itself (also what a TorchScript trace can record)
                return _grid_rows(flat, A, B, self.act, self.separable, rows).view(x.shape)
            return _ChunkedGrid.apply(flat, A, B, self.act, self.separable, rows, self.act_name).view(x.shape)

    def forward_cm(self, z: torch.Tensor) -> torch.Tensor:
        """Coefficient-major ``(K, ..., C) -> (K, ..., C)``; equals :meth:`forward` in the other layout."""
        if z.shape[0] != num_coeffs(self.lmax):
            raise ValueError(f"{type(self).__name__}(lmax={self.lmax}).forward_cm expects "
                             f"({num_coeffs(self.lmax)}, ..., C), got {tuple(z.shape)}")
        dtype = compute_dtype(z)
        A, B = self._mats(dtype, z.device)
        At, Bt = cached(self, ("grid_t", dtype), lambda: (A.t(), B.t()), [self.to_grid, self.from_grid])
        z = z.to(dtype)
        flat = z.reshape(z.shape[0], -1)  # (K, M)
        with full_precision(z.device):
            if torch.compiler.is_compiling():  # the plain products, for the compiler to fuse
                y = Bt @ self.act(At @ flat)
            elif recording(z):
                y = _ChunkedGridColumns.apply(flat, A, B, At, Bt, self.act_name, self.act, self._chunk(z.device))
            else:
                y = _grid_columns(flat, At, Bt, self.act_name, self.act, self._chunk(z.device))
            y = y.view(z.shape)
            if self.separable:  # degree 0 straight through the function
                y0 = self.act(z[0])
                if recording(z) or torch.compiler.is_compiling():
                    return torch.cat([y0[None], y[1:]])
                y[0] = y0
            return y


class SeparableS2Activation(S2Activation):
    """EquiformerV2's separable S2 activation: degree 0 through ``act`` directly, degrees ``l > 0`` through the grid.

    ``forward(x, scalars=None)``: degree-0 output is ``act(scalars)`` (``scalars (..., C)``, default: ``x``'s own
    degree 0); degrees ``l > 0`` come from the grid activation of the whole of ``x``. Degree 0 of the output gets no
    information from degrees ``>= 1`` here (see docs/design.md rule 10).
    """

    separable = True

    def forward(self, x: torch.Tensor, scalars: torch.Tensor | None = None) -> torch.Tensor:
        y = super().forward(x)
        if scalars is None:
            return y
        if scalars.shape != x.shape[:-1]:
            raise ValueError(f"scalars must have shape {tuple(x.shape[:-1])}, got {tuple(scalars.shape)}")
        return torch.cat([self.act(scalars)[..., None], y[..., 1:]], dim=-1)


class GatedActivation(nn.Module):
    r"""Exactly equivariant gate, elementwise per channel:

    - ``y_0 = act(x_0 + \sum_l e_l n_l)``,
    - ``y_l = x_l \sigma(a_l x_0 + b_l n_l + d_l)`` for ``l > 0``,

    with ``n_l = |x_l|`` the (rotation-invariant) norm of the channel's degree-``l`` block and learnable per-channel,
    per-degree ``a, b, d, e``. Channel mixing happens in the surrounding linear layers, so this costs a few operations
    per coefficient (an S2 grid activation costs hundreds). ``e`` lets geometry reach the invariant channels
    (docs/design.md rule 10: with a separable activation nothing of degree ``>= 1`` would ever reach degree 0).

    Shapes: ``x (..., C, K) -> (..., C, K)``.
    """

    def __init__(self, channels: int, lmax: int, act: str = "silu", eps: float = 1e-6):
        super().__init__()
        self.channels, self.lmax, self.eps, self.act_name = channels, lmax, eps, act
        self.act = _act(act)
        if lmax > 0:
            self.scalar_weight = nn.Parameter(0.5 * torch.randn(channels, lmax))  # a
            self.norm_weight = nn.Parameter(torch.zeros(channels, lmax))  # b
            self.gate_bias = nn.Parameter(torch.full((channels, lmax), 2.0))  # d: gates start mostly open
            self.norms_to_scalars = nn.Parameter(0.3 * torch.randn(channels, lmax) / lmax**0.5)  # e
        self.register_buffer("gate_index", (degree_of_coeff(lmax)[1:] - 1), persistent=False)

    def extra_repr(self) -> str:
        return f"{self.channels}x(0..{self.lmax}), act={self.act_name}"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-2:] != (self.channels, num_coeffs(self.lmax)):
            raise ValueError(f"GatedActivation expects (..., {self.channels}, {num_coeffs(self.lmax)}), "
                             f"got {tuple(x.shape)}")
        if self.lmax == 0:
            return self.act(x)
        x0 = x[..., :1]  # (..., C, 1)
        norms = block_norms(x, self.eps)[..., 1:]  # (..., C, L)
        y0 = self.act(x0 + (norms * self.norms_to_scalars).sum(-1, keepdim=True))
        gates = torch.sigmoid(self.scalar_weight * x0 + self.norm_weight * norms + self.gate_bias)  # (..., C, L)
        return torch.cat([y0, x[..., 1:] * gates[..., self.gate_index]], dim=-1)

    def forward_cm(self, z: torch.Tensor) -> torch.Tensor:
        """Coefficient-major ``(K, ..., C) -> (K, ..., C)``; equals :meth:`forward` in the other layout."""
        k, c = num_coeffs(self.lmax), self.channels
        if z.dim() < 2 or z.shape[0] != k or z.shape[-1] != c:
            raise ValueError(f"GatedActivation.forward_cm expects ({k}, ..., {c}), got {tuple(z.shape)}")
        if self.lmax == 0:
            return self.act(z)
        x0 = z[0]  # (..., C)
        sq = z[1:].square()
        norms = torch.stack([sq[l * l - 1:(l + 1) * (l + 1) - 1].sum(0)
                             for l in range(1, self.lmax + 1)])  # (L, ..., C)
        norms = (norms + self.eps * self.eps).sqrt()
        shape = (self.lmax, *[1] * (z.dim() - 2), c)

        def per_degree(p: torch.Tensor) -> torch.Tensor:  # (C, L) -> (L, 1.., C)
            return p.t().reshape(shape)

        y0 = self.act(x0 + (norms * per_degree(self.norms_to_scalars)).sum(0))
        gates = torch.sigmoid(per_degree(self.scalar_weight) * x0 + per_degree(self.norm_weight) * norms
                              + per_degree(self.gate_bias))  # (L, ..., C)
        return torch.cat([y0[None], z[1:] * gates[self.gate_index]])


def make_activation(kind: str, channels: int, lmax: int, res: tuple[int, int] = (16, 32),
                    act: str = "silu") -> nn.Module:
    """Build an activation by name: ``"s2"`` (:class:`S2Activation`), ``"separable"`` or ``"gate"`` (exact)."""
    if kind == "s2":
        return S2Activation(lmax, res, act)
    if kind == "separable":
        return SeparableS2Activation(lmax, res, act)
    if kind == "gate":
        return GatedActivation(channels, lmax, act)
    raise ValueError(f"unknown activation kind {kind!r}; choose 's2', 'separable' or 'gate'")
