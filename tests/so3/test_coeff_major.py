"""Every layer's coefficient-major fast path (``forward_cm``) equals its ``forward`` in the public layout: values with
and without autograd recording (the two code paths), gradients, float64 and float32, and the weight cache."""

import pytest
import torch

from sdp import so3
from sdp.so3 import from_coeff_major, num_coeffs, reference, to_coeff_major

L = 2
K = num_coeffs(L)


def _layers(c_in=6, c_out=5):
    torch.manual_seed(0)
    return {
        "linear": so3.SO3Linear(c_in, c_out, L),
        "linear_nobias": so3.SO3Linear(c_in, c_out, L, bias=False),
        "conv": so3.SphericalConv1d(c_in, c_out, L, 5),
        "conv_k1": so3.SphericalConv1d(c_in, c_out, L, kernel_size=1),
        "down": so3.SphericalDownsample1d(c_in, L),
        "up": so3.SphericalUpsample1d(c_in, L),
        "norm": so3.SO3RMSNorm(c_in, L),
        "norm_plain": so3.SO3RMSNorm(c_in, L, affine=False, center=False),
        "s2": so3.S2Activation(L, (10, 20)),
        "s2_soft": so3.S2Activation(L, (6, 12), quadrature="soft"),
        "separable": so3.SeparableS2Activation(L, (8, 16)),
        "gate": so3.GatedActivation(c_in, L),
        "s2_gelu": so3.S2Activation(L, (8, 16), act="gelu"),
    }


def _randomise(m: torch.nn.Module) -> None:
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.3 * torch.randn_like(p))


@pytest.mark.parametrize("name", sorted(_layers()))
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_forward_cm_equals_forward(name, dtype):
    m = _layers()[name].to(dtype)
    _randomise(m)
    x = torch.randn(3, 8, 6, K, dtype=dtype)
    tol = 1e-12 if dtype == torch.float64 else 2e-5
    ref = m(x)
    with torch.no_grad():  # out= / in-place path
        fast = from_coeff_major(m.forward_cm(to_coeff_major(x)))
    assert fast.shape == ref.shape
    assert torch.allclose(fast, ref, atol=tol, rtol=tol), (fast - ref).abs().max()
    # recording path: values and gradients of the input and of every parameter
    xr = x.clone().requires_grad_(True)
    gy = torch.randn_like(ref)
    params = [p for p in m.parameters()]
    g_ref = torch.autograd.grad(m(xr), [xr, *params], gy)
    y = from_coeff_major(m.forward_cm(to_coeff_major(xr)))
    assert torch.allclose(y, ref, atol=tol, rtol=tol)
    g_fast = torch.autograd.grad(y, [xr, *params], gy)
    for a, b in zip(g_fast, g_ref):
        assert torch.allclose(a, b, atol=10 * tol, rtol=10 * tol), (a - b).abs().max()


def test_s2_chunks_of_columns_match_one_chunk():
    m = so3.S2Activation(L, (10, 20), chunk_values=200 * 7).double()  # 7 columns per chunk: many ragged chunks
    z = torch.randn(K, 2, 5, 11, dtype=torch.float64, requires_grad=True)
    ref = reference.s2_activation(m, from_coeff_major(z))
    y = from_coeff_major(m.forward_cm(z))
    assert torch.allclose(y, ref, atol=1e-13)
    gy = torch.randn_like(ref)
    (g,) = torch.autograd.grad(y, z, gy)
    (g_ref,) = torch.autograd.grad(ref, z, gy)
    assert torch.allclose(g, g_ref, atol=1e-12)


def test_film_cm_equals_film_with_degree0_shift():
    torch.manual_seed(0)
    film = so3.SphericalFiLM(7, 4, L).double()
    _randomise(film)
    h = torch.randn(2, 6, 4, K, dtype=torch.float64)
    cond = torch.randn(2, 1, 7, K, dtype=torch.float64)
    shift = torch.randn(2, 1, 8, dtype=torch.float64)
    p = film.project(cond)
    p = torch.cat([p[..., :1] + shift[..., None], p[..., 1:]], dim=-1)
    ref = film.modulate(h, p)
    for grad in (False, True):
        with torch.set_grad_enabled(grad):
            hz = to_coeff_major(h).requires_grad_(grad)
            out = film.modulate_cm(hz, film.project_cm(to_coeff_major(cond)), shift)
        assert torch.allclose(from_coeff_major(out), ref, atol=1e-12)


def test_cache_follows_parameter_updates():
    m = so3.SphericalConv1d(4, 3, L, 3).double()
    x = torch.randn(1, 6, 4, K, dtype=torch.float64)
    with torch.no_grad():
        first = m.forward_cm(to_coeff_major(x))
        m.weight.mul_(2.0)  # in-place update, as an optimizer step or load_state_dict does
        second = m.forward_cm(to_coeff_major(x))
    assert torch.allclose(from_coeff_major(second), m(x), atol=1e-12)
    assert not torch.allclose(first, second)
    m.float()  # dtype change rebuilds the cache
    with torch.no_grad():
        assert torch.allclose(from_coeff_major(m.forward_cm(to_coeff_major(x.float()))), m(x.float()), atol=1e-5)


def test_degree_matmul_and_errors():
    x = torch.randn(K, 4, 3, dtype=torch.float64)
    ws = [torch.randn(3, 2, dtype=torch.float64) for _ in range(L + 1)]
    b = torch.randn(2, dtype=torch.float64)
    y = so3.degree_matmul(x, ws, b)
    deg = so3.degree_of_coeff(L)
    for k in range(K):
        assert torch.allclose(y[k], x[k] @ ws[deg[k]] + (b if k == 0 else 0))
    with pytest.raises(ValueError, match="weight matrices"):
        so3.degree_matmul(x, ws[:2])
    with pytest.raises(ValueError, match="forward_cm expects"):
        so3.SO3Linear(3, 2, L).forward_cm(torch.randn(4, K, 3))
