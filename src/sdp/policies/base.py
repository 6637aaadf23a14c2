"""The policy interface every policy implements, with the deployment queues and save/load shared by all.

Timeline of :meth:`Policy.select_action` (``To`` observations in, ``n_action_steps`` actions out per prediction)::

    observations:  o[t-To+1] ... o[t]                (the queue holds the last To steps; the first is repeated at start)
    prediction:    a[t-To+1] ... a[t] a[t+1] ... a[t+H-To]   (H actions; index To-1 is the action for step t)
    executed:                    a[t] ... a[t+n_action_steps-1]   then predict again
"""

from __future__ import annotations

import json
import os
from collections import deque
from pathlib import Path
from typing import Any, ClassVar

import torch
from safetensors.torch import load_file
from safetensors.torch import save as save_safetensors
from torch import nn

from sdp._atomic import atomic_write_bytes
from sdp_client.keys import OBS_KEYS

from .config import PolicyConfig
from .guidance import PrefixGuide

__all__ = ["Policy", "OBS_KEYS", "ACTION_KEY", "INFERENCE_FIELDS"]

ACTION_KEY = "action"
INFERENCE_FIELDS = ("num_inference_steps", "sampler", "clip_sample", "n_action_steps", "jit_inference",
                    "binary_gripper")
"""Config fields that only change how a trained policy samples or executes (no weight depends on them)."""


class Policy(nn.Module):
    """Base class: ``fit_normalizer``, ``compute_loss``, ``predict_action`` are the policy's own; the rest is shared."""

    name: ClassVar[str] = ""
    config_class: ClassVar[type[PolicyConfig]] = PolicyConfig

    def __init__(self, config: PolicyConfig):
        super().__init__()
        if not isinstance(config, self.config_class):
            raise TypeError(f"{type(self).__name__} needs a {self.config_class.__name__}, got {type(config).__name__}")
        self.config = config
        self._obs_queue: deque[dict[str, torch.Tensor]] = deque(maxlen=config.n_obs_steps)
        self._action_queue: deque[torch.Tensor] = deque()

    # ---- the policy's own -------------------------------------------------------------------------------------------
    def fit_normalizer(self, batch: dict[str, torch.Tensor]) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def compute_loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def predict_action(self, obs: dict[str, torch.Tensor], initial_noise: torch.Tensor | None = None,
                       generator: torch.Generator | None = None,
                       guide: PrefixGuide | None = None) -> dict[str, torch.Tensor]:  # pragma: no cover
        """``{"action": (B, H, A, 13)}`` world frame; ``guide`` (:class:`~sdp.policies.guidance.PrefixGuide`): sample
        consistently with a previous plan (real-time chunking)."""
        raise NotImplementedError

    def roundtrip_actions(self, obs: dict[str, torch.Tensor], action: torch.Tensor) -> torch.Tensor:
        """World-frame actions ``(B, H, A, 13)`` turned into the network's layout for observations ``obs`` (frames,
        normaliser, layout) and back by the steps that turn a sampled chunk into actions (un-normalisation, rotation
        projection, gripper execution). A correct pipeline returns ``action`` up to those projections; the oracle of
        :mod:`sdp.workflows.diagnose` runs demonstrations through it."""  # pragma: no cover - abstract
        raise NotImplementedError(f"{type(self).__name__} does not implement roundtrip_actions")

    def executed_gripper(self, g: torch.Tensor) -> torch.Tensor:
        """Normalised gripper commands (training range at ``[-1, 1]``) as executed: unchanged, or the nearer end of the
        range with ``binary_gripper``."""
        if not getattr(self.config, "binary_gripper", False):
            return g
        return torch.where(g > 0, torch.ones_like(g), -torch.ones_like(g))

    # ---- deployment -------------------------------------------------------------------------------------------------
    def freeze_traces(self) -> None:
        """Trace no new input signatures from now on (:meth:`sdp.policies._traced.TraceCache.freeze`): a server calls
        this after tracing its own shapes, so that clients sending new shapes cannot grow its memory. A policy
        without traced inference has nothing to freeze."""
        cache = getattr(self, "_traces", None)
        if cache is not None:
            cache.freeze()

    def reset(self) -> None:
        """Clear the observation and action queues (call at the start of every episode)."""
        self._obs_queue.clear()
        self._action_queue.clear()

    @torch.no_grad()
    def select_action(self, obs_step: dict[str, torch.Tensor]) -> torch.Tensor:
        """One control step: push ``obs_step`` (keys of :data:`OBS_KEYS` without the ``To`` axis), return
        ``(B, A, 13)``.

        Predicts a new chunk when the action queue is empty, then pops one action per call.
        """
        missing = [k for k in OBS_KEYS if k not in obs_step]
        if missing:
            raise KeyError(f"select_action: observation is missing keys {missing}; expected {list(OBS_KEYS)}")
        self._obs_queue.append({k: obs_step[k] for k in OBS_KEYS})
        while len(self._obs_queue) < self.config.n_obs_steps:  # episode start: repeat the first observation
            self._obs_queue.appendleft(self._obs_queue[0])
        if not self._action_queue:
            obs = {k: torch.stack([o[k] for o in self._obs_queue], dim=1) for k in OBS_KEYS}
            actions = self.predict_action(obs)["action"]  # (B, H, A, 13)
            start = self.config.n_obs_steps - 1
            for i in range(start, start + self.config.n_action_steps):
                self._action_queue.append(actions[:, i])
        return self._action_queue.popleft()

    # ---- save / load ------------------------------------------------------------------------------------------------
    def set_inference(self, overrides: dict[str, Any]) -> None:
        """Change sampling settings of a (trained) policy: keys from :data:`INFERENCE_FIELDS` that its config has,
        string values (``--set key=value``) parsed by the field's type; the config is validated again. Resets the
        observation and action queues."""
        bad = sorted(k for k in overrides if k not in INFERENCE_FIELDS or not hasattr(self.config, k))
        if bad:
            known = [k for k in INFERENCE_FIELDS if hasattr(self.config, k)]
            raise ValueError(f"{self.name}: cannot change {bad} after training; inference settings: {known}")
        self.config = self.config.with_overrides(dict(overrides))
        self.reset()

    def save_pretrained(self, directory: str | os.PathLike) -> Path:
        """Write ``config.json`` and ``model.safetensors`` (weights and normaliser) atomically into ``directory``."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().to("cpu").contiguous() for k, v in self.state_dict().items()}
        atomic_write_bytes(d / "model.safetensors", save_safetensors(state))
        meta = {"policy": self.name, "config": self.config.to_dict()}
        atomic_write_bytes(d / "config.json", json.dumps(meta, indent=2).encode())
        return d

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike, map_location: str | torch.device = "cpu",
                        revision: str | None = None):
        """Load a policy written by :meth:`save_pretrained` (checks that it is this class's policy): a folder, or a
        Hub repository id ``owner/name`` (``revision``: a branch, tag or commit; :mod:`sdp.policies.hub`)."""
        from .hub import resolve_pretrained

        d = resolve_pretrained(directory, revision=revision)
        cfg_path, weights = d / "config.json", d / "model.safetensors"
        for p in (cfg_path, weights):
            if not p.is_file():
                raise FileNotFoundError(f"{p} not found: not a saved policy folder")
        meta = json.loads(cfg_path.read_text())
        if meta.get("policy") != cls.name:
            raise ValueError(f"{d} holds a {meta.get('policy')!r} policy, not {cls.name!r}")
        policy = cls(cls.config_class.from_dict(meta["config"]))
        state = load_file(str(weights), device=str(map_location))
        dtype = next((v.dtype for v in state.values() if v.is_floating_point()), None)
        if dtype is not None:
            policy.to(dtype)  # keep the saved precision (a float64 policy reloads bit for bit)
        policy.load_state_dict(state)
        return policy.to(map_location)

    def extra_repr(self) -> str:
        return f"policy={self.name!r}"

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    @property
    def dtype(self) -> torch.dtype:
        return next(self.parameters()).dtype

    @staticmethod
    def _describe(batch: dict[str, Any]) -> str:
        return ", ".join(f"{k}: {tuple(v.shape)}" for k, v in batch.items() if isinstance(v, torch.Tensor))
