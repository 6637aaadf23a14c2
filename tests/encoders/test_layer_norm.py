"""The encoders' small-row layer norm equals torch's, values and gradients (``gradcheck`` in float64)."""

import pytest
import torch
from torch import nn

from sdp.encoders._layer_norm import SMALL_ROWS, _SmallRowsLayerNorm, layer_norm


def norm(d: int) -> nn.LayerNorm:
    torch.manual_seed(d)
    n = nn.LayerNorm(d).double()
    with torch.no_grad():
        n.weight.normal_()
        n.bias.normal_()
    return n


@pytest.mark.parametrize("d", [2, 4, 8, 16])
def test_layer_norm_equals_torch_in_values_and_gradients(d):
    n = norm(d)
    x = torch.randn(7, 5, d, dtype=torch.float64, requires_grad=True)
    gy = torch.randn(7, 5, d, dtype=torch.float64)
    ours, ref = layer_norm(x, n), n(x)
    assert torch.allclose(ours, ref, rtol=0, atol=1e-12)
    g_ours = torch.autograd.grad(ours, [x, n.weight, n.bias], gy)
    g_ref = torch.autograd.grad(ref, [x, n.weight, n.bias], gy)
    for a, b in zip(g_ours, g_ref):
        assert torch.allclose(a, b, rtol=0, atol=1e-11)
    assert (ours.grad_fn.name() == "_SmallRowsLayerNormBackward") == (d <= SMALL_ROWS)


def test_small_rows_backward_passes_gradcheck():
    n = norm(4)
    x = torch.randn(6, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x, w, b: _SmallRowsLayerNorm.apply(x, w, b, 1e-5), (x, n.weight, n.bias))


def test_without_a_graph_torch_runs():
    n = norm(4)
    x = torch.randn(3, 4, dtype=torch.float64)
    with torch.no_grad():
        assert torch.equal(layer_norm(x, n), n(x))
