"""Training dataset: windows of ``To`` observations and ``H`` actions over one or more robomimic-style hdf5 files.

Every frame is converted once to the training layout of docs/interfaces.md and held in flat arrays, and batches are
gathered with one fancy-index per key, so building a batch is a negligible part of a training step (memory and
timings of a typical file: docs/training.md). The arrays are either read into this process's memory (``cache="off"``,
the default) or written once to a cache on disk and memory-mapped (``cache="auto"`` or a folder,
:mod:`sdp.data.cache`): data-parallel processes on one machine then share one copy, a dataset larger than the memory
streams from disk, and a later run opens the cache instead of converting again. Both give the same batches.

A sample (one window, no batch axis; float32, world frame, metres)::

    point_cloud (To, N, 6)     ee_pos (To, A, 3)     ee_rot (To, A, 3, 3)     gripper (To, A, 1)     action (H, A, 13)

:meth:`DemoDataset.get_batch` stacks samples along a leading ``B`` axis; :meth:`DemoDataset.normalizer_batch` returns
every window (point clouds left out by default) for ``policy.fit_normalizer``.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sdp_client.keys import OBS_KEYS

from . import cache as _cache
from .episodes import Episode, check_orientation_key, iter_episodes
from .resample import resample_point_clouds
from .sequence import window_frames, window_starts
from .validate import episode_quaternion_problems, open_demo_file, validate_file

__all__ = ["DemoDataset", "OBS_KEYS", "ACTION_KEY"]

ACTION_KEY = "action"
_LOW_DIM = ("ee_pos", "ee_rot", "gripper", "action")


def _load_checked(path: Path, on_episode: Callable[[Episode], None] | None = None, **kwargs: Any) -> list[Episode]:
    """:func:`sdp.data.episodes.load_episodes` with clear errors for files that h5py cannot open or read (not hdf5,
    truncated, locked, damaged: the error names the file, and the demo and key where a read failed), then a check that
    the quaternions are stored ``(x, y, z, w)`` (:func:`sdp.data.validate.quaternion_convention`): refused when the
    actions show they are not, a warning when only the start pose suggests it. ``on_episode`` is called on each episode
    as it is read (to move its point clouds out, for example)."""
    try:
        episodes = []
        for e in iter_episodes(path, **kwargs):
            if on_episode is not None:
                on_episode(e)
            episodes.append(e)
    except FileNotFoundError:
        raise
    except OSError as e:
        try:
            open_demo_file(path).close()
        except OSError as why:
            raise why from e
        unreadable = [m for m in validate_file(path).problems if "cannot be read" in m]
        raise OSError(f"{path}:{unreadable[0]}" if unreadable else f"{path}: cannot be read ({e})") from e
    from_actions, from_start = episode_quaternion_problems(episodes)
    if from_actions:
        more = f" (and {len(from_actions) - 1} more like it)" if len(from_actions) > 1 else ""
        raise ValueError(from_actions[0] + more)
    for msg in from_start:  # an assumption about the start pose: a warning, not a refusal
        warnings.warn(msg, stacklevel=3)
    return episodes


def _concatenate_and_release(episodes: list[Episode]) -> np.ndarray:
    """Point clouds of all episodes in one ``(F, N, 6)`` array, dropping each episode's copy once it is moved, so
    that loading peaks near one copy of the data instead of two."""
    first = episodes[0].point_cloud
    out = np.empty((sum(len(e) for e in episodes), *first.shape[1:]), dtype=first.dtype)
    i = 0
    for e in episodes:
        out[i: i + len(e)] = e.point_cloud
        i += len(e)
        e.point_cloud = None
    return out


def _frames_and_points(path: Path, max_demos: int | None) -> tuple[int, int | None] | None:
    """``(frames, points per frame of the first demo)`` of the demos a load of ``path`` reads, from the file's
    metadata, or ``None`` when the file is not readable that far (the loader then names what is wrong)."""
    from .episodes import demo_names

    try:
        with open_demo_file(path) as f:
            names = demo_names(f["data"])[:max_demos]
            frames = sum(int(f["data"][n]["actions"].shape[0]) for n in names)
            pc = f["data"][names[0]]["obs"].get("point_cloud")
            return frames, (int(pc.shape[1]) if pc is not None and pc.ndim == 3 else None)
    except (OSError, KeyError, IndexError, ValueError, TypeError):
        return None


def _write_layout(folder: Path, paths: Sequence[Path], n_points: int | None, n_arms: int | None,
                  with_point_cloud: bool, max_demos: int | None, resample: Callable,
                  orientation_key: str = "eef_quat") -> dict[str, Any]:
    """Convert ``paths`` into ``folder`` as ``.npy`` arrays of the training layout, one demo's point clouds in memory at
    a time; returns what the cache's ``meta.json`` keeps (episode names and lengths, arms, points, warnings)."""
    counts = []
    for path in paths:
        c = _frames_and_points(path, max_demos)
        if c is None:  # unreadable before its first frame count: the loader's error says why
            _load_checked(path, n_arms=n_arms, with_point_cloud=with_point_cloud, max_demos=max_demos,
                          resample=resample, orientation_key=orientation_key)
            raise ValueError(f"{path}: cannot be read as robomimic-style demonstrations")
        counts.append(c)
    writer, n_out = None, n_points
    if with_point_cloud:
        n_out = n_points if n_points is not None else counts[0][1]
        if n_out is None:  # no (T, N, 6) point cloud in the first demo: the loader's error says why
            _load_checked(paths[0], n_arms=n_arms, with_point_cloud=True, max_demos=max_demos, resample=resample,
                          orientation_key=orientation_key)
            raise ValueError(f"{paths[0]}: no point clouds (T, N, 6) in its first demo")
        writer = _cache.NpyWriter(folder / "point_cloud.npy", (sum(c[0] for c in counts), n_out, 6), np.float32)

    def move_points(e: Episode) -> None:
        if writer is None:
            return
        if e.point_cloud.shape[1] != n_out:
            raise ValueError(f"point clouds have different point counts {sorted({n_out, e.point_cloud.shape[1]})} "
                             f"across demos (first at {e.name}); set n_points to resample them to one count")
        writer.append(e.point_cloud)
        e.point_cloud = None

    episodes: list[Episode] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            for path in paths:
                eps = _load_checked(path, on_episode=move_points, n_arms=n_arms, with_point_cloud=with_point_cloud,
                                    max_demos=max_demos, resample=resample, orientation_key=orientation_key)
                n_arms = eps[0].ee_pos.shape[1]
                episodes.extend(eps)
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
    if writer is not None:
        writer.close()
    for k in _LOW_DIM:
        _cache.save_npy(folder / f"{k}.npy", np.concatenate([getattr(e, k) for e in episodes]))
    return {"episode_names": [e.name for e in episodes], "lengths": [len(e) for e in episodes], "n_arms": n_arms,
            "n_points": n_out, "warnings": list(dict.fromkeys(str(w.message) for w in caught))}


class DemoDataset(torch.utils.data.Dataset):
    """Sequence windows over the demonstrations of one or more hdf5 files (held in memory, or memory-mapped from the
    cache).

    Args:
        paths: one file or a list of files; demos are concatenated in file order, then demo-number order.
        n_obs_steps: ``To``; horizon: ``H``; n_action_steps: actions executed per prediction (sets the end padding).
        n_points: ``N`` wanted; clouds with another count are resampled at load time (``None`` keeps the file's count,
            which must then agree across demos).
        n_arms: ``A``; ``None`` takes it from the first file (all files must agree).
        with_point_cloud: load ``obs/point_cloud`` (``False`` for low-dimensional use and faster loading).
        resample: ``"fps"`` (deterministic farthest point sampling, as the benchmark's observations) or ``"random"``
            (seeded choice); see :mod:`sdp.data.resample`.
        pad_before, pad_after: window padding at episode ends; default ``To - 1`` and ``n_action_steps - 1``.
        max_demos: use only the first ``max_demos`` demos of each file.
        seed: seed of ``resample="random"``.
        cache: ``"off"`` (default): read the arrays into this process's memory; ``"auto"``: memory-map them from the
            cache folder ``$SDP_DATA_CACHE``, else ``.sdp_cache`` beside the first file (``~/.cache/sdp/data`` when
            that cannot be written), writing the entry first if it is not there; a folder: the same in that folder
            (:mod:`sdp.data.cache`).
        orientation_key: the gripper orientation is read from ``obs/robot{i}_<orientation_key>`` (default robomimic's
            ``eef_quat``; ``eef_quat_site`` for robosuite's grip site, see :func:`sdp.data.episodes.load_episodes`).

    Attributes:
        cache_path: the cache entry the arrays are mapped from, ``None`` when they are in memory.
    """

    def __init__(self, paths: str | Path | Sequence[str | Path], n_obs_steps: int = 2, horizon: int = 16,
                 n_action_steps: int = 8, n_points: int | None = None, n_arms: int | None = None,
                 with_point_cloud: bool = True, resample: str = "fps", pad_before: int | None = None,
                 pad_after: int | None = None, max_demos: int | None = None, seed: int = 0,
                 cache: str | os.PathLike | None = "off", orientation_key: str = "eef_quat"):
        super().__init__()
        if isinstance(paths, (str, Path)):
            paths = [paths]
        self.paths = [Path(p) for p in paths]
        self.orientation_key = check_orientation_key(orientation_key)
        if not self.paths:
            raise ValueError("DemoDataset needs at least one hdf5 file")
        if not 1 <= n_obs_steps <= horizon:
            raise ValueError(f"need 1 <= n_obs_steps <= horizon, got n_obs_steps={n_obs_steps}, horizon={horizon}")
        self.n_obs_steps, self.horizon, self.n_action_steps = n_obs_steps, horizon, n_action_steps
        self.pad_before = n_obs_steps - 1 if pad_before is None else pad_before
        self.pad_after = n_action_steps - 1 if pad_after is None else pad_after

        def _resample(pc: np.ndarray) -> np.ndarray:
            return pc if n_points is None else resample_point_clouds(pc, n_points, method=resample, seed=seed)

        cache_dir = _cache.resolve_cache_dir(cache, self.paths)
        self.cache_path: Path | None = None
        if cache_dir is None:
            self._read_into_memory(n_arms, with_point_cloud, max_demos, _resample, self.orientation_key)
            self.n_points = self.arrays["point_cloud"].shape[1] if with_point_cloud else n_points
        else:
            for p in self.paths:
                if not p.is_file():
                    raise FileNotFoundError(f"demonstration file {p} not found")
            options = {"n_points": n_points, "n_arms": n_arms, "with_point_cloud": bool(with_point_cloud),
                       "resample": resample if n_points is not None else None, "max_demos": max_demos,
                       "seed": seed if n_points is not None and resample == "random" else None}
            if self.orientation_key != "eef_quat":  # only then: the entries of the default keep their names
                options["orientation_key"] = self.orientation_key
            entry = _cache.open_or_build(cache_dir, self.paths, options, lambda folder: _write_layout(
                folder, self.paths, n_points, n_arms, with_point_cloud, max_demos, _resample, self.orientation_key))
            for msg in entry.meta.get("warnings", []):
                warnings.warn(msg, stacklevel=2)
            self.cache_path = entry.path
            self.n_arms = int(entry.meta["n_arms"])
            self.episode_names = list(entry.meta["episode_names"])
            self.lengths = np.asarray(entry.meta["lengths"], dtype=np.int64)
            self.offsets = np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64)
            self.arrays = entry.arrays
            self.n_points = entry.meta["n_points"]
        self.starts = window_starts(self.lengths, horizon, self.pad_before, self.pad_after)
        self.frames = window_frames(self.starts, self.lengths, self.offsets, horizon)  # (W, H) global frame indices

    def _read_into_memory(self, n_arms: int | None, with_point_cloud: bool, max_demos: int | None,
                          resample: Callable, orientation_key: str) -> None:
        """Read every file into this process's memory (``cache="off"``)."""
        episodes: list[Episode] = []
        for path in self.paths:
            eps = _load_checked(path, n_arms=n_arms, with_point_cloud=with_point_cloud, max_demos=max_demos,
                                resample=resample, orientation_key=orientation_key)
            n_arms = eps[0].ee_pos.shape[1]
            episodes.extend(eps)
        self.n_arms = n_arms
        self.episode_names = [e.name for e in episodes]
        self.lengths = np.array([len(e) for e in episodes], dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64)
        self.arrays: dict[str, np.ndarray] = {k: np.concatenate([getattr(e, k) for e in episodes]) for k in _LOW_DIM}
        if with_point_cloud:
            counts = {e.point_cloud.shape[1] for e in episodes}
            if len(counts) > 1:
                raise ValueError(f"point clouds have different point counts {sorted(counts)} across demos; "
                                 f"set n_points to resample them to one count")
            self.arrays["point_cloud"] = _concatenate_and_release(episodes)

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (``DataLoader`` workers, ``spawn``): memory-mapped arrays travel as their cache entry, not their
        data."""
        state = dict(self.__dict__)
        if self.cache_path is not None:
            state["arrays"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self.arrays is None:
            self.arrays = {npy.stem: np.load(npy, mmap_mode="r") for npy in sorted(self.cache_path.glob("*.npy"))}

    @classmethod
    def for_policy(cls, paths, config: Any, **kwargs) -> DemoDataset:
        """A dataset shaped for a policy config (anything with ``n_obs_steps``, ``horizon``, ``n_action_steps``,
        ``n_points``, ``n_arms``)."""
        return cls(paths, n_obs_steps=config.n_obs_steps, horizon=config.horizon, n_action_steps=config.n_action_steps,
                   n_points=config.n_points, n_arms=config.n_arms, **kwargs)

    # ---- size and description ---------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.frames.shape[0]

    @property
    def n_episodes(self) -> int:
        return len(self.lengths)

    @property
    def n_frames(self) -> int:
        return int(self.lengths.sum())

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays (held in memory, or mapped from the cache) and of the window table."""
        return int(sum(a.nbytes for a in self.arrays.values()) + self.frames.nbytes)

    def describe(self) -> str:
        where = "in memory" if self.cache_path is None else f"memory-mapped from {self.cache_path}"
        return (f"{self.n_episodes} demos from {len(self.paths)} file(s), {self.n_frames} frames, {len(self)} windows "
                f"(To={self.n_obs_steps}, H={self.horizon}), A={self.n_arms}, N={self.n_points}, "
                f"{self.nbytes / 2**20:.0f} MiB {where}")

    # ---- samples and batches ----------------------------------------------------------------------------------------
    def _gather(self, frames: np.ndarray, keys: Sequence[str]) -> dict[str, torch.Tensor]:
        """``frames (B, H)`` global indices -> batch dict; observations take the first ``To`` columns."""
        obs_frames = frames[:, : self.n_obs_steps]
        out = {}
        for k in keys:
            idx = frames if k == ACTION_KEY else obs_frames
            out[k] = torch.from_numpy(self.arrays[k][idx])
        return out

    def _keys(self, with_point_cloud: bool) -> list[str]:
        keys = [k for k in OBS_KEYS if k in self.arrays and (with_point_cloud or k != "point_cloud")]
        return keys + [ACTION_KEY]

    def get_batch(self, indices: Sequence[int] | np.ndarray, with_point_cloud: bool = True) -> dict[str, torch.Tensor]:
        """Windows ``indices`` stacked: ``point_cloud (B, To, N, 6)``, ``ee_pos (B, To, A, 3)``,
        ``ee_rot (B, To, A, 3, 3)``, ``gripper (B, To, A, 1)``, ``action (B, H, A, 13)`` (float32 CPU tensors that own
        their memory)."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < -len(self) or idx.max() >= len(self)):
            raise IndexError(f"window index out of range for a dataset of {len(self)} windows")
        return self._gather(self.frames[idx], self._keys(with_point_cloud))

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        """One window without the batch axis (for ``torch.utils.data.DataLoader``)."""
        return {k: v[0] for k, v in self.get_batch([i]).items()}

    def normalizer_batch(self, max_windows: int | None = None, with_point_cloud: bool = False,
                         seed: int = 0) -> dict[str, torch.Tensor]:
        """Every window (or a seeded subset of ``max_windows``) as one batch, for ``policy.fit_normalizer``.

        Point clouds are left out unless ``with_point_cloud`` (they are large and the SDP normaliser does not need
        them).
        """
        idx = np.arange(len(self))
        if max_windows is not None and max_windows < len(self):
            idx = np.sort(np.random.default_rng(seed).choice(len(self), size=max_windows, replace=False))
        return self.get_batch(idx, with_point_cloud=with_point_cloud)

    # ---- splits -----------------------------------------------------------------------------------------------------
    def subset(self, episodes: Sequence[int]) -> DemoDataset:
        """A dataset of the episodes ``episodes`` (indices into :attr:`episode_names`, in the given order) with the same
        window settings. Arrays in memory are copied, so the two datasets are independent; memory-mapped ones (read
        only) are shared, the subset's windows pointing into them."""
        eps = [int(e) for e in episodes]
        if not eps:
            raise ValueError("subset: give at least one episode")
        if len(set(eps)) != len(eps) or min(eps) < 0 or max(eps) >= self.n_episodes:
            raise ValueError(f"subset: episodes must be distinct indices in [0, {self.n_episodes}), got {eps}")
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out.episode_names = [self.episode_names[e] for e in eps]
        out.lengths = self.lengths[eps].copy()
        if self.cache_path is None:
            rows = np.concatenate([np.arange(self.offsets[e], self.offsets[e] + self.lengths[e]) for e in eps])
            out.offsets = np.concatenate([[0], np.cumsum(out.lengths)[:-1]]).astype(np.int64)
            out.arrays = {k: np.ascontiguousarray(a[rows]) for k, a in self.arrays.items()}
        else:
            out.offsets = self.offsets[eps].copy()
        out.starts = window_starts(out.lengths, self.horizon, self.pad_before, self.pad_after)
        out.frames = window_frames(out.starts, out.lengths, out.offsets, self.horizon)
        return out

    def split(self, val_demos: int) -> tuple[DemoDataset, DemoDataset | None]:
        """``(train, validation)``: the last ``val_demos`` episodes (in file order, then demo order) held out; ``(self,
        None)`` for ``val_demos = 0``. Raises when nothing would be left to train on."""
        if val_demos < 0:
            raise ValueError(f"val_demos must be >= 0, got {val_demos}")
        if val_demos == 0:
            return self, None
        if val_demos >= self.n_episodes:
            raise ValueError(f"val_demos={val_demos} holds out every one of the {self.n_episodes} demos; "
                             f"keep at least one for training")
        n = self.n_episodes - val_demos
        return self.subset(range(n)), self.subset(range(n, self.n_episodes))

    def episode_of(self, window: int) -> tuple[str, int]:
        """``(demo name, start frame)`` of a window (start may be negative: padding)."""
        ep, s = self.starts[window]
        return self.episode_names[int(ep)], int(s)
