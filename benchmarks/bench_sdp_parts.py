"""CPU time of SDP's parts, fast path against reference path in the same process, interleaved.

Parts: the encoder and one SDTU denoising step (on the cached condition) at batch 1 and at the training batch, a whole
action chunk (DDIM, ``--steps``), and forward + backward of encoder and SDTU at the training batch. Each timing is the
median of ``--repeats`` process-CPU-time measurements (``time.process_time``, one thread by default), which a shared
machine inflates far less than wall time; fast and reference runs alternate so both see the same machine state.

    python benchmarks/bench_sdp_parts.py [--preset cpu-small] [--threads 1] [--repeats 15] [--train-batch 32]
        [--no-reference]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from sdp.denoisers.reference import sdtu as sdtu_reference
from sdp.encoders import reference as encoder_reference
from sdp.policies import reference as policy_reference


def cpu_time(fn) -> float:
    c0 = time.process_time()
    fn()
    return time.process_time() - c0


def interleaved(fns: dict, repeats: int, warmup: int = 2) -> dict[str, float]:
    """Median CPU seconds of every function in ``fns``, run round-robin ``repeats`` times after ``warmup`` rounds."""
    for _ in range(warmup):
        for f in fns.values():
            f()
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            times[k].append(cpu_time(f))
    return {k: statistics.median(v) for k, v in times.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="cpu-small")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--steps", type=int, default=8, help="DDIM steps of the chunk")
    p.add_argument("--train-batch", type=int, default=32, help="batch of the forward + backward rows (0 skips them)")
    p.add_argument("--malloc-tuning", action="store_true")
    p.add_argument("--no-reference", action="store_true",
                   help="time the fast paths only (the paper preset's reference is slow)")
    a = p.parse_args(argv)

    from sdp.policies import make_policy
    from sdp.policies.validation import validate_batch
    from sdp.workflows.speed import synthetic_batch, tune_malloc

    torch.set_num_threads(a.threads)
    if a.malloc_tuning:
        tune_malloc()
    torch.manual_seed(0)
    policy = make_policy("sdp", preset=a.preset, num_inference_steps=a.steps)
    cfg, dev = policy.config, torch.device("cpu")
    policy.fit_normalizer(synthetic_batch(cfg, 64, dev))
    policy.eval()
    obs = {k: v for k, v in synthetic_batch(cfg, 1, dev, seed=1).items() if k != "action"}
    can = policy._canonical(validate_batch(obs, cfg, with_action=False))
    enc, den = policy.encoder, policy.denoiser
    xyz, rgb, query = can["xyz"][:, -1], can["rgb"][:, -1], can["query"]
    scene = policy._scene_condition(can).detach()
    proj = den.project_condition(scene)
    x = torch.randn(1, cfg.horizon, den.in_channels, scene.shape[-1])
    t = torch.tensor([50])

    def no_grad(fn):
        def run():
            with torch.no_grad():
                fn()
        return run

    rows = {
        "encoder B=1": (no_grad(lambda: enc(xyz, rgb, query)),
                        no_grad(lambda: encoder_reference.spherical_encoder(enc, xyz, rgb, query))),
        "SDTU step B=1": (no_grad(lambda: den(x, t, projected=proj)),
                          no_grad(lambda: sdtu_reference(den, x, t, scene))),
        f"chunk K={a.steps} B=1": (no_grad(lambda: policy.predict_action(obs)),
                                   no_grad(lambda: policy_reference.predict_action(policy, obs))),
    }
    if a.train_batch:
        batch = synthetic_batch(cfg, a.train_batch, dev, seed=2)
        cb = policy._canonical(validate_batch(batch, cfg, with_action=True))
        xb = torch.randn(a.train_batch, cfg.horizon, den.in_channels, scene.shape[-1])
        tb = torch.randint(0, 100, (a.train_batch,))
        sb = policy._scene_condition(cb).detach()
        xyzb, rgbb, qb = cb["xyz"][:, -1], cb["rgb"][:, -1], cb["query"]

        def fb(fn):
            def run():
                policy.zero_grad(set_to_none=True)
                fn().square().mean().backward()
            return run

        pb = den.project_condition(sb)
        rows[f"encoder B={a.train_batch}"] = (no_grad(lambda: enc(xyzb, rgbb, qb)), None)
        rows[f"SDTU step B={a.train_batch}"] = (no_grad(lambda: den(xb, tb, projected=pb)), None)
        rows[f"encoder fwd+bwd B={a.train_batch}"] = (fb(lambda: enc(xyzb, rgbb, qb)), None)
        rows[f"SDTU fwd+bwd B={a.train_batch}"] = (fb(lambda: den(xb, tb, sb)),
                                                   fb(lambda: sdtu_reference(den, xb, tb, sb)))
    print(f"preset {a.preset}, {torch.get_num_threads()} thread(s), load average {os.getloadavg()[0]:.2f}; "
          f"median CPU ms of {a.repeats}")
    print(f"{'part':<26} {'fast':>9} {'reference':>10} {'speed-up':>9}")
    for name, (fast, ref) in rows.items():
        fns = {"fast": fast} if ref is None or a.no_reference else {"fast": fast, "ref": ref}
        reps = a.repeats if "B=1" in name else max(3, a.repeats // 5)
        m = interleaved(fns, reps)
        r = m.get("ref")
        line = f"{name:<26} {m['fast'] * 1e3:9.2f} "
        line += f"{r * 1e3:10.2f} {r / m['fast']:8.2f}x" if r is not None else f"{'-':>10} {'-':>9}"
        print(line)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
