"""The evaluation runner: success rates of a policy per tilt level, from fixed seeds, envs stepped in lockstep.

:func:`run_episodes` drives anything with ``config`` (``n_obs_steps`` To, ``horizon`` H, ``n_action_steps``, ``n_arms``,
optionally ``n_points``), ``reset()`` and ``predict_action(obs) -> {"action": (B, H, A, 13)}`` (docs/interfaces.md)::

    every tilt level T:  episodes e = 0 .. E-1 start from env.reset(seed = seed + e), in waves of B = n_envs envs
    each wave:           policy.reset(); each env's history holds its last To observations (the first one repeated)
    until all are done:  action = policy.predict_action(history of every env)          (one batch of B)
                         execute action[:, To-1 : To-1+n_action_steps] in every running env, then predict again
    an episode ends at its first success (success = the task's check at any step) or at the task's step limit

Episode ``e`` meets the same object placement (in the table frame) at every tilt level: only the table pose changes.
``seeds`` replaces ``seed + e`` by an explicit list (for example the seeds a demonstration file was collected with:
the replay check). ``step_api=True`` drives the policy the way a robot does, one ``select_action(observation)`` per
control step (the policy's own observation and action queues), instead of the runner's history and chunk loop.
Finished envs still appear in the batch (with their last observation) until the wave ends, so ``B`` never changes.
A policy that defines ``attach_envs(envs)`` is given the wave's environments after each reset (scripted policies that
read the simulator; in-process envs only).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .recording import save_gif, save_strip
from .scene import OVERVIEW_CAMERA
from .tasks import TASK_CLASSES

__all__ = ["run_episodes", "OBS_KEYS", "EVAL_SEED"]

log = logging.getLogger(__name__)

OBS_KEYS = ("point_cloud", "ee_pos", "ee_rot", "gripper")
EVAL_SEED = 100_000  # far from the collection seeds (0, 1, 2, ...) so that evaluation scenes are unseen


def _policy_device(policy):
    try:
        return policy.device
    except (AttributeError, StopIteration):
        return "cpu"


def run_episodes(policy, task: str, tilts: Sequence[float] = (0.0, 15.0, 30.0), episodes: int = 50,
                 seed: int = EVAL_SEED, n_envs: int | None = None, workers: int = 0, video: int = 0,
                 video_dir: str | Path | None = None, n_points: int | None = None, device=None, dtype=None,
                 progress: bool = True, env_kwargs: dict | None = None, seeds: Sequence[int] | None = None,
                 step_api: bool = False) -> dict:
    """Run ``episodes`` episodes of ``task`` per tilt level in ``tilts`` (degrees) and return the success rates.

    Args:
        policy: see the module docstring.
        seed: episode ``e`` starts from ``reset(seed=seed + e)`` at every tilt level.
        seeds: explicit episode seeds (``episodes`` of them), instead of ``seed + e``.
        step_api: call ``policy.select_action`` once per control step (see the module docstring).
        n_envs: environments stepped in lockstep (the policy's batch ``B``; default ``min(episodes, 10)``).
        workers: worker processes stepping the envs (0 or 1: in this process).
        video: record the first ``video`` episodes of each tilt level (overview camera) as GIF + PNG strip in ``video_dir``.
        n_points: points per cloud (default ``policy.config.n_points`` or 1024).
        device, dtype: of the observation tensors (default: the policy's device, float32).
        env_kwargs: more keyword arguments of the environments.

    Returns:
        ``{"task", "results": [{"tilt_deg", "episodes", "successes", "success_rate", "mean_steps", "wall_s"}, ...],
        "episodes": [{"tilt_level_deg", "episode", "seed", "success", "steps", "tilt_deg", "tilt_axis_deg"}, ...],
        "videos": [paths]}``.
    """
    import torch
    from tqdm.auto import tqdm

    if task not in TASK_CLASSES:
        raise ValueError(f"unknown task {task!r}; known tasks: {', '.join(TASK_CLASSES)}")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if seeds is not None:
        seeds = [int(s) for s in seeds]
        if len(seeds) != episodes:
            raise ValueError(f"seeds: {len(seeds)} given for {episodes} episodes")
    seed_of = (lambda e: seed + e) if seeds is None else seeds.__getitem__
    cfg = policy.config
    To, H, n_act = int(cfg.n_obs_steps), int(cfg.horizon), int(cfg.n_action_steps)
    A = TASK_CLASSES[task].n_arms
    if int(getattr(cfg, "n_arms", A)) != A:
        raise ValueError(f"policy is for {cfg.n_arms} arm(s), task {task!r} has {A}")
    start = To - 1
    if start + n_act > H:
        raise ValueError(f"n_obs_steps - 1 + n_action_steps = {start + n_act} exceeds the horizon {H}")
    N = int(n_points or getattr(cfg, "n_points", 1024))
    B = int(n_envs or min(episodes, 10))
    device = device if device is not None else _policy_device(policy)
    dtype = dtype or torch.float32
    attach = getattr(policy, "attach_envs", None)
    if attach is not None and workers > 1:
        raise ValueError("a policy with attach_envs needs the envs in this process (workers=0)")
    from .pool import make_pool

    results, records, videos = [], [], []
    for tilt in tilts:
        t0 = time.perf_counter()
        pool = make_pool(B, workers, task, float(tilt), N, env_kwargs)
        bar = tqdm(total=episodes, desc=f"eval {task} tilt {float(tilt):g}", unit="ep", disable=not progress)
        succ_tilt, steps_tilt = [], []
        try:
            for first in range(0, episodes, B):
                ids = list(range(first, min(episodes, first + B)))
                wave = [seed_of(e) for e in ids] + [seed_of(ids[0])] * (B - len(ids))
                out = pool.reset(wave)
                policy.reset()
                if attach is not None:
                    attach(pool.envs)
                hist = [deque([o] * To, maxlen=To) for o, _ in out]
                infos = [i for _, i in out]
                active = [b < len(ids) for b in range(B)]
                steps, success = [0] * B, [False] * B
                frames = {b: [pool.frame(b, OVERVIEW_CAMERA.name)] for b in range(len(ids)) if ids[b] < video}
                while any(active):
                    if step_api:  # one select_action per control step; the policy keeps its own queues
                        obs = {k: torch.from_numpy(np.stack([h[-1][k] for h in hist])).to(device=device, dtype=dtype)
                               for k in OBS_KEYS}
                        with torch.no_grad():
                            action = policy.select_action(obs)[:, None]
                        chunk = 1
                    else:
                        obs = {k: torch.from_numpy(np.stack([np.stack([h[t][k] for t in range(To)]) for h in hist]))
                               .to(device=device, dtype=dtype) for k in OBS_KEYS}
                        with torch.no_grad():
                            action = policy.predict_action(obs)["action"][:, start:]
                        chunk = n_act
                    action = action.detach().to("cpu", torch.float64).numpy()
                    if action.shape[0] != B or action.shape[1] < chunk or action.shape[2:] != (A, 13):
                        raise ValueError(f"the policy returned actions {tuple(action.shape)}, expected ({B}, {H}, {A}, 13)"
                                         f" from predict_action or ({B}, {A}, 13) from select_action")
                    for k in range(chunk):
                        stepped = pool.step(action[:, k], active)
                        for b, res in enumerate(stepped):
                            if res is None:
                                continue
                            o, _, terminated, truncated, info = res
                            hist[b].append(o)
                            steps[b] += 1
                            infos[b] = info
                            success[b] = success[b] or bool(info["success"])
                            if b in frames:
                                frames[b].append(pool.frame(b, OVERVIEW_CAMERA.name))
                            if success[b] or terminated or truncated:
                                active[b] = False
                        if not any(active):
                            break
                for b, e in enumerate(ids):
                    records.append({"tilt_level_deg": float(tilt), "episode": e, "seed": seed_of(e), "success": success[b],
                                    "steps": steps[b], "tilt_deg": infos[b].get("tilt_deg"),
                                    "tilt_axis_deg": infos[b].get("tilt_axis_deg")})
                    succ_tilt.append(success[b])
                    steps_tilt.append(steps[b])
                for b, fr in frames.items():
                    d = Path(video_dir or "videos")
                    stem = f"{task}_tilt{float(tilt):g}_ep{ids[b]}_{'success' if success[b] else 'fail'}"
                    videos.append(str(save_gif(fr, d / f"{stem}.gif", fps=10.0)))
                    save_strip(fr, d / f"{stem}.png")
                bar.update(len(ids))
                bar.set_postfix(success=f"{sum(succ_tilt)}/{len(succ_tilt)}")
        finally:
            bar.close()
            pool.close()
        k = int(sum(succ_tilt))
        results.append({"tilt_deg": float(tilt), "episodes": episodes, "successes": k, "success_rate": k / episodes,
                        "mean_steps": float(np.mean(steps_tilt)), "wall_s": round(time.perf_counter() - t0, 2)})
        log.info("%s tilt %g: %d/%d successful", task, tilt, k, episodes)
    return {"task": task, "results": results, "episodes": records, "videos": videos}
