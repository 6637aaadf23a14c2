"""Episodes in wall-clock time through a policy server: what inference latency costs a robot.

:func:`realtime_episodes` drives one benchmark env the way a robot runs: the controller ticks at ``control_hz``
whether or not the policy has an action ready. Each tick asks the client (:class:`~sdp_client.client.PolicyClient`,
synchronous or asynchronous) for the step's action; while a call blocks, the ticks that pass execute the last command
again (the arm holds its target), and they count against the task's step limit as real time would. So a slow policy
with synchronous inference stops and starts, and runs out of time; asynchronous inference executes the current chunk
while the next one is computed.

Reported per episode: success, ticks, policy actions executed, ticks held while waiting; over the run: the control
rate (policy actions per second of episode time) and the success rate with its Wilson interval.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from sdp.rollouts.runner import EVAL_SEED
from sdp.stats import wilson_interval

__all__ = ["realtime_episodes", "hold_action"]


def hold_action(obs: dict[str, np.ndarray]) -> np.ndarray:
    """The action ``(A, 13)`` that keeps every gripper where it is, fingers open (the command before the first
    chunk)."""
    pos, rot = obs["ee_pos"], obs["ee_rot"]
    cols = np.swapaxes(rot, -1, -2).reshape(pos.shape[0], 9)  # R[:, 0], R[:, 1], R[:, 2]
    return np.concatenate([pos, cols, -np.ones((pos.shape[0], 1))], axis=-1)


def _obs_step(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    keys = ("point_cloud", "ee_pos", "ee_rot", "gripper")
    return {k: np.asarray(obs[k], dtype=np.float32)[None] for k in keys}  # batch of one


def realtime_episodes(client, task: str, tilt_deg: float = 0.0, episodes: int = 10, seed: int = EVAL_SEED,
                      control_hz: float | None = None, same_noise: bool = False,
                      progress: bool = True) -> dict[str, Any]:
    """Run ``episodes`` episodes of ``task`` at tilt level ``tilt_deg`` in wall-clock time through ``client``.

    Episode ``e`` starts from ``reset(seed=seed + e)`` (the same scenes as :func:`sdp.rollouts.runner.run_episodes`).
    ``control_hz``: the controller's rate (default: the benchmark's); ``same_noise``: every chunk of episode ``e``
    from the same initial noise (``client.reset(noise_seed=seed + e)``). Returns ``{"episodes": [...], "success_rate",
    "successes", "n", "interval", "control_hz", "policy_action_rate_hz", "held_fraction", "waits", "wait_s"}``.
    """
    from tqdm.auto import tqdm

    from sdp.envs import make_env
    from sdp.envs.scene import CONTROL_HZ

    hz = float(control_hz or CONTROL_HZ)
    dt = 1.0 / hz
    env = make_env(task, tilt_deg, n_points=int(client.config["n_points"]))
    records = []
    try:
        for e in tqdm(range(episodes), desc=f"{task} tilt {tilt_deg:g} (real time)", disable=not progress):
            obs, info = env.reset(seed=seed + e)
            client.reset(noise_seed=seed + e) if same_noise else client.reset()
            last, ticks, acted, held, success = hold_action(obs), 0, 0, 0, False
            t_start = time.perf_counter()
            while ticks < env.max_episode_steps and not success:
                tick = time.perf_counter()
                action = client.select_action(_obs_step(obs))[0]
                missed = int((time.perf_counter() - tick) // dt)  # ticks that passed while the call blocked
                for _ in range(min(missed, env.max_episode_steps - ticks - 1)):
                    obs, _, _, _, info = env.step(last)
                    ticks, held = ticks + 1, held + 1
                    if info["success"]:
                        break
                success = bool(info["success"])
                if success:
                    break
                obs, _, _, _, info = env.step(action)
                last, ticks, acted = action, ticks + 1, acted + 1
                success = bool(info["success"])
                time.sleep(max(0.0, tick + (missed + 1) * dt - time.perf_counter()))
            records.append({"seed": seed + e, "success": success, "ticks": ticks, "policy_actions": acted,
                            "held": held, "seconds": time.perf_counter() - t_start,
                            "tilt_deg": float(info.get("tilt_deg", tilt_deg))})
    finally:
        env.close()
    k, n = sum(r["success"] for r in records), len(records)
    seconds = sum(r["seconds"] for r in records)
    return {"episodes": records, "successes": k, "n": n, "success_rate": k / n if n else 0.0,
            "interval": wilson_interval(k, n), "control_hz": hz,
            "policy_action_rate_hz": sum(r["policy_actions"] for r in records) / seconds if seconds else 0.0,
            "held_fraction": sum(r["held"] for r in records) / max(1, sum(r["ticks"] for r in records)),
            "waits": client.stats["waits"], "wait_s": client.stats["wait_s"]}
