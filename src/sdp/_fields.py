"""``config_field``: a dataclass field that carries the help of its command-line option (``sdp.cli._config_args``
builds every command's options from its config dataclass this way)."""

from __future__ import annotations

import dataclasses
from typing import Any

__all__ = ["config_field"]


def config_field(default: Any = dataclasses.MISSING, help: str = "", *, factory: Any = dataclasses.MISSING,
                 **metadata: Any) -> Any:
    """A dataclass field with ``default`` (or ``default_factory=factory``) and, in its metadata, the help of its
    option: ``help`` without the default (the command line adds it, or puts it at ``{default}``); for a flag, what
    giving it does (``--no-NAME`` where the field defaults to ``True``). ``none=`` says what ``None`` means,
    ``choices=`` lists the allowed values."""
    return dataclasses.field(default=default, default_factory=factory, metadata={"help": help, **metadata})
