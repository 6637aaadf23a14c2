"""The chunked, recomputing S2 activation equals sdp.so3's plain one, values and gradients."""

import pytest
import torch

from sdp.encoders import ChunkedS2Activation
from sdp.so3 import S2Activation, SeparableS2Activation

D64 = torch.float64


@pytest.mark.parametrize("separable", [False, True])
@pytest.mark.parametrize("act", ["silu", "gelu"])
def test_matches_so3_activation_values_and_gradients(separable, act):
    res = (10, 20)
    m = ChunkedS2Activation(2, res, act, separable=separable, chunk_values=1000)  # 5 rows per chunk: many chunks
    ref = (SeparableS2Activation if separable else S2Activation)(2, res, act)
    x = torch.randn(3, 7, 6, 9, dtype=D64, requires_grad=True)
    y = m(x)
    assert m.rows == 5 and y.shape == x.shape
    assert torch.allclose(y, ref(x), atol=1e-13) and torch.allclose(y, m.forward_reference(x), atol=1e-13)
    gy = torch.randn_like(y)
    (g,) = torch.autograd.grad(y, x, gy)
    (g_ref,) = torch.autograd.grad(ref(x), x, gy)
    assert torch.allclose(g, g_ref, atol=1e-12)


def test_gradcheck_and_float32():
    m = ChunkedS2Activation(2, (8, 16), chunk_values=300)
    x = torch.randn(2, 5, 9, dtype=D64, requires_grad=True)
    assert torch.autograd.gradcheck(m, (x,))
    x32 = torch.randn(4, 8, 9)
    assert m(x32).dtype == torch.float32 and torch.allclose(m(x32), S2Activation(2, (8, 16))(x32), atol=1e-5)
    with pytest.raises(ValueError, match="expects"):
        m(torch.randn(3, 4))
