"""One equivariance check for every module and for the whole policy.

``assert_equivariant(fn, args, in_types, out_types)`` draws random rotations (and translations where an argument holds
points), transforms the inputs, and compares ``fn(g x)`` with ``g fn(x)`` output by output, in the dtype of the inputs
(use float64 for tight tolerances). Types name how a tensor transforms:

==============  =============================================================================================
``"scalar"``    invariant (any shape)
``"sph"``       spherical features ``(..., K)``, rotated by the Wigner-D matrix of the last axis' degree L
``"vec"``       3-vectors ``(..., 3)``, rotated, not translated
``"point"``     positions ``(..., 3)``, rotated and translated
``"rot"``       rotation matrices / frames ``(..., 3, 3)``, left-multiplied: ``R @ M``
``None``        not a tensor of space (a timestep, a flag): passed unchanged, ignored on output
callable        ``f(x, R, t) -> x'``, for composite layouts (point clouds with colour, 13-d end-effector states)
==============  =============================================================================================

Structures: ``args`` is a tuple of positional arguments; ``in_types`` the same structure of types (dicts are
matched key by key). ``out_types`` mirrors the output (a tensor, tuple or dict). The error of every output is the
maximum absolute difference divided by the maximum absolute value of the expected output.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch

from ._layout import lmax_from_coeffs
from ._wigner import rand_rotation, rotate_features, wigner_D

__all__ = ["assert_equivariant", "equivariance_error", "transform", "default_tolerance"]

TypeSpec = Any


def default_tolerance(dtype: torch.dtype) -> float:
    """Relative tolerance for exactly equivariant maps in ``dtype``."""
    return {torch.float64: 1e-10, torch.float32: 1e-4, torch.float16: 1e-2, torch.bfloat16: 5e-2}.get(dtype, 1e-4)


def _transform_tensor(x: torch.Tensor, kind: TypeSpec, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    if kind is None or kind == "scalar":
        return x
    if callable(kind):
        return kind(x, R, t)
    Rx = R.to(dtype=x.dtype, device=x.device)
    tx = t.to(dtype=x.dtype, device=x.device)
    if kind == "sph":
        D = wigner_D(Rx, lmax_from_coeffs(x.shape[-1]))
        return rotate_features(x, D)
    if kind in ("vec", "point"):
        if x.shape[-1] != 3:
            raise ValueError(f"type {kind!r} needs a last axis of 3, got shape {tuple(x.shape)}")
        y = x @ Rx.transpose(-1, -2)
        return y + tx if kind == "point" else y
    if kind == "rot":
        if x.shape[-2:] != (3, 3):
            raise ValueError(f"type 'rot' needs trailing axes (3, 3), got shape {tuple(x.shape)}")
        return Rx @ x
    raise ValueError(f"unknown transformation type {kind!r}")


def transform(obj: Any, types: TypeSpec, R: torch.Tensor, t: torch.Tensor) -> Any:
    """Apply the rotation ``R (3, 3)`` and translation ``t (3,)`` to a structure of tensors described by ``types``."""
    if (isinstance(obj, torch.Tensor) or obj is None or not isinstance(types, (Mapping, Sequence))
            or isinstance(types, str)):
        if isinstance(obj, torch.Tensor):
            return _transform_tensor(obj, types, R, t)
        return obj
    if isinstance(obj, Mapping):
        if not isinstance(types, Mapping):
            raise TypeError("a dict argument needs a dict of types")
        return {k: transform(v, types.get(k), R, t) for k, v in obj.items()}
    if isinstance(types, Mapping):
        raise TypeError("a sequence argument needs a sequence of types")
    if len(obj) != len(types):
        raise ValueError(f"{len(obj)} values but {len(types)} types")
    return type(obj)(transform(v, k, R, t) for v, k in zip(obj, types))


def _flatten(obj: Any, types: TypeSpec, prefix: str) -> list[tuple[str, torch.Tensor, TypeSpec]]:
    if isinstance(obj, torch.Tensor):
        return [(prefix or "output", obj, types)]
    if isinstance(obj, Mapping):
        out = []
        for k, v in obj.items():
            out += _flatten(v, types.get(k) if isinstance(types, Mapping) else types, f"{prefix}[{k!r}]")
        return out
    if isinstance(obj, Sequence) and not isinstance(obj, str):
        out = []
        for i, v in enumerate(obj):
            out += _flatten(v, types[i] if isinstance(types, Sequence) and not isinstance(types, str) else types,
                            f"{prefix}[{i}]")
        return out
    return []


def equivariance_error(
    fn: Callable[..., Any],
    args: Sequence[Any],
    in_types: Sequence[TypeSpec],
    out_types: TypeSpec,
    *,
    translate: bool = True,
    rotate: bool = True,
    trials: int = 3,
    seed: int = 0,
) -> dict[str, float]:
    """Largest relative equivariance error of every output over ``trials`` random rotations (and translations).

    Returns ``{output name: error}``. Translations are drawn only when ``translate`` is true (they matter only for
    ``"point"`` types and for callables that use them); ``rotate=False`` checks translations alone.
    """
    gen = torch.Generator().manual_seed(seed)
    ref_dtype = next((a[1].dtype for a in _flatten(args, in_types, "") if a[1].is_floating_point()), torch.float64)
    errors: dict[str, float] = {}
    with torch.no_grad():
        base = fn(*args)
        for _ in range(trials):
            R = (rand_rotation(dtype=torch.float64, generator=gen).to(ref_dtype) if rotate
                 else torch.eye(3, dtype=ref_dtype))
            t = (torch.randn(3, generator=gen, dtype=torch.float64) if translate
                 else torch.zeros(3, dtype=torch.float64))
            t = t.to(ref_dtype)
            out_rot = fn(*transform(tuple(args), tuple(in_types), R, t))
            expected = transform(base, out_types, R, t)
            for (name, got, kind), (_, want, _) in zip(_flatten(out_rot, out_types, ""),
                                                       _flatten(expected, out_types, "")):
                if kind is None:
                    continue
                scale = want.abs().max().clamp_min(torch.finfo(want.dtype).tiny).item()
                err = (got - want).abs().max().item() / scale
                errors[name] = max(errors.get(name, 0.0), err)
    return errors


def assert_equivariant(
    fn: Callable[..., Any],
    args: Sequence[Any],
    in_types: Sequence[TypeSpec],
    out_types: TypeSpec,
    *,
    tol: float | None = None,
    translate: bool = True,
    rotate: bool = True,
    trials: int = 3,
    seed: int = 0,
) -> dict[str, float]:
    """Raise ``AssertionError`` naming every output whose relative equivariance error exceeds ``tol``.

    ``tol`` defaults to :func:`default_tolerance` of the inputs' dtype. Returns the errors, so a test can also report
    them.
    """
    errors = equivariance_error(fn, args, in_types, out_types, translate=translate, rotate=rotate, trials=trials,
                                seed=seed)
    if not errors:
        raise AssertionError("no output was checked: every output type is None")
    if tol is None:
        dtype = next((a[1].dtype for a in _flatten(args, in_types, "") if a[1].is_floating_point()), torch.float64)
        tol = default_tolerance(dtype)
    bad = {k: v for k, v in errors.items() if not v <= tol}
    if bad:
        detail = ", ".join(f"{k}: {v:.3e}" for k, v in bad.items())
        raise AssertionError(f"not equivariant within relative tolerance {tol:.1e}: {detail}")
    return errors
