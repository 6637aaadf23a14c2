"""Demonstration collection: run the scripted expert, keep the successful episodes, write them to hdf5 as they finish.

Attempt ``j`` of a collection with seed ``S`` resets the environment with seed ``S + j``; only successful attempts
become demos, each written and flushed as soon as it completes (:class:`sdp.data.demos.DemoWriter`), so an interrupted
collection keeps every finished demo in a readable file, and ``resume=True`` continues it from the next seed. With
``workers > 1`` the attempts run in worker processes (spawned; each holds its own environment) and the parent writes;
the file holds the same demos in the same order as with one worker.

Recorded per step ``t`` (before action ``t``): the observation, the expert's action, the finger joints, the simulator
state. A demo ends at the first step where the task's success check holds.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sdp.experts import make_expert
from sdp.geometry.rotations import matrix_to_quat

__all__ = ["rollout_expert", "collect_demos", "ensure_demos", "CollectResult", "env_args_for"]

log = logging.getLogger(__name__)


@dataclass
class CollectResult:
    """What a collection produced: ``demos`` written (in total, resumed ones included), ``attempts`` made by this call,
    ``failures`` among them, ``wall_s`` seconds, the ``path``."""

    demos: int
    attempts: int
    failures: int
    wall_s: float
    path: str

    @property
    def success_rate(self) -> float:
        return (self.attempts - self.failures) / self.attempts if self.attempts else float("nan")


def env_args_for(task: str, tilt_deg: float, seed: int, n_points: int) -> dict:
    """The ``env_args`` attribute of a demo file (robomimic's keys plus ours)."""
    return {"env_name": task, "type": "sdp_tilted_table", "task": task, "tilt_deg": float(tilt_deg), "seed": int(seed),
            "env_kwargs": {"task": task, "tilt_deg": float(tilt_deg), "n_points": int(n_points), "control_hz": 20}}


def rollout_expert(env, seed: int) -> tuple[bool, dict]:
    """One expert episode from ``env.reset(seed=seed)``; returns ``(success, record)``.

    ``record``: ``obs`` (file keys, arrays with ``T`` rows), ``actions (T, 7 A)``, ``states (T, nq + nv)``,
    ``rewards (T,)`` and ``attrs`` (seed, drawn tilt, task facts).
    """
    from sdp.data.demos import env_to_actions

    obs, info = env.reset(seed=seed)
    expert = make_expert(env)
    A = env.n_arms
    rows: dict[str, list] = {"point_cloud": []}
    for i in range(A):
        for k in ("eef_pos", "eef_rot", "gripper_qpos"):
            rows[f"robot{i}_{k}"] = []
    actions, states, rewards = [], [], []
    success = False
    sim = env.sim
    for _ in range(env.max_episode_steps):
        rows["point_cloud"].append(obs["point_cloud"])
        q = env.finger_qpos()
        for i in range(A):
            rows[f"robot{i}_eef_pos"].append(obs["ee_pos"][i].astype(np.float64))
            rows[f"robot{i}_eef_rot"].append(obs["ee_rot"][i].astype(np.float64))
            rows[f"robot{i}_gripper_qpos"].append(q[i])
        states.append(np.concatenate([sim.data.qpos, sim.data.qvel]))
        action = expert.act()
        actions.append(action)
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        if info["success"]:
            success = True
            break
        if terminated or truncated:
            break
    obs_rows = {k: np.stack(v) for k, v in rows.items()}
    for i in range(A):  # rotation matrices -> robomimic quaternions (x, y, z, w), one batched conversion
        obs_rows[f"robot{i}_eef_quat"] = matrix_to_quat(obs_rows.pop(f"robot{i}_eef_rot"))
    record = {"obs": obs_rows, "actions": env_to_actions(np.stack(actions)),
              "states": np.stack(states), "rewards": np.asarray(rewards), "attrs": env.episode}
    return success, record


def _worker(task: str, tilt_deg: float, n_points: int, env_kwargs: dict, seeds: list[int], queue) -> None:
    import sdp  # noqa: F401  - sets MUJOCO_GL before MuJoCo loads

    try:
        for s, ok, rec in _results_serial(task, tilt_deg, n_points, env_kwargs, seeds):
            queue.put((s, ok, rec if ok else None))
    finally:
        queue.put(None)


def _results_serial(task: str, tilt_deg: float, n_points: int, env_kwargs: dict,
                    seeds: list[int]) -> Iterator[tuple[int, bool, dict | None]]:
    """``(seed, success, record)`` of expert attempts at ``seeds``, in order, in this process."""
    from sdp.envs import make_env

    env = make_env(task, tilt_deg, n_points, **env_kwargs)
    try:
        for s in seeds:
            ok, rec = rollout_expert(env, s)
            yield s, ok, rec
    finally:
        env.close()


def _results_parallel(task: str, tilt_deg: float, n_points: int, env_kwargs: dict, seeds: list[int],
                      workers: int) -> Iterator[tuple[int, bool, dict | None]]:
    """The same results as :func:`_results_serial`, in seed order, from ``workers`` spawned processes (worker ``w``
    runs ``seeds[w::workers]``; results that arrive early wait until the ones before them are in)."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue(maxsize=4 * workers)
    procs = [ctx.Process(target=_worker, args=(task, tilt_deg, n_points, env_kwargs, seeds[w::workers], queue),
                         daemon=True) for w in range(workers)]
    for p in procs:
        p.start()
    pending: dict[int, tuple[bool, dict | None]] = {}
    alive, nxt = workers, 0
    try:
        while nxt < len(seeds):
            if seeds[nxt] in pending:
                ok, rec = pending.pop(seeds[nxt])
                yield seeds[nxt], ok, rec
                nxt += 1
            elif alive:
                item = queue.get()
                if item is None:
                    alive -= 1
                else:
                    pending[item[0]] = item[1:]
            else:  # a worker ended without its results (it crashed)
                break
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(timeout=5)


def _camera_intrinsics(task: str, tilt_deg: float, n_points: int, env_kwargs: dict) -> dict:
    """The cameras' intrinsics of the collection's environment (for the file's attributes), from a throw-away env;
    ``{}`` when it has no observer."""
    from sdp.envs import make_env

    probe = make_env(task, tilt_deg, n_points, **env_kwargs)
    cameras = probe.observer.intrinsics() if probe.observer is not None else {}
    probe.close()
    return cameras


def _resume_offset(writer, out: str | Path, seed: int) -> int:
    """The attempt to continue from: one past the attempt of the file's latest demo (by seed), 0 for an empty file."""
    if not writer.n_demos:
        return 0
    import h5py

    with h5py.File(out, "r") as f:
        return max(int(f["data"][k].attrs["seed"]) for k in f["data"] if k.startswith("demo_")) + 1 - seed


def _attempt_results(task: str, tilt_deg: float, n_points: int, env_kwargs: dict, seeds: list[int],
                     workers: int) -> Iterator[tuple[int, bool, dict | None]]:
    """The ``(seed, success, record)`` generator of the attempts at ``seeds``: in this process for ``workers <= 1``,
    else from worker processes (the same results in the same order); nothing runs before the first item is asked."""
    if workers <= 1:
        return _results_serial(task, tilt_deg, n_points, env_kwargs, seeds)
    return _results_parallel(task, tilt_deg, n_points, env_kwargs, seeds, workers)


def _keep_successes(results, writer, need: int, bar) -> tuple[int, int]:
    """Write the successful attempts of ``results`` as demos until ``need`` more are in (or the attempts run out),
    advancing ``bar``; returns ``(attempts, failures)``. ``results`` is closed in any case (its workers stop)."""
    attempts = failures = 0
    try:
        for _s, ok, rec in results if need > 0 else ():
            attempts += 1
            if ok:
                writer.add(rec["obs"], rec["actions"], rec["attrs"], rec["states"], rec["rewards"])
                bar.update(1)
                need -= 1
            else:
                failures += 1
            bar.set_postfix(failed=failures)
            if need <= 0:
                break
    finally:
        results.close()
    return attempts, failures


def collect_demos(task: str, episodes: int, tilt_deg: float, out: str | Path, seed: int = 0, workers: int = 1,
                  n_points: int = 1024, overwrite: bool = False, resume: bool = False, max_attempts: int | None = None,
                  compression: str | None = None, progress: bool = True,
                  env_kwargs: dict | None = None) -> CollectResult:
    """Collect ``episodes`` successful expert demos of ``task`` at tilt level ``tilt_deg`` into ``out``.

    Args:
        seed: seed of attempt 0 (attempt ``j`` uses ``seed + j``).
        workers: worker processes (1: in this process).
        max_attempts: give up after this many attempts (default ``2 * episodes + 20``).
        resume: continue an interrupted file (same task, tilt, seed and ``n_points``) from the seed after its last demo.
    """
    from tqdm.auto import tqdm

    from sdp.data.demos import DemoWriter
    from sdp.envs import task_info

    info = task_info(task)  # validates the name
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    env_kwargs = dict(env_kwargs or {})
    max_attempts = max_attempts or 2 * episodes + 20
    t0 = time.perf_counter()
    attrs = {"cameras": _camera_intrinsics(task, tilt_deg, n_points, env_kwargs), "n_arms": info["n_arms"],
             "max_episode_steps": info["max_episode_steps"]}
    writer = DemoWriter(out, env_args_for(task, tilt_deg, seed, n_points), attrs=attrs, mode="a" if resume else "w",
                        overwrite=overwrite, compression=compression)
    start = _resume_offset(writer, out, seed)
    bar = tqdm(total=episodes, initial=writer.n_demos, desc=f"collect {task} tilt {tilt_deg:g}", unit="demo",
               disable=not progress)
    seeds = [seed + start + j for j in range(max_attempts)]
    results = _attempt_results(task, tilt_deg, n_points, env_kwargs, seeds, workers)
    try:
        attempts, failures = _keep_successes(results, writer, episodes - writer.n_demos, bar)
    finally:
        bar.close()
    if writer.n_demos < episodes:
        log.warning("only %d of %d demos after %d attempts", writer.n_demos, episodes, attempts)
    writer.finish()
    return CollectResult(writer.n_demos, attempts, failures, time.perf_counter() - t0, str(out))


def ensure_demos(task: str, episodes: int, tilt_deg: float, out: str | Path, seed: int = 0, workers: int = 1,
                 n_points: int = 1024, progress: bool = True) -> int:
    """Make ``out`` hold at least ``episodes`` expert demos of ``task`` (:func:`collect_demos`): a file that has them
    is kept as it is, an interrupted one resumed, an unreadable or empty one collected anew. Returns the demos now in
    the file; raises when the expert could not produce enough."""
    from sdp.data.demos import list_demos

    out = Path(out)
    try:
        have = len(list_demos(out)) if out.is_file() else 0
    except (OSError, KeyError):
        have = 0
    if have >= episodes:
        log.info("reusing %d demos in %s", have, out)
        return have
    out.parent.mkdir(parents=True, exist_ok=True)
    res = collect_demos(task, episodes, tilt_deg, out, seed=seed, workers=workers, n_points=n_points,
                        resume=have > 0, overwrite=out.exists() and have == 0, progress=progress)
    if res.demos < episodes:
        raise RuntimeError(f"the expert produced only {res.demos} of {episodes} demos of {task} "
                           f"({res.attempts} attempts)")
    return res.demos
