"""The chunked, recomputing fast path of the S2 activations equals the plain path, values and gradients."""

import pytest
import torch

from sdp.so3 import S2Activation, SeparableS2Activation, reference

D64 = torch.float64


@pytest.mark.parametrize("cls", [S2Activation, SeparableS2Activation])
@pytest.mark.parametrize("act", ["silu", "gelu"])
def test_chunked_matches_plain_values_and_gradients(cls, act):
    m = cls(2, (10, 20), act, chunk_values=1000)  # 5 rows per chunk: many chunks
    assert m.rows == 5
    x = torch.randn(3, 7, 6, 9, dtype=D64, requires_grad=True)
    y = m(x)
    assert torch.allclose(y, reference.s2_activation(m, x), atol=1e-13)
    gy = torch.randn_like(y)
    (g,) = torch.autograd.grad(y, x, gy)
    (g_ref,) = torch.autograd.grad(reference.s2_activation(m, x), x, gy)
    assert torch.allclose(g, g_ref, atol=1e-12)


def test_gradcheck_and_float32():
    m = S2Activation(2, (8, 16), chunk_values=300)
    x = torch.randn(2, 5, 9, dtype=D64, requires_grad=True)
    assert torch.autograd.gradcheck(m, (x,))
    x32 = torch.randn(4, 8, 9)
    assert m(x32).dtype == torch.float32 and torch.allclose(m(x32), reference.s2_activation(m, x32), atol=1e-5)
    with pytest.raises(ValueError, match="expects"):
        m(torch.randn(3, 4))
