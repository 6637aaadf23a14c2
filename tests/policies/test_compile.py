"""``torch.compile`` of the training loss (``sdp train --compile``): one graph for the whole network, same values.

Dynamo's ``eager`` backend captures the graphs without generating code, so this checks what any backend would see:
the only graph breaks are the input checks at the start of the loss (data-dependent validation, run eagerly).
"""

import pytest
import torch
from policy_fixtures import SMALL_SDP, TINY_BASELINES, make_batch

from sdp.policies import make_policy
from sdp.training.compile import compile_loss

VALIDATION_BREAKS = 6  # validate_batch: finiteness and rotation checks that read tensor values (5 today)


def _loss_and_grads(policy, fn, batch):
    policy.zero_grad(set_to_none=True)
    torch.manual_seed(3)
    loss = fn(batch)
    loss.backward()
    return loss.detach(), [p.grad.clone() for p in policy.parameters() if p.grad is not None]


@pytest.mark.parametrize("name", ["sdp", "diffpo"])
def test_compiled_loss_has_no_graph_break_in_the_network_and_equals_eager(name):
    torch._dynamo.reset()
    overrides = SMALL_SDP if name == "sdp" else TINY_BASELINES[name]
    torch.manual_seed(0)
    policy = make_policy(name, **overrides)
    batch = make_batch(b=4, horizon=policy.config.horizon, n=policy.config.n_points, dtype=torch.float32)
    policy.fit_normalizer(batch)
    policy.train()
    with torch.no_grad():  # what compile_loss does first: the constant tables exist before tracing
        policy.compute_loss(batch)
    torch.manual_seed(3)
    explanation = torch._dynamo.explain(policy.compute_loss)(batch)
    reasons = [str(b.reason) for b in explanation.break_reasons]
    assert explanation.graph_break_count <= VALIDATION_BREAKS, reasons
    assert all("validation.py" in "".join(str(f) for f in b.user_stack) for b in explanation.break_reasons), reasons
    torch._dynamo.reset()
    loss, grads = _loss_and_grads(policy, policy.compute_loss, batch)
    closs, cgrads = _loss_and_grads(policy, compile_loss(policy.compute_loss, batch, "eager"), batch)
    assert torch.allclose(closs, loss, rtol=1e-5, atol=1e-7)
    assert len(cgrads) == len(grads)
    for g, c in zip(grads, cgrads):
        assert torch.allclose(c, g, rtol=1e-4, atol=1e-6)
