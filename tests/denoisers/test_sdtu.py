import pytest
import torch

from sdp.denoisers import SDTU
from sdp.denoisers.reference import sdtu as sdtu_reference
from sdp.so3 import num_coeffs
from sdp.so3.testing import assert_equivariant, equivariance_error

D64 = torch.float64
K = num_coeffs(2)


def make(activation="gate", **kw):
    torch.manual_seed(0)
    return SDTU(5, 5, 12, lmax=2, dims=(8, 16, 24), time_channels=8, activation=activation, **kw).double()


def inputs(b=2, t=16):
    return torch.randn(b, t, 5, K, dtype=D64), torch.tensor([3, 70][:b]), torch.randn(b, 12, K, dtype=D64)


def test_exact_equivariance_with_gate():
    m = make("gate")
    x, t, s = inputs()
    assert_equivariant(lambda x, s: m(x, t, s), (x, s), ("sph", "sph"), "sph")


def test_s2_activation_error_is_small_and_shrinks():
    x, t, s = inputs()
    errs = []
    for res in [(8, 16), (12, 24), (16, 32)]:
        m = make("s2", s2_res=res)
        errs.append(equivariance_error(lambda x, s, m=m: m(x, t, s), (x, s), ("sph", "sph"), "sph")["output"])
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-6, errs


def test_cached_condition_projection_matches_direct_path():
    m = make("s2")
    x, t, s = inputs()
    assert torch.allclose(m(x, t, s), m(x, t, projected=m.project_condition(s)), atol=1e-12)


@pytest.mark.parametrize("activation", ["gate", "s2", "separable"])
def test_degree_zero_output_depends_on_trajectory_geometry(activation):
    """docs/design.md rule 10: the gripper (degree 0) prediction must see where the trajectory goes."""
    m = make(activation)
    x, t, s = inputs()
    x2 = x.clone()
    x2[..., :4, 1:4] += 0.5 * torch.randn_like(x2[..., :4, 1:4])  # move positions/rotations (degree 1) only
    d = (m(x, t, s)[..., 4, 0] - m(x2, t, s)[..., 4, 0]).abs().max()
    assert d > 1e-4, d


def test_shapes_and_errors():
    m = make()
    x, t, s = inputs(b=1, t=8)
    assert m(x, t[:1], s[:1]).shape == (1, 8, 5, K)
    with pytest.raises(ValueError, match="divisible by 4"):
        m(torch.randn(1, 6, 5, K, dtype=D64), t[:1], s[:1])
    with pytest.raises(ValueError, match="scene condition"):
        m(x, t[:1], torch.randn(1, 3, K, dtype=D64))


def test_gradients_reach_every_parameter():
    m = make("s2")
    x, t, s = inputs()
    m(x, t, s).pow(2).sum().backward()
    missing = [n for n, p in m.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert not missing, missing


@pytest.mark.parametrize("activation", ["s2", "gate", "separable"])
def test_fast_path_matches_reference_path_values_and_gradients(activation):
    """The coefficient-major fast path equals the plain layer-by-layer path (float64), with and without autograd."""
    m = make(activation)
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.2 * torch.randn_like(p))
    x, t, s = inputs()
    ref = sdtu_reference(m, x, t, s)
    with torch.no_grad():
        assert torch.allclose(m(x, t, s), ref, atol=1e-12, rtol=1e-10)
    params = list(m.parameters())
    gy = torch.randn_like(ref)
    s = s.clone().requires_grad_(True)
    g_ref = torch.autograd.grad(sdtu_reference(m, x, t, s), [s, *params], gy)
    g_fast = torch.autograd.grad(m(x, t, s), [s, *params], gy)
    for a, b in zip(g_fast, g_ref):
        assert torch.allclose(a, b, atol=1e-11, rtol=1e-9)


def test_time_projection_of_several_steps_at_once():
    m = make("s2")
    x, t, s = inputs()
    steps = torch.tensor([90, 90, 40, 40])  # two denoising steps of a batch of two, projected in one call
    both = m.project_time(steps)
    projected = m.project_condition(s)
    for i, tt in enumerate([torch.tensor([90, 90]), torch.tensor([40, 40])]):
        tp = [p[2 * i: 2 * i + 2] for p in both]
        assert torch.allclose(m(x, tt, projected=projected, time_projected=tp), sdtu_reference(m, x, tt, s),
                              atol=1e-12)


def _with_random_gains(m):
    with torch.no_grad():  # the gains start at zero; make them matter
        for b in m.res_blocks():
            b.time_proj.weight[2 * b.out_channels:].normal_(0, 0.5)
    return m


def test_time_gain_is_exactly_equivariant_and_fast_path_equals_reference():
    m = _with_random_gains(make("gate", time_gain=True))
    x, t, s = inputs()
    assert_equivariant(lambda x, s: m(x, t, s), (x, s), ("sph", "sph"), "sph")
    assert torch.allclose(m(x, t, s), sdtu_reference(m, x, t, s), atol=1e-12)
    assert torch.allclose(m(x, t, projected=m.project_condition(s), time_projected=m.project_time(t)),
                          sdtu_reference(m, x, t, s), atol=1e-12)


def test_time_gain_scales_vector_features_with_the_diffusion_step():
    """Without the gain, the degree >= 1 part of every SFiLM ignores the step; with it the step reaches it directly."""
    plain, gained = make("gate"), _with_random_gains(make("gate", time_gain=True))
    assert plain.res_blocks()[0].time_proj.out_features == 2 * 8
    assert gained.res_blocks()[0].time_proj.out_features == 2 * 8 + 2 * 8
    x, t, s = inputs()
    zero = make("gate", time_gain=True)  # plain's weights and zero gains: the same function as without them
    state = plain.state_dict()
    for k, v in zero.state_dict().items():
        if k.endswith("time_proj.weight"):
            state[k] = torch.cat([state[k], torch.zeros(v.shape[0] - state[k].shape[0], v.shape[1], dtype=D64)])
    zero.load_state_dict(state)
    assert torch.allclose(zero(x, t, s), plain(x, t, s), atol=1e-12)
    film = gained.res_blocks()[0].film
    h = torch.randn(2, 16, 8, K, dtype=D64)
    cond = film.project(s)[:, None]
    g1, g2 = torch.zeros(2, 1, 8, 2, dtype=D64), torch.ones(2, 1, 8, 2, dtype=D64)
    d = film.modulate(h, cond, g2) - film.modulate(h, cond, g1)
    assert torch.allclose(d[..., 1:], h[..., 1:]) and d[..., 0].abs().max() == 0  # s_l h_l on l >= 1 only
