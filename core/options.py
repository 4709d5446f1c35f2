"""Typed config tables: one dataclass per TOML table (a driver's options, a cell section), built from the
table with a one-line error naming the key for anything unknown, mistyped, non-finite or out of range.

    @dataclass(frozen=True)
    class CameraOptions:
        width: int = option(640, "image width, px", min=1, max=4096)

    parse_options(CameraOptions, {"width": "wide"}, "[camera]")
    # ConfigError: [camera] width: expected an integer, got "wide"

Nothing is coerced silently: 30.5 is not an integer, "1" is not a number, 1 is not a bool.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, Union

from targo.core.errors import ConfigError


def option(
    default: Any = dataclasses.MISSING,
    help: str = "",
    *,
    min: float | None = None,
    max: float | None = None,
    required: bool = False,
) -> Any:
    """A dataclass field with its help text and bounds (inclusive). `required`: no default; the table must
    give it. A list default is copied per instance."""
    meta = {"help": help, "min": min, "max": max}
    if required or default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=functools.partial(copy.copy, default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def check_vector3(name: str, v: list[float] | None) -> None:
    """A section's optional [x, y, z] (a __post_init__ check: the ValueError becomes the table's one line)."""
    if v is not None and len(v) != 3:
        raise ValueError(f"{name} must be a list of 3 numbers, got {len(v)}")


def _show(value: Any) -> str:
    """A value for a one-line message: a plain string in quotes, anything else (or a string with a newline or
    other control character) as repr, cut to 60 characters."""
    text = f'"{value}"' if isinstance(value, str) and value.isprintable() else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def key_name(key: Any) -> str:
    """A table key for a one-line message: as written when it is a plain printable name, else repr."""
    return key if isinstance(key, str) and key and key.isprintable() and key.strip() == key else repr(key)


def _type_name(tp: Any) -> str:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Literal:
        return " / ".join(_show(a) for a in args)
    if origin in (Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return " or ".join(_type_name(a) for a in inner) + (" (optional)" if len(inner) < len(args) else "")
    if origin in (list, tuple):
        return f"list of {_type_name(args[0])}" if args else "list"
    if dataclasses.is_dataclass(tp):
        return "table"
    return {int: "integer", float: "number", bool: "true or false", str: "string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _check(value: Any, tp: Any, meta: Mapping[str, Any], where: str) -> Any:
    """`value` as type `tp`, or a ConfigError naming `where`."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        errors = []
        for a in inner:
            try:
                return _check(value, a, meta, where)
            except ConfigError as e:
                errors.append(e)
        if len(inner) == 1:
            raise errors[0]
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {_show(value)}")
    if origin is Literal:
        if not any(type(value) is type(a) and value == a for a in args):
            raise ConfigError(f"{where}: expected one of {', '.join(_show(a) for a in args)}, got {_show(value)}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a {_type_name(tp)}, got {_show(value)}")
        item = args[0] if args else Any
        out = [value_ if item is Any else _check(value_, item, meta, f"{where}[{i}]") for i, value_ in enumerate(value)]
        return out if origin is list else tuple(out)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):  # a nested table: its own typed options
        return parse_options(tp, value, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {_show(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {_show(value)}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {_show(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {_show(value)}")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {_show(value)}")
        return value
    else:
        raise TypeError(f"{where}: option type {tp!r} is not supported")
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None and value < lo or hi is not None and value > hi:
        bounds = (
            f"from {lo} to {hi}"
            if lo is not None and hi is not None
            else (f">= {lo}" if lo is not None else f"<= {hi}")
        )
        raise ConfigError(f"{where}: expected {bounds}, got {_show(value)}")
    return value


def parse_options(cls: type, table: Any, where: str):
    """An instance of the dataclass `cls` from a TOML table; `where` names the table in errors ("[camera]")."""
    if isinstance(table, cls):
        return table
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table, got {_show(table)}")
    fields = dataclasses.fields(cls)
    names = [f.name for f in fields]
    unknown = sorted(set(table) - set(names), key=str)
    if unknown:
        raise ConfigError(f"{where}: unknown option(s) {', '.join(map(key_name, unknown))} (known: {', '.join(names)})")
    hints = typing.get_type_hints(cls)
    values = {}
    for f in fields:
        if f.name in table:
            values[f.name] = _check(table[f.name], hints[f.name], f.metadata, f"{where} {f.name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where} {f.name}: required ({_type_name(hints[f.name])}: {f.metadata.get('help', '')})")
    try:
        return cls(**values)
    except ValueError as e:  # a check across fields in __post_init__
        raise ConfigError(f"{where}: {e}") from None


def describe(cls: type) -> list[dict]:
    """Each option of `cls`: name, type, default (None when required), help, bounds; for `drivers list --json`
    and the README's tables."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default, required = f.default, False
        elif f.default_factory is not dataclasses.MISSING:
            default, required = f.default_factory(), False
        else:
            default, required = None, True
        out.append(
            {
                "name": f.name,
                "type": _type_name(hints[f.name]),
                "default": default,
                "required": required,
                "help": f.metadata.get("help", ""),
                "min": f.metadata.get("min"),
                "max": f.metadata.get("max"),
            }
        )
    return out
