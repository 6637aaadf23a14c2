"""A fixed set of environments stepped in lockstep, in this process or in worker processes.

Both pools have the same interface: ``reset(seeds)`` and ``step(actions, active)`` over all ``n`` slots, ``frame(slot)``
for recordings, ``close()``. Observations are the env's dicts of NumPy arrays. Worker processes are spawned (never
forked: an OpenGL context does not survive a fork), each owns ``n / workers`` environments, and a step sends one
message per worker.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence

import numpy as np

__all__ = ["LocalPool", "ProcessPool", "make_pool"]


class LocalPool:
    """``n`` environments in this process (``envs`` is public: scripted policies may look at the simulators)."""

    def __init__(self, n: int, task: str, tilt_deg: float, n_points: int, env_kwargs: dict):
        from sdp.envs import make_env

        self.envs = [make_env(task, tilt_deg, n_points, **env_kwargs) for _ in range(n)]
        self.n = n

    def reset(self, seeds: Sequence[int | None]) -> list[tuple[dict, dict]]:
        return [env.reset(seed=s) for env, s in zip(self.envs, seeds)]

    def step(self, actions: np.ndarray, active: Sequence[bool]) -> list[tuple | None]:
        return [env.step(a) if on else None for env, a, on in zip(self.envs, actions, active)]

    def frame(self, slot: int, camera: str) -> np.ndarray:
        return self.envs[slot].render_camera(camera)

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _serve(conn, task: str, tilt_deg: float, n_points: int, env_kwargs: dict, n: int) -> None:
    import sdp  # noqa: F401  - sets MUJOCO_GL before MuJoCo loads

    pool = LocalPool(n, task, tilt_deg, n_points, env_kwargs)
    try:
        while True:
            cmd, arg = conn.recv()
            if cmd == "reset":
                conn.send(pool.reset(arg))
            elif cmd == "step":
                conn.send(pool.step(*arg))
            elif cmd == "frame":
                conn.send(pool.frame(*arg))
            elif cmd == "close":
                break
    finally:
        pool.close()
        conn.close()


class ProcessPool:
    """``n`` environments spread over ``workers`` spawned processes."""

    def __init__(self, n: int, workers: int, task: str, tilt_deg: float, n_points: int, env_kwargs: dict):
        ctx = mp.get_context("spawn")
        self.n = n
        sizes = [len(range(w, n, workers)) for w in range(workers)]
        self.sizes = [s for s in sizes if s > 0]
        self.conns, self.procs = [], []
        for size in self.sizes:
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_serve, args=(child, task, tilt_deg, n_points, env_kwargs, size), daemon=True)
            p.start()
            self.conns.append(parent)
            self.procs.append(p)
        # slot k lives in worker k % W at position k // W
        self._where = [(k % len(self.sizes), k // len(self.sizes)) for k in range(n)]

    def _split(self, values):
        parts = [[None] * s for s in self.sizes]
        for k, v in enumerate(values):
            w, i = self._where[k]
            parts[w][i] = v
        return parts

    def _merge(self, parts):
        return [parts[w][i] for w, i in self._where]

    def reset(self, seeds):
        for c, part in zip(self.conns, self._split(seeds)):
            c.send(("reset", part))
        return self._merge([c.recv() for c in self.conns])

    def step(self, actions, active):
        acts, acts_on = self._split(list(actions)), self._split(list(active))
        for c, a, on in zip(self.conns, acts, acts_on):
            c.send(("step", (a, on)))
        return self._merge([c.recv() for c in self.conns])

    def frame(self, slot: int, camera: str):
        w, i = self._where[slot]
        self.conns[w].send(("frame", (i, camera)))
        return self.conns[w].recv()

    def close(self) -> None:
        for c in self.conns:
            try:
                c.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for p in self.procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()


def make_pool(n: int, workers: int, task: str, tilt_deg: float, n_points: int, env_kwargs: dict | None = None):
    """A :class:`LocalPool` (``workers <= 1``) or a :class:`ProcessPool`."""
    env_kwargs = dict(env_kwargs or {})
    if workers <= 1:
        return LocalPool(n, task, tilt_deg, n_points, env_kwargs)
    return ProcessPool(n, min(workers, n), task, tilt_deg, n_points, env_kwargs)
