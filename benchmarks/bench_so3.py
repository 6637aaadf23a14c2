"""Forward and backward time of every ``sdp.so3`` layer at a realistic size, and the S2 activation's equivariance error.

Size: batch 32 x horizon 16, 128 channels, L = 2 (the SDTU's working size). Prints two tables.

    python benchmarks/bench_so3.py [--threads 2] [--repeats 10]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from sdp import so3
from sdp.so3 import reference as so3_reference
from sdp.so3.testing import equivariance_error


def timed(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--horizon", type=int, default=16)
    p.add_argument("--channels", type=int, default=128)
    p.add_argument("--lmax", type=int, default=2)
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    b, t, c, L = args.batch, args.horizon, args.channels, args.lmax
    k = so3.num_coeffs(L)
    x = torch.randn(b, t, c, k, requires_grad=True)
    cond = torch.randn(b, 1, c, k)
    layers = {
        "SO3Linear": (so3.SO3Linear(c, c, L), lambda m: m(x)),
        "SO3Linear (reference)": (so3.SO3Linear(c, c, L), lambda m: so3_reference.so3_linear(m, x)),
        "SO3RMSNorm": (so3.SO3RMSNorm(c, L), lambda m: m(x)),
        "GatedActivation": (so3.GatedActivation(c, L), lambda m: m(x)),
        "S2Activation (8,16)": (so3.S2Activation(L, (8, 16)), lambda m: m(x)),
        "S2Activation (12,24)": (so3.S2Activation(L, (12, 24)), lambda m: m(x)),
        "S2Activation (16,32)": (so3.S2Activation(L, (16, 32)), lambda m: m(x)),
        "SeparableS2Activation (16,32)": (so3.SeparableS2Activation(L, (16, 32)), lambda m: m(x)),
        "SphericalFiLM": (so3.SphericalFiLM(c, c, L), lambda m: m(x, cond)),
        "SphericalConv1d k=5": (so3.SphericalConv1d(c, c, L, 5), lambda m: m(x)),
        "SphericalConv1d k=5 (reference)": (so3.SphericalConv1d(c, c, L, 5),
                                             lambda m: so3_reference.spherical_conv1d(m, x)),
        "SphericalDownsample1d": (so3.SphericalDownsample1d(c, L), lambda m: m(x)),
        "SphericalUpsample1d": (so3.SphericalUpsample1d(c, L), lambda m: m(x)),
    }
    print(f"threads={torch.get_num_threads()}  x: (B={b}, T={t}, C={c}, K={k}) float32")
    print(f"{'layer':<34} {'forward ms':>10} {'backward ms':>12}")
    for name, (m, f) in layers.items():
        fwd = timed(lambda m=m, f=f: f(m), args.repeats)

        def fb(m=m, f=f):
            x.grad = None
            f(m).sum().backward()

        bwd = timed(fb, args.repeats) - fwd
        print(f"{name:<34} {fwd * 1e3:10.2f} {bwd * 1e3:12.2f}")
    print()
    print("S2 activation equivariance error (float64, unit-variance inputs, relative max error)")
    print(f"{'grid (beta, alpha)':<20} {'points':>6} {'gauss':>10} {'soft (e3nn)':>12}")
    xd = torch.randn(64, 16, k, dtype=torch.float64)
    for res in [(6, 12), (8, 16), (10, 20), (12, 24), (16, 32), (20, 40)]:
        errs = []
        for q in ("gauss", "soft"):
            try:
                m = so3.S2Activation(L, res, quadrature=q)
                errs.append(f"{equivariance_error(m, (xd,), ('sph',), 'sph')['output']:.2e}")
            except ValueError:
                errs.append("-")
        print(f"{str(res):<20} {res[0] * res[1]:>6} {errs[0]:>10} {errs[1]:>12}")


if __name__ == "__main__":
    main()
