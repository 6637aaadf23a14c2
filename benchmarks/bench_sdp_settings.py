"""Cost and float64 equivariance error of SDP's cheaper settings, side by side with the recipe in one run.

The levers of the cost issue that change the network, not its kernels: the S2 grid of the activations (or the gated
activation, exact and gridless), in the encoder and in the SDTU; the point count; the encoder's neighbours. For each
setting (``cpu-small`` plus overrides): parameters, a chunk's CPU time at batch 1 for each ``--ddim-steps`` (traced,
as deployed), a training step's CPU time (forward, backward, AdamW at ``--train-batch``), and the whole policy's
float64 equivariance error (random rotations and translations, DDIM with the initial noise rotated too; random
initialisation, so trained weights, with larger activations, show larger grid errors). Chunks and training steps are
timed round-robin over all settings (``time.process_time``, one thread by default), so a busy machine slows every
row alike; the ``x recipe`` columns divide by the first row.

    python benchmarks/bench_sdp_settings.py [--ddim-steps 2 8] [--train-batch 8] [--repeats 9] [--threads 1]
        [--setting LABEL=KEY:VALUE,KEY:VALUE ...] [--json FILE]

Whether a setting keeps the recipe's success is a training question (docs/performance.md, "Cheaper settings").
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import time

import torch

# label -> cpu-small overrides; the first row is the reference of the ratios
SETTINGS: dict[str, dict] = {
    "recipe (s2 grids (10, 20), horizon 32)": {},
    "horizon 16, 8 executed (the recipe before 2026-12-25)": {"horizon": 16, "n_action_steps": 8},
    "SDTU grid (8, 16)": {"unet_s2_res": (8, 16)},
    "SDTU gate": {"unet_activation": "gate"},
    "encoder gate": {"encoder_activation": "gate"},
    "gate everywhere": {"unet_activation": "gate", "encoder_activation": "gate"},
    "128 points": {"n_points": 128},
    "8 neighbours": {"encoder_k": 8},
    "gate everywhere, 128 points": {"unet_activation": "gate", "encoder_activation": "gate", "n_points": 128},
}


def _parse_setting(text: str) -> tuple[str, dict]:
    """``LABEL=KEY:VALUE,KEY:VALUE`` -> ``(LABEL, {KEY: VALUE})``; values as JSON where they parse, else strings."""
    label, _, rest = text.partition("=")
    out = {}
    for item in filter(None, re.split(r",(?![^\[]*\])", rest)):  # commas inside [...] belong to a value
        key, sep, value = item.partition(":")
        if not sep:
            raise SystemExit(f"--setting {text!r}: expected KEY:VALUE items, found {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return label, out


def _build(overrides: dict, dtype: torch.dtype = torch.float32):
    from sdp.policies import make_policy
    from sdp.workflows.speed import synthetic_batch

    torch.manual_seed(0)
    policy = make_policy("sdp", preset="cpu-small", **overrides).to(dtype)
    policy.fit_normalizer(synthetic_batch(policy.config, 64, torch.device("cpu"), dtype=dtype))
    return policy.eval()


def equivariance(overrides: dict, steps: int) -> float:
    """Float64 whole-policy equivariance error of ``cpu-small`` + ``overrides`` at DDIM ``steps``."""
    from sdp.policies.equivariance import policy_equivariance_error
    from sdp.workflows.speed import synthetic_batch

    policy = _build({**overrides, "num_inference_steps": steps, "jit_inference": False}, torch.float64)
    cfg = policy.config
    obs = {k: v for k, v in synthetic_batch(cfg, 1, torch.device("cpu"), torch.float64, seed=1).items()
           if k != "action"}
    noise = torch.randn(1, cfg.horizon, cfg.n_arms, 13, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    return policy_equivariance_error(policy, obs, noise)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ddim-steps", type=int, nargs="+", default=[2, 8])
    p.add_argument("--train-batch", type=int, default=8, help="batch of the timed training step (0 skips it)")
    p.add_argument("--repeats", type=int, default=9)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--setting", action="append", metavar="LABEL=KEY:VALUE,...",
                   help="a setting to measure (repeatable; default: the built-in list, the recipe first)")
    p.add_argument("--json", metavar="FILE", help="also write the rows to this JSON file")
    a = p.parse_args(argv)

    from sdp.workflows.speed import bench_optimizer, count_parameters, interleaved_latency, synthetic_batch

    torch.set_num_threads(a.threads)
    settings = dict(map(_parse_setting, a.setting)) if a.setting else SETTINGS
    policies = {label: _build(o) for label, o in settings.items()}
    load0 = os.getloadavg()[0]
    runs = [(policies[label], k) for label in settings for k in a.ddim_steps]
    lat = interleaved_latency(runs, repeats=a.repeats)
    chunk = {(label, k): lat[i * len(a.ddim_steps) + j][1]
             for i, label in enumerate(settings) for j, k in enumerate(a.ddim_steps)}
    train = {}
    if a.train_batch:
        steps = {}
        for label, policy in policies.items():
            batch = synthetic_batch(policy.config, a.train_batch, torch.device("cpu"), seed=2)
            opt = bench_optimizer(policy)

            def step(policy=policy, batch=batch, opt=opt):
                opt.zero_grad(set_to_none=True)
                policy.compute_loss(batch).backward()
                opt.step()

            policy.train()
            step()
            steps[label] = step
        times = {label: [] for label in settings}
        for _ in range(max(3, a.repeats // 3)):
            for label, step in steps.items():
                c0 = time.process_time()
                step()
                times[label].append(time.process_time() - c0)
        train = {label: statistics.median(v) for label, v in times.items()}
    errors = {label: equivariance(o, max(a.ddim_steps)) for label, o in settings.items()}

    first = next(iter(settings))
    head = "| setting | parameters | " + " | ".join(f"chunk K={k}, CPU ms | x recipe" for k in a.ddim_steps)
    head += f" | train step B={a.train_batch}, CPU ms | x recipe" if train else ""
    head += f" | float64 policy error (K={max(a.ddim_steps)}) |"
    cols = head.count("|") - 1
    print(f"cpu-small, {a.threads} thread(s), load average {load0:.2f} before / {os.getloadavg()[0]:.2f} after, "
          f"median CPU time of {a.repeats} round-robin chunks")
    print(head)
    print("|" + "---|" * cols)
    rows = []
    for label in settings:
        row = {"setting": label, "overrides": settings[label],  # tuples are written as JSON lists
               "parameters": count_parameters(policies[label]), "equivariance_error": errors[label],
               "chunk_cpu_ms": {str(k): 1e3 * chunk[label, k] for k in a.ddim_steps}}
        line = f"| {label} | {row['parameters'] / 1e6:.2f} M | "
        line += " | ".join(f"{1e3 * chunk[label, k]:.1f} | {chunk[label, k] / chunk[first, k]:.2f}"
                           for k in a.ddim_steps)
        if train:
            row["train_step_cpu_ms"] = 1e3 * train[label]
            line += f" | {1e3 * train[label]:.0f} | {train[label] / train[first]:.2f}"
        line += f" | {errors[label]:.1e} |"
        print(line)
        rows.append(row)
    if a.json:
        from pathlib import Path

        from sdp._atomic import atomic_write_bytes

        atomic_write_bytes(Path(a.json), json.dumps({"threads": a.threads, "load_average": load0, "rows": rows},
                                                    indent=1).encode())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
