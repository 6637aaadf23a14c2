"""The coefficient-major layout ``(K, ..., C)`` of the fast paths: conversions, the per-degree product, a weight cache.

The package's public layout is ``(..., C, K)`` (docs/design.md section 3). Layers that mix channels within each degree
(per-degree linear maps, temporal convolutions) need, for every degree ``l``, a matrix of rows ``(m, position)`` by
channels; in ``(..., C, K)`` each such product needs a transposed copy of its input and of its output, and the degrees'
results a concatenation. With the coefficient axis first and channels last, the degree-``l`` block ``z[l*l:(l+1)**2]``
of a contiguous tensor is a contiguous ``((2l+1) N, C)`` matrix, and so is the matching block of the output: one plain
product per degree, written straight into its rows. An S2 grid activation reads the same tensor as a ``(K, M)`` matrix.

Layers offer ``forward_cm`` methods on this layout beside their ``forward`` (the public layout, which the encoder
runs); a network converts once at its input (:func:`to_coeff_major`) and once at its output (:func:`from_coeff_major`).

:func:`cached` keeps tensors derived from parameters (transposed, flattened or gathered weights) between calls while
autograd is not recording, rebuilt whenever a parameter changes (its version counter, storage, dtype or device).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import nn

from ._autocast import compute_dtype, full_precision
from ._layout import lmax_from_coeffs

__all__ = ["to_coeff_major", "from_coeff_major", "recording", "cached", "degree_matmul"]


def to_coeff_major(x: torch.Tensor) -> torch.Tensor:
    """Public layout ``(..., C, K)`` -> contiguous coefficient-major ``(K, ..., C)`` (one copy)."""
    return x.movedim(-1, 0).contiguous()


def from_coeff_major(z: torch.Tensor) -> torch.Tensor:
    """Coefficient-major ``(K, ..., C)`` -> public layout ``(..., C, K)`` (a view, not contiguous)."""
    return z.movedim(0, -1)


def recording(*tensors: torch.Tensor | None) -> bool:
    """Whether autograd records an operation on ``tensors`` (grad mode on and one of them requires grad)."""
    return torch.is_grad_enabled() and any(t is not None and t.requires_grad for t in tensors)


def _stamp(tensors: Sequence[torch.Tensor]) -> tuple:
    return tuple((t._version, t.data_ptr(), t.dtype, t.device, tuple(t.shape)) for t in tensors)


def cached(module: nn.Module, key, build: Callable[[], torch.Tensor | tuple[torch.Tensor, ...]],
           sources: Sequence[torch.Tensor]):
    """``build()`` (a tensor or a tuple of tensors derived from ``sources``), cached on ``module`` under ``key``.

    While autograd records on a source, ``build()`` runs every call (differentiable, possibly returning views).
    Otherwise the result is made contiguous and reused until a source changes: an in-place update (optimizer step,
    ``load_state_dict``) bumps its version counter, ``.to()`` changes its storage, dtype or device. The cache is a plain
    attribute, not part of the state dict; its tensors are ordinary ones even when built under ``torch.inference_mode``.
    """
    if recording(*sources) or torch.compiler.is_compiling():  # a compiled graph derives (and folds) them itself
        return build()
    try:
        stamp = _stamp(sources)
    except RuntimeError:  # inference-mode tensors have no version counter: do not cache
        return build()
    store = module.__dict__.setdefault("_coeff_major_cache", {})
    hit = store.get(key)
    if hit is not None and hit[0] == stamp:
        return hit[1]
    with torch.inference_mode(False), torch.no_grad():  # ordinary tensors, usable later by autograd-free code and as
        value = build()  # constants in autograd (buffers' derivatives)
        value = tuple(v.contiguous() for v in value) if isinstance(value, tuple) else value.contiguous()
    store[key] = (stamp, value)
    return value


def degree_matmul(x: torch.Tensor, weights: Sequence[torch.Tensor], bias: torch.Tensor | None = None) -> torch.Tensor:
    """Per-degree product on coefficient-major rows: ``y[k] = x[k] @ W_{l(k)} (+ bias for l = 0)``.

    Args:
        x: ``(K, N, C_in)``, ``K = (L+1)**2``.
        weights: ``L+1`` matrices ``(C_in, C_out)``, one per degree, shared by the ``2l+1`` orders of the degree.
        bias: ``(C_out,)`` added to degree 0, or None.

    Returns ``(K, N, C_out)``. One matrix product per degree on a contiguous block of rows; while autograd is not
    recording, each writes straight into its rows of the output (no concatenation).
    """
    K, N, ci = x.shape
    L = lmax_from_coeffs(K)
    if len(weights) != L + 1:
        raise ValueError(f"degree_matmul needs {L + 1} weight matrices for K={K}, got {len(weights)}")
    co = weights[0].shape[1]
    x = x.contiguous()
    # torch.split, not slicing: its backward is one concatenation, a slice's a zero-filled full-size copy per degree
    rows = [r.view(-1, ci) for r in torch.split(x, [2 * l + 1 for l in range(L + 1)])]  # ((2l+1) N, C_in) views
    if recording(x, bias, *weights):
        outs = [torch.addmm(bias, r, w) if (l == 0 and bias is not None) else r @ w
                for l, (r, w) in enumerate(zip(rows, weights))]
        return torch.cat(outs).view(K, N, co)
    dtype = compute_dtype(x)  # out= products are not autocast: cast by hand (sdp.so3._autocast)
    if dtype != x.dtype or any(w.dtype != dtype for w in weights):
        rows, weights = [r.to(dtype) for r in rows], [w.to(dtype) for w in weights]
        bias = None if bias is None else bias.to(dtype)
    out = x.new_empty(K, N, co, dtype=dtype)
    with full_precision(x.device):
        for l, (r, w) in enumerate(zip(rows, weights)):
            o = out[l * l:(l + 1) * (l + 1)].view(-1, co)
            if l == 0 and bias is not None:
                torch.addmm(bias, r, w, out=o)  # ((2l+1) N, C_in) @ (C_in, C_out) + bias
            else:
                torch.mm(r, w, out=o)
    return out
