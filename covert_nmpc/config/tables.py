"""Typed loading of TOML tables into frozen dataclasses.

:func:`load_table` checks every key of a table against the fields of a dataclass:
unknown keys, missing required keys and values of the wrong type are rejected with an
:class:`~covert_nmpc.errors.InputError` that names the dotted key and the value. A key
an options class names in its ``REMOVED_OPTIONS`` (key -> what replaced it) is
rejected with that explanation.
Supported field types: bool, int, float, str, Enum subclasses, ``X | None``,
``tuple[float, ...]``, ``tuple[tuple[float, ...], ...]`` and nested dataclasses.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from typing import Any

from covert_nmpc.errors import InputError


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def convert(value: Any, tp: Any, path: str) -> Any:
    """Convert a TOML value to the annotated type ``tp`` or raise InputError."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:
            return convert(value, inner[0], path)
        raise TypeError(f"unsupported union {tp}")
    if tp is bool:
        if not isinstance(value, bool):
            raise InputError(path, f"must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(path, f"must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(path, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise InputError(path, f"must be finite, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise InputError(path, f"must be a string, got {value!r}")
        return value
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        choices = [m.value for m in tp]
        if value not in choices:
            raise InputError(path, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
        return tp(value)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise InputError(path, f"must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(v, args[0], f"{path}[{k}]") for k, v in enumerate(value))
        if len(value) != len(args):
            raise InputError(path, f"must have {len(args)} entries, got {len(value)}")
        return tuple(convert(v, a, f"{path}[{k}]") for k, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(tp):
        return load_table(tp, value, path)
    raise TypeError(f"unsupported field type {tp} at {path}")


def load_table(cls: type, table: Any, path: str) -> Any:
    """Build dataclass ``cls`` from a TOML table (a dict), validating every key."""
    if not isinstance(table, dict):
        raise InputError(path, f"must be a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    removed = getattr(cls, "REMOVED_OPTIONS", {})
    for key in table:
        if key in removed and key not in fields:
            raise InputError(f"{path}.{key}" if path else key, f"was removed: {removed[key]}")
        if key not in fields:
            known = ", ".join(sorted(fields)) or "none"
            raise InputError(f"{path}.{key}" if path else key, f"unknown key (known: {known})")
    kwargs = {}
    for name, f in fields.items():
        key_path = f"{path}.{name}" if path else name
        if name in table:
            kwargs[name] = convert(table[name], hints[name], key_path)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise InputError(key_path, "missing")
    try:
        return cls(**kwargs)
    except InputError as err:
        if err.field and not err.field.startswith(path):
            raise InputError(f"{path}.{err.field}" if path else err.field, err.message) from None
        raise


def table_of(obj: Any) -> dict[str, Any]:
    """The inverse of :func:`load_table`: a dataclass as a TOML-ready dict (None dropped)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None:
            continue
        out[f.name] = plain(value)
    return out


def plain(value: Any) -> Any:
    """A field value as TOML-ready data: Enums to their values, tuples to lists, dataclasses to tables."""
    if isinstance(value, enum.Enum):
        return value.value
    if dataclasses.is_dataclass(value):
        return table_of(value)
    if isinstance(value, tuple):
        return [plain(v) for v in value]
    return value
