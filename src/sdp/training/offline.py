"""Offline action metrics: how far a policy's *sampled* chunks are from the demonstrations on held-out windows.

Closed-loop success is the number that matters but it is slow and noisy; these metrics are cheap and tell fitting
apart from executing. For every window of a fixed set (:func:`select_windows`), the policy samples an action chunk
from the window's observations with the sampler it will run (``predict_action``, a fixed noise generator, so two
checkpoints meet the same noise), and each predicted step ``h`` is compared with the demonstrated action ``h``:

- ``position_cm``: distance between the predicted and demonstrated gripper positions (world frame), centimetres;
- ``rotation_deg``: angle of ``R_pred^T R_demo`` (geodesic distance on SO(3)), degrees;
- ``gripper_agreement``: fraction of steps where both commands are on the same side of the threshold (open / close).

Averages are over windows, arms and the *executed* steps ``To - 1 .. To - 2 + n_action_steps`` (what the runner
sends to the robot); ``per_step`` holds the average of every horizon step. All three are invariant to a rotation of
the whole scene, so they are comparable between tilted and flat data.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import torch

__all__ = ["select_windows", "action_errors", "offline_metrics", "METRIC_NAMES"]

METRIC_NAMES = ("position_cm", "rotation_deg", "gripper_agreement")


def select_windows(n_windows: int, count: int) -> np.ndarray:
    """``min(count, n_windows)`` window indices spread evenly over ``range(n_windows)`` (first and last included)."""
    if n_windows < 1 or count < 1:
        raise ValueError(f"need n_windows >= 1 and count >= 1, got {n_windows}, {count}")
    if count >= n_windows:
        return np.arange(n_windows)
    return np.unique(np.round(np.linspace(0, n_windows - 1, count)).astype(np.int64))


def action_errors(pred: torch.Tensor, target: torch.Tensor, gripper_threshold: float = 0.0) -> dict[str, torch.Tensor]:
    """Per-step errors of world-frame action chunks ``pred, target (B, H, A, 13)`` (layout ``[p, r0, r1, r2, g]``).

    Returns ``position_cm``, ``rotation_deg`` and ``gripper_agreement`` (1.0 where both gripper commands are on the
    same side of ``gripper_threshold``), each ``(B, H, A)`` float64.
    """
    if pred.shape != target.shape or pred.shape[-1] != 13:
        raise ValueError(f"action_errors: pred {tuple(pred.shape)} and target {tuple(target.shape)} must be equal "
                         f"(B, H, A, 13)")
    pred, target = pred.detach().to(torch.float64), target.detach().to(torch.float64)
    pos = (pred[..., :3] - target[..., :3]).norm(dim=-1) * 100.0
    Rp = pred[..., 3:12].unflatten(-1, (3, 3)).transpose(-1, -2)  # columns were stored one after the other
    Rt = target[..., 3:12].unflatten(-1, (3, 3)).transpose(-1, -2)
    cos = (((Rp.transpose(-1, -2) @ Rt).diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0).clamp(-1.0, 1.0)
    rot = torch.rad2deg(torch.arccos(cos))
    grip = ((pred[..., 12] > gripper_threshold) == (target[..., 12] > gripper_threshold)).to(torch.float64)
    return {"position_cm": pos, "rotation_deg": rot, "gripper_agreement": grip}


@torch.no_grad()
def offline_metrics(policy, dataset, windows: np.ndarray | None = None, batch_size: int = 16, seed: int = 0,
                    gripper_threshold: float = 0.0, with_loss: bool = True) -> dict[str, Any]:
    """Offline metrics of ``policy`` (anything with ``config`` and ``predict_action``) on ``dataset`` windows.

    Args:
        windows: window indices (default: 64 of :func:`select_windows`).
        batch_size: windows per ``predict_action`` call.
        seed: seed of the sampling noise (a ``torch.Generator``), the same for every call with the same arguments.
        gripper_threshold: command separating open from closed (0 for commands in [-1, 1]).
        with_loss: also the policy's training loss on these windows (``loss``; with the torch generator seeded, so
            the same for two calls).

    Returns ``{"windows": n, "position_cm", "rotation_deg", "gripper_agreement"`` (averages over the executed steps),
    ``"per_step": {name: [H values]}``, ``"loss"`` (if asked)``}``.
    """
    cfg = policy.config
    windows = select_windows(len(dataset), 64) if windows is None else np.asarray(windows, dtype=np.int64)
    start, n_act = int(cfg.n_obs_steps) - 1, int(cfg.n_action_steps)
    device = next(policy.parameters()).device
    dtype = next(policy.parameters()).dtype
    was_training = policy.training
    policy.eval()
    if getattr(cfg, "jit_inference", False):  # weights change between calls during training: a trace would be
        policy.config = dataclasses.replace(cfg, jit_inference=False)  # recorded anew each time (slower than eager)
    gen = torch.Generator().manual_seed(seed)
    sums: dict[str, list[torch.Tensor]] = {k: [] for k in METRIC_NAMES}
    losses = []
    try:
        for i in range(0, len(windows), batch_size):
            batch = dataset.get_batch(windows[i: i + batch_size])
            batch = {k: v.to(device=device, dtype=dtype) for k, v in batch.items()}
            obs = {k: v for k, v in batch.items() if k != "action"}
            pred = policy.predict_action(obs, generator=gen)["action"]
            for k, v in action_errors(pred, batch["action"], gripper_threshold).items():
                sums[k].append(v.cpu())
            if with_loss:
                state = torch.random.get_rng_state()
                torch.manual_seed(seed + i)
                try:
                    losses.append(float(policy.compute_loss(batch)) * len(obs["ee_pos"]))
                finally:
                    torch.random.set_rng_state(state)
    finally:
        policy.train(was_training)
        policy.config = cfg
    out: dict[str, Any] = {"windows": int(len(windows))}
    per_step = {}
    for k, parts in sums.items():
        v = torch.cat(parts)  # (W, H, A)
        out[k] = float(v[:, start: start + n_act].mean())
        per_step[k] = [float(x) for x in v.mean(dim=(0, 2))]
    out["per_step"] = per_step
    if with_loss:
        out["loss"] = sum(losses) / len(windows)
    for k in METRIC_NAMES:
        if not math.isfinite(out[k]):
            raise FloatingPointError(f"offline metric {k} is {out[k]}")
    return out
