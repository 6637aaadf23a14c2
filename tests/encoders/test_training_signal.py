"""A tiny training signal: the encoder plus a linear head on its degree-1 output learns an equivariant target."""

import torch

from sdp.encoders import SphericalEncoder


def batch(B, g, N=64, n_red=6):
    """Clouds with ``n_red`` red points among dim random colours; target: centroid of the red points minus the query."""
    xyz = torch.randn(B, N, 3, generator=g) * 0.2
    rgb = torch.rand(B, N, 3, generator=g) * 0.5
    rgb[:, :n_red] = torch.tensor([1.0, 0.0, 0.0])
    query = torch.randn(B, 1, 3, generator=g) * 0.1
    return xyz, rgb, query, xyz[:, :n_red].mean(1) - query[:, 0]


def test_encoder_learns_the_vector_to_the_red_points():
    torch.manual_seed(0)
    enc = SphericalEncoder(channels=(8, 16), out_channels=16, k=8, n_heads=4, activation="gate", n_rbf=16)
    head = torch.nn.Parameter(torch.zeros(16))  # one weight per channel on the degree-1 block: equivariant
    opt = torch.optim.Adam([*enc.parameters(), head], lr=3e-3)

    def loss(b):
        xyz, rgb, q, target = b
        pred = torch.einsum("bcv,c->bv", enc(xyz, rgb, q)[:, 0, :, 1:4], head)  # (B, C, 3) x (C,) -> (B, 3)
        return (pred - target).pow(2).sum(-1).mean()

    val = batch(64, torch.Generator().manual_seed(99))
    baseline = val[3].pow(2).sum(-1).mean()  # predicting zero
    g = torch.Generator().manual_seed(1)
    for _ in range(120):
        opt.zero_grad()
        loss(batch(16, g)).backward()
        opt.step()
    with torch.no_grad():
        final = loss(val)
    # measured: 0.047 -> about 0.003 after 120 to 200 steps (held-out clouds)
    assert final < 0.2 * baseline, (float(final), float(baseline))
