"""Scalar logging of a run: TensorBoard always (``RUN_DIR/tb``), Weights & Biases when asked. Main process only."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

__all__ = ["RunLogger"]

log = logging.getLogger(__name__)


class RunLogger:
    """``log({"train/loss": 0.1, ...}, step)`` to TensorBoard and optionally wandb.

    Args:
        directory: TensorBoard folder.
        enabled: ``False`` on non-main processes (every call is then a no-op).
        wandb_project: log to this wandb project too (``None``: no wandb); wandb_config: the run's settings;
            wandb_id: resume this wandb run.
        purge_step: on resume, the step the run continues from: TensorBoard hides the events at and after it that
            the interrupted run wrote after its last checkpoint.
    """

    def __init__(self, directory: str | Path, enabled: bool = True, wandb_project: str | None = None,
                 wandb_config: dict[str, Any] | None = None, wandb_id: str | None = None,
                 purge_step: int | None = None):
        self.enabled = enabled
        self._tb = None
        self._wandb = None
        if not enabled:
            return
        from torch.utils.tensorboard import SummaryWriter

        self._tb = SummaryWriter(log_dir=str(directory), purge_step=purge_step)
        if wandb_project:
            try:
                import wandb
            except ImportError as e:
                raise ImportError("wandb logging was asked for but wandb is not installed: pip install wandb") from e
            self._wandb = wandb.init(project=wandb_project, config=wandb_config, dir=str(Path(directory).parent),
                                     id=wandb_id, resume="allow" if wandb_id else None)

    @property
    def wandb_id(self) -> str | None:
        return None if self._wandb is None else self._wandb.id

    def log(self, metrics: dict[str, float], step: int) -> None:
        if not self.enabled:
            return
        for k, v in metrics.items():
            self._tb.add_scalar(k, float(v), global_step=step)
        if self._wandb is not None:
            self._wandb.log(dict(metrics), step=step)

    def flush(self) -> None:
        if self._tb is not None:
            self._tb.flush()

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None
        if self._wandb is not None:
            self._wandb.finish()
            self._wandb = None
