"""Control policies: how often is a task solved by chance?

Each control has the policy API of the evaluation runner (``config``, ``reset()``, ``predict_action(obs)`` returning
``{"action": (B, H, A, 13)}``, world frame, metres) and none of them looks at the objects. Their success rates are the
*chance level* of a task: a learned policy has to beat them clearly before its success means anything.

- :class:`~sdp.experts.policy.HoldPolicy` (re-exported): holds the start pose, gripper open.
- :class:`RandomSweepPolicy`: sweeps the gripper in straight lines to random points just above the table (fingertips
  0-3 cm above the top, anywhere within +-30 cm of the table centre, the table frame), fingers pointing into the table
  at a random yaw, at a random speed, opening or closing the gripper at random: it pushes, knocks and grabs whatever
  lies on the table.
- :class:`RandomWalkPolicy`: a smooth random walk (velocity of an Ornstein-Uhlenbeck process, about 0.12 m/s per axis)
  of the gripper in the box from the table top to 15 cm above it (table frame), the yaw walking too, the gripper
  toggling at random.
- :class:`WorkspaceSlamPolicy`: a diverging policy: every few steps a target at a random corner of the arm's reach box
  (world frame) with a random rotation and gripper command, so the gripper slams between the workspace limits (what a
  sampler that diverges does once the environment clamps its targets).
- :class:`OpenLoopReplayPolicy`: replays a successful expert demonstration of *another* placement of the same task open
  loop, moved onto the episode's table (the demo's motion in its table frame, re-posed on this table): a policy that
  memorised one trajectory and never looks.
- :class:`FrozenGripperExpert`: the episode's own scripted expert with its fingers held open. It looks at the objects:
  it is a control of the success rule itself (pushing, scooping or flicking an object must not count as success).

The sweep and the walk know the table pose (they read it from the environments the runner hands to ``attach_envs``),
which makes them stronger than a blind policy: the chance level they measure is an upper bound for blind behaviour.
Their random streams depend only on ``seed`` and the episode seed, so a rate repeats exactly. They run with the
environments in the runner's process (``workers=0``).

:func:`measure_chance` runs every control on a task through :func:`sdp.rollouts.runner.run_episodes`; the chance level
of a task is the highest upper end of the 95 % interval over the controls, computed from the records
(:func:`sdp.workflows.results.chance_upper_bounds`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sdp.envs.gripper import TIP_OFFSET, UPRIGHT
from sdp.envs.seeds import EVAL_SEED
from sdp.envs.success import DEFAULT_RULE
from sdp.experts import make_expert
from sdp.experts.base import pack_action
from sdp.experts.policy import ExpertPolicy, HoldPolicy, ScriptedConfig
from sdp.geometry.rotations import rot_z

__all__ = ["HoldPolicy", "RandomSweepPolicy", "RandomWalkPolicy", "WorkspaceSlamPolicy", "OpenLoopReplayPolicy",
           "FrozenGripperExpert", "CONTROLS", "measure_chance"]

DT = 0.05  # seconds per control step (20 Hz)
REACH = 0.30  # metres: half size of the table-frame square the sweep and the walk cover
DEFAULT_WORKSPACE = (np.array([-0.45, -0.45, -0.25]), np.array([0.45, 0.45, 0.6]))  # world frame, metres


def _uniform_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation (3, 3) drawn uniformly from SO(3) (QR of a Gaussian matrix with the sign fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


class _Control:
    """Shared machinery: one random stream and one state per environment of the wave, one action per control step.

    Subclasses implement ``_start(b, rng, pos (A, 3), rot (A, 3, 3))`` (state at the first call of an episode) and
    ``_act(b, rng, pos, rot) -> (pos (A, 3), rot (A, 3, 3), grip (A,))``: the targets of the next step, world frame.
    """

    def __init__(self, n_arms: int = 1, n_points: int = 1024, seed: int = 0):
        self.config = ScriptedConfig(n_arms=n_arms, n_points=n_points, horizon=2, n_action_steps=1)
        self.seed = int(seed)
        self._envs: list = []
        self._rngs: list[np.random.Generator] = []
        self._state: list = []

    def reset(self) -> None:
        self._envs, self._rngs, self._state = [], [], []

    def attach_envs(self, envs) -> None:
        """Called by the runner after the wave's resets: the table poses, reach boxes and episode seeds."""
        self._envs = list(envs)
        self._rngs = [np.random.default_rng([self.seed, 2**31 + int(env.episode.get("seed") or 0)]) for env in envs]
        self._state = [None] * len(envs)

    # ---- what the controls read from the environments ----------------------------------------------------------------
    def _table(self, b: int):
        """``(R (3, 3), origin (3,))`` of environment ``b``'s table frame (flat at the world origin without envs)."""
        if b < len(self._envs):
            tab = self._envs[b].table
            return tab.R, tab.origin
        return np.eye(3), np.zeros(3)

    def _workspace(self, b: int, arm: int) -> tuple[np.ndarray, np.ndarray]:
        if b < len(self._envs):
            return self._envs[b].sim.workspace[arm]
        return DEFAULT_WORKSPACE

    def predict_action(self, obs: dict, initial_noise=None) -> dict:
        import torch

        pos = obs["ee_pos"][:, -1].detach().to("cpu", torch.float64).numpy()  # (B, A, 3)
        rot = obs["ee_rot"][:, -1].detach().to("cpu", torch.float64).numpy()  # (B, A, 3, 3)
        B = pos.shape[0]
        while len(self._rngs) < B:  # no environments attached: streams from the batch index
            self._rngs.append(np.random.default_rng([self.seed, len(self._rngs)]))
            self._state.append(None)
        out = np.empty((B, pos.shape[1], 13))
        for b in range(B):
            if self._state[b] is None:
                self._state[b] = self._start(b, self._rngs[b], pos[b], rot[b])
            out[b] = pack_action(*self._act(b, self._rngs[b], pos[b], rot[b]))
        a = np.repeat(out[:, None], self.config.horizon, axis=1)  # (B, H, A, 13); index To - 1 is executed
        return {"action": torch.as_tensor(a, dtype=obs["ee_pos"].dtype, device=obs["ee_pos"].device)}

    def _start(self, b, rng, pos, rot):
        raise NotImplementedError

    def _act(self, b, rng, pos, rot):
        raise NotImplementedError


class RandomSweepPolicy(_Control):
    """Straight sweeps to random points just above the table, at random speeds, with random gripper commands.

    Each segment draws a target in the table frame: ``(x, y)`` uniform in ``+-reach`` (metres), the fingertips
    ``heights`` above the top (metres; default 0-3 cm), fingers along ``-normal`` at a uniform yaw, a speed uniform in
    ``speeds`` (m/s) and a gripper command of -1 or +1; the commanded TCP moves from where the last segment ended to the
    target at that speed (the environment's controller caps it at 0.6 m/s) and rests there until the segment's
    ``steps`` (uniform integer range, control steps) are over.
    """

    def __init__(self, n_arms: int = 1, n_points: int = 1024, seed: int = 0, reach: float = REACH,
                 heights: tuple[float, float] = (0.0, 0.03), speeds: tuple[float, float] = (0.1, 0.6),
                 steps: tuple[int, int] = (8, 30)):
        super().__init__(n_arms, n_points, seed)
        self.reach, self.heights, self.speeds, self.steps = float(reach), heights, speeds, steps

    def _start(self, b, rng, pos, rot):
        return [{"from": pos[i].copy(), "rot": rot[i].copy(), "left": 0} for i in range(len(pos))]

    def _act(self, b, rng, pos, rot):
        R_tab, origin = self._table(b)
        A = len(pos)
        p_out, r_out, g_out = np.empty((A, 3)), np.empty((A, 3, 3)), np.empty(A)
        for i, s in enumerate(self._state[b]):
            if s["left"] <= 0:
                xy = rng.uniform(-self.reach, self.reach, size=2)
                h = TIP_OFFSET + rng.uniform(*self.heights)  # TCP height above the table top
                s["from"] = s.get("to", s["from"])
                s["to"] = origin + R_tab @ np.array([xy[0], xy[1], h])
                s["rot"] = R_tab @ rot_z(rng.uniform(-np.pi, np.pi)) @ UPRIGHT
                s["speed"] = rng.uniform(*self.speeds)
                s["grip"] = float(rng.choice([-1.0, 1.0]))
                s["left"] = s["n"] = int(rng.integers(self.steps[0], self.steps[1] + 1))
                s["t"] = 0
            s["t"] += 1
            s["left"] -= 1
            span = s["to"] - s["from"]
            frac = min(1.0, s["speed"] * DT * s["t"] / max(float(np.linalg.norm(span)), 1e-9))
            p_out[i], r_out[i], g_out[i] = s["from"] + frac * span, s["rot"], s["grip"]
        return p_out, r_out, g_out


class RandomWalkPolicy(_Control):
    """A smooth random walk of the TCP between the table top and ``top`` metres above it, within ``+-reach`` (table
    frame).

    Velocity per table-frame axis: ``v <- a v + sigma eps`` with ``a = 0.9`` and ``sigma`` giving a stationary spread
    of ``speed`` m/s; the position reflects at the box walls. The yaw about the table normal walks the same way
    (``spin`` rad/s), the fingers point into the table, and the gripper command flips with probability ``toggle`` per
    step. The walk starts at the gripper's start position moved into the box.
    """

    def __init__(self, n_arms: int = 1, n_points: int = 1024, seed: int = 0, reach: float = REACH, top: float = 0.15,
                 speed: float = 0.12, spin: float = 1.0, toggle: float = 0.05):
        super().__init__(n_arms, n_points, seed)
        self.reach, self.top, self.speed, self.spin, self.toggle = float(reach), float(top), speed, spin, toggle
        self.a = 0.9

    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        """Table-frame TCP box (lo, hi), metres: fingertips from touching the top to ``top`` above it."""
        return (np.array([-self.reach, -self.reach, TIP_OFFSET]),
                np.array([self.reach, self.reach, TIP_OFFSET + self.top]))

    def _start(self, b, rng, pos, rot):
        R_tab, origin = self._table(b)
        lo, hi = self._box()
        states = []
        for i in range(len(pos)):
            p = np.clip((pos[i] - origin) @ R_tab, lo, hi)  # table frame
            states.append({"p": p, "v": np.zeros(3), "yaw": float(rng.uniform(-np.pi, np.pi)), "w": 0.0,
                           "grip": float(rng.choice([-1.0, 1.0]))})
        return states

    def _act(self, b, rng, pos, rot):
        R_tab, origin = self._table(b)
        lo, hi = self._box()
        sig = np.sqrt(1.0 - self.a**2)
        A = len(pos)
        p_out, r_out, g_out = np.empty((A, 3)), np.empty((A, 3, 3)), np.empty(A)
        for i, s in enumerate(self._state[b]):
            s["v"] = self.a * s["v"] + sig * self.speed * rng.normal(size=3)
            s["w"] = self.a * s["w"] + sig * self.spin * rng.normal()
            p = s["p"] + DT * s["v"]
            for k in range(3):  # reflect at the walls
                if p[k] < lo[k]:
                    p[k], s["v"][k] = 2 * lo[k] - p[k], -s["v"][k]
                elif p[k] > hi[k]:
                    p[k], s["v"][k] = 2 * hi[k] - p[k], -s["v"][k]
            s["p"] = np.clip(p, lo, hi)
            s["yaw"] += DT * s["w"]
            if rng.random() < self.toggle:
                s["grip"] = -s["grip"]
            p_out[i] = origin + R_tab @ s["p"]
            r_out[i] = R_tab @ rot_z(s["yaw"]) @ UPRIGHT
            g_out[i] = s["grip"]
        return p_out, r_out, g_out


class WorkspaceSlamPolicy(_Control):
    """Targets at random corners of each arm's reach box (world frame), random rotations and gripper commands.

    A new target every ``steps`` (uniform integer range) control steps; each coordinate of the target is the box's
    lower or upper limit at random, the rotation is uniform on SO(3), the gripper command -1 or +1.
    """

    def __init__(self, n_arms: int = 1, n_points: int = 1024, seed: int = 0, steps: tuple[int, int] = (3, 12)):
        super().__init__(n_arms, n_points, seed)
        self.steps = steps

    def _start(self, b, rng, pos, rot):
        return [{"left": 0} for _ in range(len(pos))]

    def _act(self, b, rng, pos, rot):
        A = len(pos)
        p_out, r_out, g_out = np.empty((A, 3)), np.empty((A, 3, 3)), np.empty(A)
        for i, s in enumerate(self._state[b]):
            if s["left"] <= 0:
                lo, hi = self._workspace(b, i)
                s["p"] = np.where(rng.random(3) < 0.5, lo, hi).astype(np.float64)
                s["R"] = _uniform_rotation(rng)
                s["grip"] = float(rng.choice([-1.0, 1.0]))
                s["left"] = int(rng.integers(self.steps[0], self.steps[1] + 1))
            s["left"] -= 1
            p_out[i], r_out[i], g_out[i] = s["p"], s["R"], s["grip"]
        return p_out, r_out, g_out


def _unpack(action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The env action ``(A, 13)`` -> ``pos (A, 3)``, ``rot (A, 3, 3)``, ``grip (A,)`` (inverse of ``pack_action``)."""
    A = action.shape[0]
    return action[:, :3].copy(), np.swapaxes(action[:, 3:12].reshape(A, 3, 3), -1, -2).copy(), action[:, 12].copy()


class OpenLoopReplayPolicy(_Control):
    """Replays, open loop, the expert's actions of another episode of the same task, moved onto this table.

    For the episode with reset seed ``s`` the demonstration is the task's scripted expert run in a private environment
    (flat table, no point clouds) from seed ``s + offset``: another object placement. Its commanded TCP poses are
    taken into that episode's table frame and re-posed on the current table (``p = R p_tab + o``, ``R R_tab``); after
    its last step the last command is held. The demo is used whether or not it succeeded (it nearly always does).
    """

    def __init__(self, n_arms: int = 1, n_points: int = 1024, seed: int = 0, offset: int = 10**6):
        super().__init__(n_arms, n_points, seed)
        self.offset = int(offset)
        self._demo_env = None

    def _demo(self, b: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The table-frame commands ``[(pos (A, 3), rot (A, 3, 3), grip (A,)), ...]`` of environment ``b``'s demo."""
        from sdp.envs import make_env

        env = self._envs[b]
        if self._demo_env is None or self._demo_env.task.name != env.task.name:
            if self._demo_env is not None:
                self._demo_env.close()
            self._demo_env = make_env(env.task.name, tilt_deg=0.0, n_points=16, point_cloud=False)
        demo = self._demo_env
        demo.reset(seed=int(env.episode.get("seed") or 0) + self.offset)
        expert, R, o = make_expert(demo), demo.table.R, demo.table.origin
        steps = []
        for _ in range(demo.max_episode_steps):
            a = expert.act()
            p, r, g = _unpack(a)
            steps.append(((p - o) @ R, np.einsum("ji,ajk->aik", R, r), g))
            *_, terminated, truncated, _ = demo.step(a)
            if terminated or truncated:
                break
        return steps

    def _start(self, b, rng, pos, rot):
        if b >= len(self._envs):
            raise RuntimeError("OpenLoopReplayPolicy needs the environments (attach_envs) to know the task")
        return {"demo": self._demo(b), "t": 0}

    def _act(self, b, rng, pos, rot):
        s = self._state[b]
        p_tab, r_tab, g = s["demo"][min(s["t"], len(s["demo"]) - 1)]
        s["t"] += 1
        R_tab, origin = self._table(b)
        return origin + p_tab @ R_tab.T, np.einsum("ij,ajk->aik", R_tab, r_tab), g

    def close(self) -> None:
        if self._demo_env is not None:
            self._demo_env.close()
            self._demo_env = None


class FrozenGripperExpert(ExpertPolicy):
    """The episode's scripted expert (:class:`~sdp.experts.policy.ExpertPolicy`) with every gripper command
    replaced by -1 (open): the expert's reaching, pushing and lifting motions without a grasp."""

    def predict_action(self, obs: dict, initial_noise=None) -> dict:
        out = super().predict_action(obs, initial_noise)
        out["action"][..., 12] = -1.0
        return out


CONTROLS: dict[str, type] = {"hold": HoldPolicy, "sweep": RandomSweepPolicy, "walk": RandomWalkPolicy,
                             "slam": WorkspaceSlamPolicy, "replay": OpenLoopReplayPolicy,
                             "frozen-gripper": FrozenGripperExpert}


def measure_chance(task: str, tilts: Sequence[float] = (0.0, 15.0, 30.0), episodes: int = 100,
                   seed: int = EVAL_SEED, controls: Sequence[str] = tuple(CONTROLS), n_envs: int = 10,
                   progress: bool = False, success_rule=DEFAULT_RULE) -> dict[str, dict]:
    """Every control's episodes on ``task``: ``{control: run_episodes(...)}`` (per-episode records included).

    Runs each control for ``episodes`` episodes per tilt level (degrees) through
    :func:`sdp.rollouts.runner.run_episodes` from ``seed`` (episode ``e``: ``seed + e``; default the evaluation seeds,
    so a chance row meets the scenes of the table it sits in), without point clouds (no control looks at them), under
    ``success_rule``.
    """
    from sdp.envs import task_info

    from .runner import run_episodes

    A = task_info(task)["n_arms"]
    env_kwargs = {"point_cloud": False, "success_rule": success_rule}
    out = {}
    for name in controls:
        control = CONTROLS[name](n_arms=A)
        try:
            out[name] = run_episodes(control, task, tilts=tilts, episodes=episodes, seed=seed, n_envs=n_envs,
                                     progress=progress, env_kwargs=env_kwargs)
        finally:
            if hasattr(control, "close"):
                control.close()
    return out
