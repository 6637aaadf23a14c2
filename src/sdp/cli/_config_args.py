"""Command-line options derived from a dataclass: one option per field, named, typed and documented by the field.

A field becomes ``--field-name`` (underscores as dashes) with ``dest`` the field's name. Its annotation gives the
argparse type: ``int``, ``float``, ``str`` (``X | None`` the same as ``X``); ``bool`` a flag that sets the value
that is not the default (``--name`` for a default of ``False``, ``--no-name`` for ``True``); ``tuple[X, ...]`` and
``list[X]`` one or more values, ``tuple[X, X]`` exactly two; ``dict`` a repeatable ``KEY=VALUE`` option. Its
metadata gives the help (``"help"``), what ``None`` means (``"none"``, shown as the default) and allowed values
(``"choices"``). The default shown in the help is the field's own, written in as ``{default}`` if the help has that
placeholder, else appended. Every option's argparse default is ``None``, so :func:`given_values` can tell the
settings given on the command line from the rest (which the caller may fill from elsewhere, e.g. a saved run).
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from typing import Any

__all__ = ["ConfigOption", "add_config_options", "given_values", "field_default"]


@dataclasses.dataclass(frozen=True)
class ConfigOption:
    """The option of one dataclass field: its name on the command line, the field, and the default it shows."""

    flag: str
    field: dataclasses.Field
    kind: str  # "value", "flag", "many" (nargs), "dict" (repeatable KEY=VALUE)
    shown_default: str | None  # the default as the help writes it (for None: metadata "none"); None: not shown

    @property
    def dest(self) -> str:
        return self.field.name


def field_default(f: dataclasses.Field) -> Any:
    """The default of a field (its ``default_factory()`` if it has one); ``dataclasses.MISSING`` if it has none."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _format_value(value: Any) -> str:
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):  # short (1, 0.5, 1e-08) where that is the same number
        return f"{value:g}" if float(f"{value:g}") == value else repr(value)
    if isinstance(value, (tuple, list)):
        return " ".join(_format_value(v) for v in value)
    return str(value)


def _shown_default(f: dataclasses.Field, kind: str) -> str | None:
    default = field_default(f)
    if kind == "flag" or default is dataclasses.MISSING:
        return None
    if default is None:
        return f.metadata.get("none")
    if isinstance(default, (tuple, list, dict)) and not default:
        return None
    return _format_value(default)


def _help(f: dataclasses.Field, kind: str, shown: str | None) -> str | None:
    text = f.metadata.get("help", "")
    if "{default}" in text:
        text = text.replace("{default}", "none" if shown is None else shown)
    elif shown is not None:
        text = f"{text} (default{':' if field_default(f) is None else ''} {shown})"
    if kind == "dict":
        text += " (repeatable)"
    return text.strip().replace("%", "%%") or None


def _without_none(hint: Any) -> Any:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return hint


def _argparse_kwargs(name: str, hint: Any, default: Any, key_value: Callable[[str], Any] | None) -> tuple[str, dict]:
    """(kind, argparse keyword arguments) for a field of type ``hint``."""
    hint = _without_none(hint)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is bool:
        return "flag", {"action": "store_const", "const": not default}
    if hint in (int, float, str):
        return "value", {"type": hint}
    if origin in (tuple, list) and args:
        if (origin is tuple and len(args) == 2 and args[1] is Ellipsis) or origin is list:
            item, nargs = args[0], "+"
        elif origin is tuple and len(set(args)) == 1:
            item, nargs = args[0], len(args)
        else:
            item, nargs = None, None
        if item in (int, float, str):
            return "many", {"type": item, "nargs": nargs}
    if (hint is dict or origin is dict) and key_value is not None:
        return "dict", {"type": key_value, "action": "append"}
    raise TypeError(f"no command-line option for field {name!r} of type {hint!r}: exclude it or give it a simpler type")


def add_config_options(
    parser: argparse.ArgumentParser,
    cls: type,
    *,
    exclude: Iterable[str] = (),
    flags: Mapping[str, str] | None = None,
    extra: Mapping[str, Mapping[str, Any]] | None = None,
    key_value: Callable[[str], Any] | None = None,
) -> list[ConfigOption]:
    """Add an option to ``parser`` for every field of the dataclass ``cls`` except those in ``exclude``, in field order.

    ``flags`` names the options whose name is not the field's (``{field: "--flag"}``); ``extra`` adds argparse
    keyword arguments to a field's option (``metavar``, ``required``); ``key_value`` parses one ``KEY=VALUE`` of a
    ``dict`` field into a ``(key, value)`` pair. Returns the options added, for :func:`given_values`.
    """
    flags, extra, exclude = dict(flags or {}), dict(extra or {}), set(exclude)
    names = {f.name for f in dataclasses.fields(cls)}
    stray = sorted((set(flags) | set(extra) | exclude) - names)
    if stray:
        raise ValueError(f"{cls.__name__} has no fields {stray}")
    hints = typing.get_type_hints(cls)
    options = []
    for f in dataclasses.fields(cls):
        if f.name in exclude:
            continue
        default = field_default(f)
        kind, kwargs = _argparse_kwargs(f.name, hints[f.name], default, key_value)
        flag = flags.get(f.name) or ("--no-" if kind == "flag" and default else "--") + f.name.replace("_", "-")
        shown = _shown_default(f, kind)
        if "choices" in f.metadata:
            kwargs["choices"] = tuple(f.metadata["choices"])
        parser.add_argument(flag, dest=f.name, default=None, help=_help(f, kind, shown), **kwargs,
                            **extra.get(f.name, {}))
        options.append(ConfigOption(flag, f, kind, shown))
    return options


def given_values(args: argparse.Namespace, options: Iterable[ConfigOption]) -> dict[str, Any]:
    """``{field: value}`` of the options given on the command line (a ``dict`` field's pairs as a dict)."""
    given = {}
    for option in options:
        value = getattr(args, option.dest, None)
        if value is not None:
            given[option.dest] = dict(value) if option.kind == "dict" else value
    return given
