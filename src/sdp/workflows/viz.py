"""Look at demonstrations and rollouts in 3-D: a rerun recording and a PNG snapshot (``sdp viz``).

Two sources, one picture of each step (world frame, metres):

- a demonstration of an hdf5 file (:func:`visualise_demo`): its point clouds, the gripper frames (``robot{i}_eef_pos``
  and ``robot{i}_eef_quat``) and the demonstrated trajectory (the absolute positions of ``actions``), per arm;
- rollouts of a trained policy in the benchmark (:func:`visualise_run`), driven by
  :func:`sdp.rollouts.runner.run_episodes` through :class:`RecordingPolicy`, which records what the policy sees and
  predicts: every prediction is made from ``samples`` noise draws on the same observation, draw 0 is executed.

The recording (``.rrd``, rerun-sdk; open it later with ``rerun FILE.rrd``) has the timeline ``step`` (the control step;
for rollouts counted on across the episodes, with the timelines ``episode`` and ``episode_step`` beside it) and
the entity paths::

    world                                    view coordinates (right-handed, z up), static
    world/point_cloud                        Points3D, rgb colours, every step
    world/gripper/arm{i}                     Arrows3D: the gripper's x, y, z axes (red, green, blue), every step
    world/trajectory/gripper/arm{i}          LineStrips3D: the gripper's path (demo: static, the whole demo;
                                             rollout: the executed path of the episode so far, every step)
    world/trajectory/demonstrated/arm{i}     demo: LineStrips3D, static: the positions of ``actions``
    world/action/arm{i}                      demo: Points3D: the step's commanded position
    world/trajectory/samples/arm{i}          rollout: LineStrips3D: each draw of the latest prediction (H positions)
    world/trajectory/executed_chunk/arm{i}   rollout: LineStrips3D: the executed part of draw 0 (n_action_steps)
    episodes                                 TextLog: each trace's start and its end (success or failure)
    summary                                  TextDocument, static: what the recording shows

The snapshot (matplotlib 3-D) draws, per trace (one panel each, at most :data:`MAX_PANELS`), the cloud of one step,
the gripper frame of that step and faint frames along the path, and the trajectories (for rollouts the draws of the
prediction at that step and its executed chunk). The snapshot needs no rerun-sdk.
"""

from __future__ import annotations

import dataclasses
import inspect
import logging
import os
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sdp._plot import pyplot, save_figure

__all__ = ["Trace", "Prediction", "RecordingPolicy", "visualise_demo", "visualise_run", "write_recording",
           "save_snapshot", "rerun_missing", "RERUN_PACKAGE", "MAX_PANELS"]

log = logging.getLogger(__name__)

RERUN_PACKAGE = "rerun-sdk>=0.23"  # RecordingStream.set_time(name, sequence=...) is new in 0.23
MAX_PANELS = 4  # traces drawn side by side in a snapshot
AXIS_LENGTH = 0.05  # metres: the arrows of a gripper frame
AXIS_COLOURS = np.array([[230, 40, 40], [40, 180, 40], [40, 90, 230]], dtype=np.uint8)  # x, y, z
SAMPLE_COLOURS = np.array([[31, 119, 180], [148, 103, 189], [23, 190, 207], [140, 86, 75], [227, 119, 194],
                           [127, 127, 127], [188, 189, 34], [44, 160, 44]], dtype=np.uint8)
EXECUTED_COLOUR = np.array([255, 127, 14], dtype=np.uint8)  # orange
DEMONSTRATED_COLOUR = np.array([214, 39, 40], dtype=np.uint8)  # red
PATH_COLOUR = np.array([20, 20, 20], dtype=np.uint8)


@dataclasses.dataclass
class Prediction:
    """One prediction of a rollout.

    Attributes:
        step: the episode step whose observation (history) it was made from.
        positions: ``(S, H, A, 3)`` predicted gripper positions of each of the ``S`` noise draws (world frame, metres).
        start, stop: the executed part is ``positions[0, start:stop]`` (``To - 1`` and ``To - 1 + n_action_steps``).
    """

    step: int
    positions: np.ndarray
    start: int
    stop: int

    @property
    def executed(self) -> np.ndarray:
        """``(stop - start, A, 3)``: the positions of draw 0 that are executed."""
        return self.positions[0, self.start:self.stop]


@dataclasses.dataclass
class Trace:
    """What one demonstration or one rollout episode shows, per step ``t`` of ``T`` (world frame, metres).

    Attributes:
        label: one line naming it (task, demo or episode, seed, drawn tilt).
        point_cloud: ``(T, N, 6)`` xyz + rgb in [0, 1].
        ee_pos: ``(T, A, 3)`` gripper positions; ee_rot: ``(T, A, 3, 3)`` gripper rotations (columns are its axes).
        demonstrated: ``(T, A, 3)`` demonstrated action positions (absolute), or ``None`` for a rollout.
        predictions: a rollout's predictions in step order (empty for a demo).
        success: a rollout's outcome (``None`` for a demo).
    """

    label: str
    point_cloud: np.ndarray
    ee_pos: np.ndarray
    ee_rot: np.ndarray
    demonstrated: np.ndarray | None = None
    predictions: list[Prediction] = dataclasses.field(default_factory=list)
    success: bool | None = None

    def __len__(self) -> int:
        return self.ee_pos.shape[0]

    @property
    def n_arms(self) -> int:
        return self.ee_pos.shape[1]

    def prediction_at(self, step: int) -> Prediction | None:
        """The latest prediction made at or before ``step`` (``None`` if there is none)."""
        best = None
        for p in self.predictions:
            if p.step <= step:
                best = p
        return best

    def default_step(self) -> int:
        """The step a snapshot shows unless told: for a rollout the step of the prediction whose draws move the
        gripper farthest (mean path length of the draws, summed over the arms; the earliest of equals), else the
        middle step."""
        if self.predictions:
            def reach(p: Prediction) -> float:
                return float(np.linalg.norm(np.diff(p.positions, axis=1), axis=-1).sum(axis=(1, 2)).mean())

            return max(self.predictions, key=lambda p: (round(reach(p), 6), -p.step)).step
        return len(self) // 2

    def outcome(self) -> str:
        return "" if self.success is None else ("SUCCESS" if self.success else "FAILURE")


# ---- sources -----------------------------------------------------------------------------------------------------
def demo_trace(path: str | Path, demo: int | str = 0) -> Trace:
    """The :class:`Trace` of demo ``demo`` (its number K of ``data/demo_K``, or its name) of an hdf5 file."""
    import json

    import h5py

    from sdp.data.episodes import load_demo

    ep, attrs = load_demo(path, demo)
    with h5py.File(path, "r") as f:
        try:
            task = json.loads(f["data"].attrs.get("env_args", "{}")).get("task", "")
        except (TypeError, ValueError):
            task = ""
    name = ep.name.rsplit("/", 1)[-1]
    facts = [f"seed {attrs['seed']}"] if "seed" in attrs else []
    if "tilt_deg" in attrs:
        facts.append(f"table {float(attrs['tilt_deg']):+.1f} deg")
    label = " ".join(x for x in (task, name) if x) + (f" ({', '.join(facts)})" if facts else "")
    return Trace(label=label, point_cloud=ep.point_cloud, ee_pos=ep.ee_pos, ee_rot=ep.ee_rot,
                 demonstrated=ep.action[..., :3])


class RecordingPolicy:
    """Wraps a policy for :func:`sdp.rollouts.runner.run_episodes` with ``step_api=True`` and one environment, recording
    every observation it is given and every prediction it makes.

    Per control step the runner calls :meth:`select_action` with the latest observation (batch 1). The wrapper keeps
    the last ``To`` observations (the first one repeated at the start, as the runner's history) and, when its queue of
    actions is empty, calls the inner ``predict_action`` once on that history repeated ``samples`` times (a batch of
    ``samples``; each row draws its own noise, from one ``torch.Generator`` seeded with ``seed`` where the policy
    takes ``generator``) and queues draw 0's actions ``To - 1 .. To - 2 + n_action_steps``. :meth:`reset` (the
    runner's, once per episode) starts a new episode. ``episodes`` holds, per episode, ``{"obs": [step observations],
    "predictions": [Prediction]}`` (NumPy, world frame).
    """

    def __init__(self, policy, samples: int = 4, seed: int = 0):
        import torch

        if samples < 1:
            raise ValueError(f"samples must be >= 1, got {samples}")
        self.policy = policy
        self.config = policy.config
        self.samples = int(samples)
        self.generator = torch.Generator().manual_seed(int(seed))
        try:
            self._takes_generator = "generator" in inspect.signature(policy.predict_action).parameters
        except (TypeError, ValueError):
            self._takes_generator = False
        self.episodes: list[dict[str, list]] = []
        self._hist: deque | None = None
        self._queue: list = []

    @property
    def device(self):
        try:
            return self.policy.device
        except (AttributeError, StopIteration):
            return "cpu"

    def reset(self) -> None:
        if hasattr(self.policy, "reset"):
            self.policy.reset()
        self.episodes.append({"obs": [], "predictions": []})
        self._hist = deque(maxlen=int(self.config.n_obs_steps))
        self._queue = []

    def select_action(self, obs: dict) -> Any:
        """``obs``: one step, ``point_cloud (1, N, 6)``, ``ee_pos (1, A, 3)``, ... -> the action ``(1, A, 13)``."""
        if self._hist is None:
            self.reset()
        if obs["ee_pos"].shape[0] != 1:
            raise ValueError(f"RecordingPolicy records one environment, got a batch of {obs['ee_pos'].shape[0]}")
        ep = self.episodes[-1]
        ep["obs"].append({k: v[0].detach().to("cpu").float().numpy() for k, v in obs.items()})
        if not self._hist:
            self._hist.extend([obs] * self._hist.maxlen)
        else:
            self._hist.append(obs)
        if not self._queue:
            self._predict(len(ep["obs"]) - 1, ep)
        return self._queue.pop(0)

    def _predict(self, step: int, ep: dict) -> None:
        import torch

        S, To = self.samples, int(self.config.n_obs_steps)
        start, stop = To - 1, To - 1 + int(self.config.n_action_steps)
        batch = {k: torch.stack([h[k] for h in self._hist], dim=1).repeat(S, *([1] * (self._hist[0][k].dim())))
                 for k in self._hist[0]}
        kwargs = {"generator": self.generator} if self._takes_generator else {}
        with torch.no_grad():
            action = self.policy.predict_action(batch, **kwargs)["action"]  # (S, H, A, 13)
        ep["predictions"].append(Prediction(step, action[..., :3].detach().to("cpu", torch.float64).numpy(),
                                            start, stop))
        self._queue = [action[0:1, k] for k in range(start, stop)]


def run_traces(policy, task: str, tilt: float, episodes: int, samples: int = 4, seed: int | None = None,
               progress: bool = True) -> tuple[list[Trace], dict]:
    """Run ``episodes`` episodes of ``task`` at tilt level ``tilt`` (degrees) with ``policy`` through the benchmark's
    runner (one environment, episode ``e`` from seed ``seed + e``; default :data:`sdp.rollouts.runner.EVAL_SEED`) and
    return one :class:`Trace` per episode and the runner's result."""
    from sdp.rollouts.runner import EVAL_SEED, run_episodes

    rec = RecordingPolicy(policy, samples=samples, seed=EVAL_SEED if seed is None else seed)
    res = run_episodes(rec, task, tilts=[tilt], episodes=episodes, seed=EVAL_SEED if seed is None else seed,
                       n_envs=1, progress=progress, step_api=True)
    if len(rec.episodes) != len(res["episodes"]):
        raise RuntimeError(f"recorded {len(rec.episodes)} episodes, the runner ran {len(res['episodes'])}")
    traces = []
    for ep, r in zip(rec.episodes, res["episodes"]):
        obs = ep["obs"]
        facts = [f"seed {r['seed']}"] + ([f"table {r['tilt_deg']:+.1f} deg"] if r.get("tilt_deg") is not None else [])
        traces.append(Trace(label=f"{task} episode {r['episode']} ({', '.join(facts)})",
                            point_cloud=np.stack([o["point_cloud"] for o in obs]),
                            ee_pos=np.stack([o["ee_pos"] for o in obs]), ee_rot=np.stack([o["ee_rot"] for o in obs]),
                            predictions=ep["predictions"], success=bool(r["success"])))
    return traces, res


# ---- rerun recording ---------------------------------------------------------------------------------------------
def rerun_missing() -> str | None:
    """``None`` when a usable rerun-sdk is installed, else what to install (a message)."""
    try:
        import rerun as rr
    except ImportError:
        return f"rerun-sdk is not installed: pip install '{RERUN_PACKAGE}' (or the [viz] extra of this package)"
    if not hasattr(rr.RecordingStream, "set_time"):
        return f"rerun-sdk {getattr(rr, '__version__', '?')} is too old: pip install -U '{RERUN_PACKAGE}'"
    return None


def _frame_arrows(rr, pos: np.ndarray, rot: np.ndarray):
    """Arrows3D of one gripper frame: ``pos (3,)``, ``rot (3, 3)`` (columns are the axes)."""
    return rr.Arrows3D(origins=np.repeat(pos[None].astype(np.float32), 3, 0),
                       vectors=(AXIS_LENGTH * rot.T).astype(np.float32), colors=AXIS_COLOURS, radii=0.002)


def _colours(rgb: np.ndarray) -> np.ndarray:
    return (np.clip(rgb, 0.0, 1.0) * 255).round().astype(np.uint8)


def _log_trace(rr, rec, tr: Trace, first_step: int, index: int, rollout: bool) -> int:
    """Log one trace from timeline step ``first_step`` on; returns the next free step."""
    A = tr.n_arms
    preds = {p.step: p for p in tr.predictions}
    if not rollout:
        for i in range(A):
            rec.log(f"world/trajectory/gripper/arm{i}", rr.LineStrips3D([tr.ee_pos[:, i]], colors=PATH_COLOUR,
                                                                       radii=0.0015), static=True)
            if tr.demonstrated is not None:
                rec.log(f"world/trajectory/demonstrated/arm{i}",
                        rr.LineStrips3D([tr.demonstrated[:, i]], colors=DEMONSTRATED_COLOUR, radii=0.002), static=True)
    for t in range(len(tr)):
        rec.set_time("step", sequence=first_step + t)
        if rollout:
            rec.set_time("episode", sequence=index)
            rec.set_time("episode_step", sequence=t)
        if t == 0:
            rec.log("episodes", rr.TextLog(f"{tr.label}: starts ({len(tr)} steps)"))
        pc = tr.point_cloud[t]
        rec.log("world/point_cloud", rr.Points3D(pc[:, :3], colors=_colours(pc[:, 3:6]), radii=0.003))
        for i in range(A):
            rec.log(f"world/gripper/arm{i}", _frame_arrows(rr, tr.ee_pos[t, i], tr.ee_rot[t, i]))
            if rollout:
                rec.log(f"world/trajectory/gripper/arm{i}",
                        rr.LineStrips3D([tr.ee_pos[: t + 1, i]], colors=PATH_COLOUR, radii=0.0015))
            elif tr.demonstrated is not None:
                rec.log(f"world/action/arm{i}", rr.Points3D(tr.demonstrated[t, i][None], colors=DEMONSTRATED_COLOUR,
                                                            radii=0.006))
        p = preds.get(t)
        if p is not None:
            for i in range(A):
                S = p.positions.shape[0]
                rec.log(f"world/trajectory/samples/arm{i}",
                        rr.LineStrips3D(list(p.positions[:, :, i]), radii=0.0012,
                                        colors=SAMPLE_COLOURS[np.arange(S) % len(SAMPLE_COLOURS)]))
                rec.log(f"world/trajectory/executed_chunk/arm{i}",
                        rr.LineStrips3D([p.executed[:, i]], colors=EXECUTED_COLOUR, radii=0.003))
        if t == len(tr) - 1 and tr.success is not None:
            rec.log("episodes", rr.TextLog(f"{tr.label}: {tr.outcome()} after {len(tr)} steps",
                                           level="INFO" if tr.success else "WARN"))
    return first_step + len(tr)


def _summary(traces: Sequence[Trace], rollout: bool) -> str:
    lines = ["# sdp viz", "", "World frame, metres; timeline `step` (control steps at 20 Hz).", ""]
    for tr in traces:
        lines.append(f"- {tr.label}: {len(tr)} steps" + (f", {tr.outcome()}" if tr.success is not None else ""))
    lines += ["", "Gripper frames: x red, y green, z blue."]
    if rollout:
        lines.append("Trajectories: every noise draw of the latest prediction (thin), the executed chunk of draw 0 "
                     "(orange), the executed gripper path (black).")
    else:
        lines.append("Trajectories: the demonstrated action positions (red), the gripper path (black).")
    return "\n".join(lines)


def write_recording(traces: Sequence[Trace], path: str | Path, application: str = "sdp_viz") -> Path:
    """Write ``traces`` one after the other along the timeline ``step`` into the rerun recording ``path`` (``.rrd``;
    entity paths in the module docstring). Traces with predictions are logged as rollouts. Written to a temporary
    file and renamed. Raises ``ImportError`` (with :func:`rerun_missing`'s message) without a usable rerun-sdk."""
    missing = rerun_missing()
    if missing:
        raise ImportError(missing)
    import rerun as rr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    rollout = any(tr.success is not None for tr in traces)
    rec = rr.RecordingStream(application)
    try:
        rec.save(str(tmp))
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("summary", rr.TextDocument(_summary(traces, rollout), media_type="text/markdown"), static=True)
        step = 0
        for k, tr in enumerate(traces):
            step = _log_trace(rr, rec, tr, step, k, rollout)
        rec.flush()
    finally:
        rec.disconnect()
    os.replace(tmp, path)
    return path


# ---- PNG snapshot ------------------------------------------------------------------------------------------------
def _box(tr: Trace, step: int) -> tuple[np.ndarray, float]:
    """Centre and half-size (metres) of the cube a panel shows: the gripper path and the trajectories, padded."""
    pts = [tr.ee_pos.reshape(-1, 3)]
    if tr.demonstrated is not None:
        pts.append(tr.demonstrated.reshape(-1, 3))
    p = tr.prediction_at(step)
    if p is not None:
        pts.append(p.positions.reshape(-1, 3))
    pts = np.concatenate(pts)
    lo, hi = pts.min(0), pts.max(0)
    return (lo + hi) / 2, max(0.15, 0.65 * float((hi - lo).max()))


def _draw_frame(ax, pos: np.ndarray, rot: np.ndarray, length: float, alpha: float, width: float) -> None:
    for k in range(3):
        ax.quiver(*pos, *(length * rot[:, k]), color=AXIS_COLOURS[k] / 255, alpha=alpha, linewidth=width,
                  arrow_length_ratio=0.25, zorder=4)


def _panel(ax, tr: Trace, step: int) -> None:
    step = int(np.clip(step, 0, len(tr) - 1))
    centre, r = _box(tr, step)
    pc = tr.point_cloud[step]
    inside = np.all(np.abs(pc[:, :3] - centre) <= r, axis=1)
    pc = pc[inside]
    ax.computed_zorder = False  # the trajectories and frames stay drawn over the cloud
    ax.scatter(pc[:, 0], pc[:, 1], pc[:, 2], c=np.clip(pc[:, 3:6], 0, 1), s=3, depthshade=False, linewidths=0,
               alpha=0.6, zorder=1)
    every = max(1, len(tr) // 8)
    for i in range(tr.n_arms):
        if tr.demonstrated is not None:
            d = tr.demonstrated[:, i]
            ax.plot(d[:, 0], d[:, 1], d[:, 2], color=DEMONSTRATED_COLOUR / 255, lw=2.0, zorder=2,
                    label="demonstrated actions" if i == 0 else None)
        path = tr.ee_pos[:, i]
        ax.plot(path[:, 0], path[:, 1], path[:, 2], color=PATH_COLOUR / 255, lw=1.2, ls="--", zorder=3,
                label=("executed gripper path" if tr.success is not None else "gripper path") if i == 0 else None)
        for t in range(0, len(tr), every):
            _draw_frame(ax, tr.ee_pos[t, i], tr.ee_rot[t, i], 0.6 * AXIS_LENGTH, 0.45, 1.0)
        _draw_frame(ax, tr.ee_pos[step, i], tr.ee_rot[step, i], AXIS_LENGTH, 1.0, 2.5)
    p = tr.prediction_at(step)
    if p is not None:
        S = p.positions.shape[0]
        for s in range(S):
            for i in range(tr.n_arms):
                q = p.positions[s, :, i]
                ax.plot(q[:, 0], q[:, 1], q[:, 2], color=SAMPLE_COLOURS[s % len(SAMPLE_COLOURS)] / 255, lw=1.0,
                        alpha=0.85, zorder=5, label=f"{S} draws of the prediction" if s == i == 0 else None)
        for i in range(tr.n_arms):
            e = p.executed[:, i]
            ax.plot(e[:, 0], e[:, 1], e[:, 2], color=EXECUTED_COLOUR / 255, lw=3.0, zorder=6,
                    label="executed chunk" if i == 0 else None)
    ax.set_xlim(centre[0] - r, centre[0] + r)
    ax.set_ylim(centre[1] - r, centre[1] + r)
    ax.set_zlim(centre[2] - r, centre[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.set_zlabel("z (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    title = f"{tr.label}\nstep {step} of {len(tr)}" + (f", {tr.outcome()}" if tr.success is not None else "")
    ax.set_title(title, fontsize=9, color=("black" if tr.success is None else ("green" if tr.success else "red")))
    ax.legend(loc="upper left", fontsize=7, framealpha=0.7)


def save_snapshot(traces: Sequence[Trace], path: str | Path, step: int | None = None, title: str | None = None
                  ) -> Path:
    """A PNG of the first :data:`MAX_PANELS` traces side by side, each at ``step`` (clipped to its length; default
    :meth:`Trace.default_step`): the cloud inside the shown cube, the gripper frames, the trajectories."""
    if not traces:
        raise ValueError("no traces to draw")
    plt = pyplot()
    shown = list(traces)[:MAX_PANELS]
    fig = plt.figure(figsize=(6.0 * len(shown), 6.2), dpi=100)
    for k, tr in enumerate(shown):
        ax = fig.add_subplot(1, len(shown), k + 1, projection="3d")
        _panel(ax, tr, tr.default_step() if step is None else step)
    if title:
        more = f" (first {MAX_PANELS} of {len(traces)} shown)" if len(traces) > MAX_PANELS else ""
        fig.suptitle(title + more, fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.95) if title else None)
    return save_figure(fig, path)


# ---- the two jobs --------------------------------------------------------------------------------------------------
def _write(traces: list[Trace], out_dir: Path, stem: str, step: int | None, title: str, recording: bool) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {"snapshot": str(save_snapshot(traces, out_dir / f"{stem}.png", step, title)),
                              "recording": None, "recording_missing": None}
    if recording:
        missing = rerun_missing()
        if missing:
            result["recording_missing"] = missing
        else:
            result["recording"] = str(write_recording(traces, out_dir / f"{stem}.rrd"))
    return result


def visualise_demo(path: str | Path, demo: int | str, out_dir: str | Path, step: int | None = None,
                   recording: bool = True) -> dict:
    """Recording and snapshot of one demonstration into ``out_dir`` (``{file stem}_demo{K}.rrd`` and ``.png``).

    Returns ``{"snapshot": path, "recording": path or None, "recording_missing": None or what to install, "traces"}``;
    without rerun-sdk only the snapshot is written."""
    tr = demo_trace(path, demo)
    name = f"demo_{int(demo)}" if str(demo).isdigit() else str(demo)
    stem = f"{Path(path).stem}_{name.replace('_', '')}"
    result = _write([tr], Path(out_dir), stem, step, f"{Path(path).name}: {name}", recording)
    result["traces"] = [tr]
    return result


def visualise_run(run_dir: str | Path, task: str, tilt: float, episodes: int, out_dir: str | Path, samples: int = 4,
                  seed: int | None = None, step: int | None = None, policy_subdir: str = "policy", device: str = "cpu",
                  progress: bool = True, recording: bool = True) -> dict:
    """Roll out ``RUN_DIR/policy`` for ``episodes`` episodes of ``task`` at tilt level ``tilt`` with ``samples`` noise
    draws per prediction (:func:`run_traces`) and write the recording and snapshot into ``out_dir``
    (``{run name}_{task}_tilt{deg}.rrd`` and ``.png``). Returns what :func:`visualise_demo` does plus ``"episodes"``
    (the runner's per-episode records: seed, success, steps, drawn tilt)."""
    from sdp.policies import load_policy

    policy_dir = Path(run_dir) / policy_subdir
    if not (policy_dir / "config.json").is_file():
        raise FileNotFoundError(f"{policy_dir} holds no saved policy: train first (sdp train --out {run_dir})")
    policy = load_policy(policy_dir, map_location=device)
    policy.eval()
    traces, res = run_traces(policy, task, tilt, episodes, samples=samples, seed=seed, progress=progress)
    name = Path(run_dir).resolve().name
    k = sum(bool(e["success"]) for e in res["episodes"])
    title = f"{name} ({policy.name}) on {task}, tilt level {float(tilt):g} deg: {k}/{len(traces)} successful"
    result = _write(traces, Path(out_dir), f"{name}_{task}_tilt{float(tilt):g}", step, title, recording)
    result.update(traces=traces, episodes=res["episodes"])
    return result
