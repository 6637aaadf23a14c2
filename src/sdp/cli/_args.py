"""Argument types shared by the command modules (the leading underscore keeps this module from being a command)."""

from __future__ import annotations

import argparse

__all__ = ["key_value"]


def key_value(text: str) -> tuple[str, str]:
    """``"KEY=VALUE"`` -> ``(KEY, VALUE)``, both stripped (split at the first ``=``); an argparse ``type``."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    k, v = text.split("=", 1)
    return k.strip(), v.strip()
