"""Training under autocast (``--mixed-precision``), checked with CPU bf16: every policy's loss and gradients stay close
to float32, geometry stays in float32, and the fast paths' custom products accept the low-precision dtype."""

import pytest
import torch
from policy_fixtures import SMALL_SDP, TINY_BASELINES, make_batch

from sdp.encoders._sampling import knn
from sdp.policies import make_policy
from sdp.so3 import S2Activation, compute_dtype, degree_matmul, full_precision, reference, to_coeff_major

BF16 = dict(device_type="cpu", dtype=torch.bfloat16)


def _loss_and_grads(policy, batch, autocast):
    policy.zero_grad(set_to_none=True)
    torch.manual_seed(7)  # same noise and timesteps in both runs
    with torch.autocast(**BF16, enabled=autocast):
        loss = policy.compute_loss(batch)
    loss.backward()
    return loss, {n: p.grad for n, p in policy.named_parameters()}


@pytest.mark.parametrize("name", ["sdp", "diffpo", "dp3", "equibot"])
def test_bf16_autocast_loss_and_gradients_are_close_to_float32(name):
    overrides = SMALL_SDP if name == "sdp" else TINY_BASELINES[name]
    torch.manual_seed(0)
    policy = make_policy(name, **overrides)
    batch = make_batch(b=8, horizon=policy.config.horizon, n=policy.config.n_points, dtype=torch.float32, seed=1)
    policy.fit_normalizer(batch)
    policy.train()
    loss32, g32 = _loss_and_grads(policy, batch, autocast=False)
    loss16, g16 = _loss_and_grads(policy, batch, autocast=True)
    assert loss16.dtype == torch.float32 and torch.isfinite(loss16)
    missing = [n for n, g in g16.items() if (g is None) != (g32[n] is None)]
    assert not missing, f"gradients missing under autocast: {missing}"
    num = sum((g16[n].float() - g).square().sum() for n, g in g32.items() if g is not None)
    den = sum(g.square().sum() for g in g32.values() if g is not None)
    rel = float((num / den).sqrt())
    if name == "equibot":  # runs in full precision under autocast (its vector neurons lose their gradients in bf16)
        assert rel < 1e-6 and abs(loss16.item() - loss32.item()) < 1e-6
    else:
        assert abs(loss16.item() - loss32.item()) < 2e-2 * loss32.item()
        assert rel < 0.08, f"{name}: relative gradient error {rel:.3g} under bf16 autocast"


def test_s2_activation_under_autocast_runs_in_bf16_forward_and_backward():
    act = S2Activation(2, (10, 20))
    x = torch.randn(3000, 9, dtype=torch.float32).requires_grad_(True)  # rows that span several chunks
    ref = reference.s2_activation(act, x)
    (gref,) = torch.autograd.grad(ref.square().sum(), x)
    for path in ("forward", "forward_cm"):
        xx = x.detach().clone().requires_grad_(True)
        with torch.autocast(**BF16):
            y = act(xx) if path == "forward" else act.forward_cm(to_coeff_major(xx)).movedim(0, -1)
            with torch.no_grad():
                y_nograd = act(xx) if path == "forward" else act.forward_cm(to_coeff_major(xx)).movedim(0, -1)
        assert y.dtype == torch.bfloat16 and y_nograd.dtype == torch.bfloat16
        assert torch.allclose(y.float(), ref, atol=3e-2, rtol=3e-2), path
        assert torch.equal(y, y_nograd), path
        (g,) = torch.autograd.grad(y.float().square().sum(), xx)
        assert g.dtype == torch.float32
        assert (g - gref).norm() < 3e-2 * gref.norm(), path


def test_degree_matmul_without_graph_accepts_autocast():
    x = torch.randn(9, 50, 8)
    w = [torch.randn(8, 4) for _ in range(3)]
    b = torch.randn(4)
    ref = degree_matmul(x, w, b)
    with torch.no_grad(), torch.autocast(**BF16):
        y = degree_matmul(x, w, b)
    assert y.dtype == torch.bfloat16
    assert torch.allclose(y.float(), ref, atol=0.1, rtol=3e-2)


def test_geometry_stays_in_float32_under_autocast():
    g = torch.Generator().manual_seed(3)
    pts = torch.rand(2, 200, 3, generator=g) * 0.4 + 10.0  # far from the origin: bf16 distances would tie and swap
    idx, valid = knn(pts[:, :50], pts, 8, torch.arange(50).expand(2, 50))
    with torch.autocast(**BF16):
        idx16, valid16 = knn(pts[:, :50], pts, 8, torch.arange(50).expand(2, 50))
        assert compute_dtype(pts) == torch.bfloat16
        with full_precision(pts.device):
            assert compute_dtype(pts) == torch.float32
    assert torch.equal(idx, idx16) and torch.equal(valid, valid16)
    assert compute_dtype(pts.double()) == torch.float64
