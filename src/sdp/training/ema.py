"""Exponential moving average of a model's weights, with Diffusion Policy's warm-up schedule of the decay.

After ``n`` updates the next update uses the decay

    k = n - update_after_step - 1
    decay = 0                                                 if k <= 0
    decay = clamp(1 - (1 + k / inv_gamma) ** -power, min_decay, max_decay)   otherwise

(``power = 0.75``: about 0.999 after 10k updates, the 0.9999 cap after about 215k). An update is
``ema = decay * ema + (1 - decay) * model`` for parameters; buffers (normaliser statistics and the like) are copied.
The average is a full copy of the model, so it can be saved or evaluated directly (``ema.model``).
"""

from __future__ import annotations

import copy

import torch
from torch import nn

__all__ = ["EMA", "ema_decay"]


def ema_decay(n_updates: int, power: float = 0.75, max_decay: float = 0.9999, min_decay: float = 0.0,
              inv_gamma: float = 1.0, update_after_step: int = 0) -> float:
    """Decay used by the update that follows ``n_updates`` earlier updates (see the module docstring)."""
    k = n_updates - update_after_step - 1
    if k <= 0:
        return 0.0
    value = 1.0 - (1.0 + k / inv_gamma) ** -power
    return float(min(max(value, min_decay), max_decay))


class EMA:
    """A frozen copy of ``model`` that tracks its weights' moving average.

    Args:
        model: the model being trained (copied; the copy is put in eval mode with gradients off).
        power, max_decay, min_decay, inv_gamma, update_after_step: the decay schedule of :func:`ema_decay`.
    """

    def __init__(self, model: nn.Module, power: float = 0.75, max_decay: float = 0.9999, min_decay: float = 0.0,
                 inv_gamma: float = 1.0, update_after_step: int = 0):
        if not 0.0 <= min_decay <= max_decay < 1.0:
            raise ValueError(f"need 0 <= min_decay <= max_decay < 1, got {min_decay}, {max_decay}")
        if power <= 0 or inv_gamma <= 0:
            raise ValueError(f"power and inv_gamma must be > 0, got {power}, {inv_gamma}")
        self.model = copy.deepcopy(model).eval().requires_grad_(False)
        self.schedule = dict(power=power, max_decay=max_decay, min_decay=min_decay, inv_gamma=inv_gamma,
                             update_after_step=update_after_step)
        self.n_updates = 0
        self.decay = 0.0

    @torch.no_grad()
    def update(self, model: nn.Module) -> float:
        """Move the average towards ``model`` (same architecture); returns the decay used."""
        self.decay = ema_decay(self.n_updates, **self.schedule)
        ema_params = [p for p in self.model.parameters()]
        params = [p.detach() for p in model.parameters()]
        if len(ema_params) != len(params):
            raise ValueError(f"EMA.update: model has {len(params)} parameters, the average {len(ema_params)}")
        if ema_params:
            # ema + (1 - decay) * (p - ema) == decay * ema + (1 - decay) * p
            torch._foreach_lerp_(ema_params, [p.to(e.dtype) for p, e in zip(params, ema_params)], 1.0 - self.decay)
        for eb, b in zip(self.model.buffers(), model.buffers()):
            eb.copy_(b)
        self.n_updates += 1
        return self.decay

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "n_updates": self.n_updates, "decay": self.decay}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.n_updates = int(state["n_updates"])
        self.decay = float(state["decay"])
