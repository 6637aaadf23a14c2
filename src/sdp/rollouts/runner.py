"""The evaluation runner: success rates of a policy per tilt level, from fixed seeds, envs stepped in lockstep.

:func:`run_episodes` drives anything with ``config`` (``n_obs_steps`` To, ``horizon`` H, ``n_action_steps``, ``n_arms``,
optionally ``n_points``), ``reset()`` and ``predict_action(obs) -> {"action": (B, H, A, 13)}`` (docs/interfaces.md)::

    every tilt level T:  episodes e = 0 .. E-1 start from env.reset(seed = seed + e), in waves of B = n_envs envs
    each wave:           policy.reset(); each env's history holds its last To observations (the first one repeated)
    until all are done:  action = policy.predict_action(history of every env)          (one batch of B)
                         execute action[:, To-1 : To-1+n_action_steps] in every running env, then predict again
    an episode ends when the success rule holds (:mod:`sdp.envs.success`: the task's check held 10 steps, objects
    not in free flight) or at the task's step limit; its record keeps the instantaneous test too (``success_hold1``)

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sdp.envs.scene import OVERVIEW_CAMERA
from sdp.envs.seeds import EVAL_SEED
from sdp_client.keys import OBS_KEYS

from .recording import caption_frames, save_gif, save_mp4, save_strip, video_caption

__all__ = ["run_episodes", "OBS_KEYS", "EVAL_SEED"]

log = logging.getLogger(__name__)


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
        video: record the first ``video`` episodes of each tilt level (overview camera) as GIF, PNG strip and
            captioned MP4 in ``video_dir``.
        n_points: points per cloud (default ``policy.config.n_points`` or 1024).
        device, dtype: of the observation tensors (default: the policy's device, float32).
        env_kwargs: more keyword arguments of the environments.

    Returns:
        ``{"task", "results": [{"tilt_deg", "episodes", "successes", "success_rate", "mean_steps", "wall_s"}, ...],
        "episodes": [{"tilt_level_deg", "episode", "seed", "success", "steps", "tilt_deg", "tilt_axis_deg",
        "success_hold1", "success_step", "first_check_step", "phases"}, ...],
        "videos": [paths]}``.
    """
    s = _settings(policy, task, episodes, seed, seeds, n_envs, workers, n_points, device, dtype, step_api)
    results, records, videos = [], [], []
    for tilt in tilts:
        results.append(_run_tilt(policy, s, task, tilt, episodes, workers, env_kwargs, video, video_dir, progress,
                                 records, videos))
    return {"task": task, "results": results, "episodes": records, "videos": videos}


@dataclass
class _Settings:
    """What every wave of one :func:`run_episodes` call uses, checked and derived from its arguments.

    Attributes:
        To, H, n_act, A: the policy's ``n_obs_steps``, ``horizon``, ``n_action_steps`` and the task's arms.
        N: points per cloud; B: environments per wave (the policy's batch).
        device, dtype: of the observation tensors; seed_of: episode index -> reset seed.
        attach: the policy's ``attach_envs`` or ``None``; step_api: drive ``select_action`` per control step.
    """

    To: int
    H: int
    n_act: int
    A: int
    N: int
    B: int
    device: Any
    dtype: Any
    seed_of: Callable[[int], int]
    attach: Callable | None
    step_api: bool

    @property
    def start(self) -> int:
        """Index of the first executed step of a predicted chunk (the latest observation's step, ``To - 1``)."""
        return self.To - 1


def _settings(policy, task: str, episodes: int, seed: int, seeds: Sequence[int] | None, n_envs: int | None,
              workers: int, n_points: int | None, device, dtype, step_api: bool) -> _Settings:
    """Check the arguments of :func:`run_episodes` against each other, the task and the policy's config (raising
    ``ValueError`` with the reason) and return the settings the waves use."""
    import torch

    from sdp.envs import task_spec

    spec = task_spec(task)  # raises for an unknown task, or one that cannot run here
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if seeds is not None:
        seeds = [int(s) for s in seeds]
        if len(seeds) != episodes:
            raise ValueError(f"seeds: {len(seeds)} given for {episodes} episodes")
    seed_of = (lambda e: seed + e) if seeds is None else seeds.__getitem__
    cfg = policy.config
    To, H, n_act = int(cfg.n_obs_steps), int(cfg.horizon), int(cfg.n_action_steps)
    A = spec.n_arms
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
    return _Settings(To, H, n_act, A, N, B, device, dtype, seed_of, attach, step_api)


@dataclass
class _Wave:
    """The episodes of one wave while they run: ``ids`` (episode indices; slots ``len(ids) .. B - 1`` are padding that
    never runs) and per slot ``b`` the observation history, last info, running flag, steps, success and, for
    recorded episodes, the overview frames."""

    ids: list[int]
    hist: list[deque]
    infos: list[dict]
    active: list[bool]
    steps: list[int]
    success: list[bool]
    frames: dict[int, list]

    def advance(self, b: int, result: tuple, pool) -> None:
        """Take slot ``b``'s step ``result`` (``obs, reward, terminated, truncated, info``): history, counts, success,
        frame; the episode stops at its first success or when the env ends it."""
        o, _, terminated, truncated, info = result
        self.hist[b].append(o)
        self.steps[b] += 1
        self.infos[b] = info
        self.success[b] = self.success[b] or bool(info["success"])
        if b in self.frames:
            self.frames[b].append(pool.frame(b, OVERVIEW_CAMERA.name))
        if self.success[b] or terminated or truncated:
            self.active[b] = False


def _start_wave(policy, s: _Settings, pool, ids: list[int], video: int) -> _Wave:
    """Reset every slot of ``pool`` (the padding slots with the first episode's seed), the policy, and hand the
    envs to ``attach_envs``; returns the wave with each history filled with its first observation."""
    wave_seeds = [s.seed_of(e) for e in ids] + [s.seed_of(ids[0])] * (s.B - len(ids))
    out = pool.reset(wave_seeds)
    policy.reset()
    if s.attach is not None:
        s.attach(pool.envs)
    return _Wave(ids=ids, hist=[deque([o] * s.To, maxlen=s.To) for o, _ in out], infos=[i for _, i in out],
                 active=[b < len(ids) for b in range(s.B)], steps=[0] * s.B, success=[False] * s.B,
                 frames={b: [pool.frame(b, OVERVIEW_CAMERA.name)] for b in range(len(ids)) if ids[b] < video})


def _next_actions(policy, s: _Settings, hist: list[deque]) -> tuple[np.ndarray, int]:
    """Ask the policy for the next actions of every slot; returns ``(actions (B, >= chunk, A, 13) float64, chunk)``,
    the steps to execute: ``select_action`` on the latest observations (``chunk = 1``) with ``step_api``, else
    ``predict_action`` on the ``To``-step histories, from index ``To - 1`` on (``chunk = n_action_steps``)."""
    import torch

    if s.step_api:  # one select_action per control step; the policy keeps its own queues
        obs = {k: torch.from_numpy(np.stack([h[-1][k] for h in hist])).to(device=s.device, dtype=s.dtype)
               for k in OBS_KEYS}
        with torch.no_grad():
            action = policy.select_action(obs)[:, None]
        chunk = 1
    else:
        obs = {k: torch.from_numpy(np.stack([np.stack([h[t][k] for t in range(s.To)]) for h in hist]))
               .to(device=s.device, dtype=s.dtype) for k in OBS_KEYS}
        with torch.no_grad():
            action = policy.predict_action(obs)["action"][:, s.start:]
        chunk = s.n_act
    action = action.detach().to("cpu", torch.float64).numpy()
    B, A = s.B, s.A
    if action.shape[0] != B or action.shape[1] < chunk or action.shape[2:] != (A, 13):
        raise ValueError(f"the policy returned actions {tuple(action.shape)}, expected ({B}, {s.H}, {A}, 13)"
                         f" from predict_action or ({B}, {A}, 13) from select_action")
    return action, chunk


def _execute(pool, wave: _Wave, action: np.ndarray, chunk: int) -> None:
    """Step the running slots through the first ``chunk`` actions of ``action (B, >= chunk, A, 13)``, one control
    step at a time, stopping early once no slot runs."""
    for k in range(chunk):
        stepped = pool.step(action[:, k], wave.active)
        for b, res in enumerate(stepped):
            if res is not None:
                wave.advance(b, res, pool)
        if not any(wave.active):
            break


def _run_wave(policy, s: _Settings, pool, ids: list[int], video: int) -> _Wave:
    """Run the episodes ``ids`` in lockstep until all have ended; returns the finished wave."""
    wave = _start_wave(policy, s, pool, ids, video)
    while any(wave.active):
        action, chunk = _next_actions(policy, s, wave.hist)
        _execute(pool, wave, action, chunk)
    return wave


def _save_videos(wave: _Wave, task: str, tilt: float, video_dir: str | Path | None) -> list[str]:
    """Write the wave's recorded episodes as GIF, PNG strip and MP4 (with :func:`video_caption` in a band under the
    frames) into ``video_dir`` (default ``videos``); returns the GIF paths. Without imageio-ffmpeg the MP4s are left
    out, with a warning."""
    paths = []
    for b, fr in wave.frames.items():
        d = Path(video_dir or "videos")
        stem = f"{task}_tilt{float(tilt):g}_ep{wave.ids[b]}_{'success' if wave.success[b] else 'fail'}"
        paths.append(str(save_gif(fr, d / f"{stem}.gif", fps=10.0)))
        save_strip(fr, d / f"{stem}.png")
        text = video_caption(task, tilt, wave.infos[b].get("tilt_deg"), wave.success[b], wave.ids[b])
        try:
            save_mp4(caption_frames(fr, text, (90, 220, 90) if wave.success[b] else (235, 80, 70)),
                     d / f"{stem}.mp4", fps=10.0)
        except ImportError as e:
            log.warning("no MP4 written (%s): pip install imageio imageio-ffmpeg", e)
    return paths


def _run_tilt(policy, s: _Settings, task: str, tilt: float, episodes: int, workers: int, env_kwargs: dict | None,
              video: int, video_dir: str | Path | None, progress: bool, records: list, videos: list) -> dict:
    """All episodes of one tilt level, in waves of ``B`` on one env pool (closed at the end); appends the per-episode
    records to ``records`` and the GIF paths to ``videos``, and returns the level's result record."""
    from tqdm.auto import tqdm

    from .pool import make_pool

    t0 = time.perf_counter()
    pool = make_pool(s.B, workers, task, float(tilt), s.N, env_kwargs)
    bar = tqdm(total=episodes, desc=f"eval {task} tilt {float(tilt):g}", unit="ep", disable=not progress)
    succ_tilt, steps_tilt, hold1_tilt = [], [], []
    try:
        for first in range(0, episodes, s.B):
            ids = list(range(first, min(episodes, first + s.B)))
            wave = _run_wave(policy, s, pool, ids, video)
            for b, e in enumerate(ids):
                info = wave.infos[b]
                records.append({"tilt_level_deg": float(tilt), "episode": e, "seed": s.seed_of(e),
                                "success": wave.success[b], "steps": wave.steps[b],
                                "tilt_deg": info.get("tilt_deg"), "tilt_axis_deg": info.get("tilt_axis_deg"),
                                "success_hold1": bool(info.get("success_hold1", wave.success[b])),
                                "success_step": info.get("success_step"),
                                "first_check_step": info.get("first_check_step"),
                                "phases": list(info.get("phases", []))})
                hold1_tilt.append(records[-1]["success_hold1"])
                succ_tilt.append(wave.success[b])
                steps_tilt.append(wave.steps[b])
            videos.extend(_save_videos(wave, task, tilt, video_dir))
            bar.update(len(ids))
            bar.set_postfix(success=f"{sum(succ_tilt)}/{len(succ_tilt)}")
    finally:
        bar.close()
        pool.close()
    k = int(sum(succ_tilt))
    result = {"tilt_deg": float(tilt), "episodes": episodes, "successes": k, "success_rate": k / episodes,
              "successes_hold1": int(sum(hold1_tilt)),
              "mean_steps": float(np.mean(steps_tilt)), "wall_s": round(time.perf_counter() - t0, 2)}
    log.info("%s tilt %g: %d/%d successful", task, tilt, k, episodes)
    return result
