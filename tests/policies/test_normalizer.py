"""The normaliser: isotropic statistics commute with rotations, bounds are recorded, old saved policies still load."""

import pytest
import torch

from sdp.policies.normalizer import Normalizer
from sdp.so3 import rand_rotation


def test_rms_statistic_gives_unit_mean_square_norm_and_records_the_bound():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(500, 3, dtype=torch.float64, generator=g) * 0.05
    n = Normalizer({"p": ("isotropic", 3, "rms"), "q": ("isotropic", 3), "g": ("minmax", 1)})
    n.fit({"p": x, "q": x, "g": torch.linspace(-1, 3, 11)[:, None]})
    z = n.normalize("p", x)
    assert z.square().sum(-1).mean().item() == pytest.approx(1.0, rel=1e-6)
    assert n.bound("p") == pytest.approx(z.norm(dim=-1).max().item(), rel=1e-6) and n.bound("p") > 1.5
    assert n.bound("q") == pytest.approx(1.0) and n.bound("g") == pytest.approx(1.0)
    assert torch.allclose(n.unnormalize("p", z), x)
    # one number: commutes with any rotation, and rotating the data does not change the scale
    R = rand_rotation(dtype=torch.float64, generator=g)
    assert torch.allclose(n.normalize("p", x @ R.T), z @ R.T)
    m = Normalizer({"p": ("isotropic", 3, "rms")})
    m.fit({"p": x @ R.T})
    assert m.bound("p") == pytest.approx(n.bound("p"), rel=1e-9)


def test_bad_statistic_and_kind_combinations_raise():
    with pytest.raises(ValueError, match="statistic"):
        Normalizer({"p": ("isotropic", 3, "median")})
    with pytest.raises(ValueError, match="statistic"):
        Normalizer({"p": ("minmax", 3, "rms")})


def test_state_dict_without_bounds_loads_with_bound_one():
    n = Normalizer({"p": ("isotropic", 3), "g": ("minmax", 1)})
    n.fit({"p": torch.randn(10, 3), "g": torch.randn(10, 1)})
    old = {k: v for k, v in n.state_dict().items() if not k.endswith("__bound")}
    m = Normalizer({"p": ("isotropic", 3), "g": ("minmax", 1)})
    m.load_state_dict(old)
    assert m.bound("p") == 1.0 and torch.equal(m.p__scale, n.p__scale)
