"""Typed loading of TOML tables into frozen dataclasses.

:func:`load_table` checks every key of a table against the fields of a dataclass:
unknown keys, missing required keys and values of the wrong type are rejected with an
:class:`~covert_nmpc.errors.InputError` that names the dotted key and the value. A key
an options class names in its ``REMOVED_OPTIONS`` (key -> what replaced it) is
rejected with that explanation.

A dataclass field that is a dataclass is a sub-table (``[planner.nmpc.solver]``). Keys
left out of a sub-table take the parent's default of that field (so a parent may
default its part to other values than the part's class does). A key of an older flat
table that now lives in a sub-table is rejected naming where it moved: found by name
in the sub-tables, or by the class's ``MOVED_OPTIONS`` (old key -> new dotted key)
where it was renamed, and a sub-table whose name is now a plain key by its
``MOVED_TABLES`` (old table -> new table). A class's ``SHARED_OPTIONS`` (dotted key of a sub-table -> its
own key) names keys of its parts that it sets from one key of its own (the hybrid's
one memory limit for both parts): they are no keys of the sub-tables.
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

from covert_nmpc.errors import InputError, unknown_key


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def convert(value: Any, tp: Any, path: str, base: Any = None) -> Any:
    """Convert a TOML value to the annotated type ``tp`` or raise InputError; ``base``:
    the defaults of a dataclass ``tp`` (None: its class defaults)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:
            return convert(value, inner[0], path, base)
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
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return load_table(tp, value, path, base)
    raise TypeError(f"unsupported field type {tp} at {path}")


def load_table(cls: type, table: Any, path: str, base: Any = None) -> Any:
    """Build dataclass ``cls`` from a TOML table (a dict), validating every key; keys
    left out take the values of ``base`` (an instance of ``cls``), else the defaults."""
    if not isinstance(table, dict):
        raise InputError(path, f"must be a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    removed = getattr(cls, "REMOVED_OPTIONS", {})
    for dotted, own in getattr(cls, "SHARED_OPTIONS", {}).items():
        *tables, last = dotted.split(".")
        sub: Any = table
        for name in tables:
            sub = sub.get(name) if isinstance(sub, dict) else None
        if isinstance(sub, dict) and last in sub and not isinstance(sub[last], dict):  # a table of that name: the part's to judge
            prefix = f"{path}." if path else ""
            raise InputError(f"{prefix}{dotted}", f"is no key here: {prefix}{own} sets it for every part")
    moved_tables = getattr(cls, "MOVED_TABLES", {})
    for key, value in table.items():
        key_path = f"{path}.{key}" if path else key
        if key in moved_tables and isinstance(value, dict):
            where = f"{path}.{moved_tables[key]}" if path else moved_tables[key]
            raise InputError(key_path, f"this table moved to [{where}] ({key} is now a key of its own: docs/configuration.md)")
        if key in removed and key not in fields:
            raise InputError(key_path, f"was removed: {removed[key]}")
        if key not in fields or (dataclasses.is_dataclass(hints[key]) and not isinstance(value, dict)):
            moved = moved_to(cls, key)
            if moved:
                where = " or ".join(f"{path}.{m}" if path else m for m in moved)
                raise InputError(key_path, f"moved to {where} (the options are grouped in sub-tables: docs/configuration.md)")
        if key not in fields:
            raise unknown_key(key_path, key, fields)
    kwargs = {}
    for name, f in fields.items():
        key_path = f"{path}.{name}" if path else name
        if name in table:
            part_base = _default(f, base) if _dataclass_of(hints[name]) is not None else None
            kwargs[name] = convert(table[name], hints[name], key_path, part_base)
        elif base is None and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise InputError(key_path, "missing")
    try:
        return cls(**kwargs) if base is None else dataclasses.replace(base, **kwargs)
    except InputError as err:
        if err.field and not err.field.startswith(path):
            raise InputError(f"{path}.{err.field}" if path else err.field, err.message) from None
        raise


def moved_to(cls: type, key: str) -> list[str]:
    """Where the key ``key`` of an older flat table of ``cls`` is now, as keys dotted
    from ``cls`` (empty: nowhere). ``MOVED_OPTIONS`` names renamed keys; others are
    found by name in the sub-tables, at any depth."""
    renamed = getattr(cls, "MOVED_OPTIONS", {})
    if key in renamed:
        return [renamed[key]]
    hints = typing.get_type_hints(cls)
    found = []
    for f in dataclasses.fields(cls):
        tp = _dataclass_of(hints[f.name])
        if tp is None:
            continue
        names = {g.name for g in dataclasses.fields(tp)}
        found += [f"{f.name}.{key}"] if key in names and _dataclass_of(typing.get_type_hints(tp)[key]) is None else []
        found += [f"{f.name}.{m}" for m in moved_to(tp, key) if f"{f.name}.{m}" not in found]
    return found


def _dataclass_of(tp: Any) -> type | None:
    """``tp`` if it is a dataclass, else None."""
    return tp if isinstance(tp, type) and dataclasses.is_dataclass(tp) else None


def _default(f: dataclasses.Field, base: Any) -> Any:
    """The default of field ``f`` (of ``base`` if given): the base of its sub-table."""
    return getattr(base, f.name) if base is not None else field_default(f)


def field_default(f: dataclasses.Field) -> Any:
    """The default value of field ``f`` (its factory's value; None when it has none)."""
    if f.default is not dataclasses.MISSING:
        return f.default
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else None


def table_of(obj: Any) -> dict[str, Any]:
    """The inverse of :func:`load_table`: a dataclass as a TOML-ready dict (None dropped,
    and the keys of parts that ``SHARED_OPTIONS`` says the parent sets)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None:
            continue
        out[f.name] = plain(value)
    for dotted in getattr(obj, "SHARED_OPTIONS", {}):
        *tables, last = dotted.split(".")
        sub = out
        for name in tables:
            sub = sub.get(name, {})
        sub.pop(last, None)
    return out


def hidden_keys(cls: type, field: str, hidden: frozenset[str] = frozenset()) -> frozenset[str]:
    """The keys of the sub-table ``field`` of ``cls`` (dotted from it) that a parent sets
    itself (``cls``'s ``SHARED_OPTIONS``, and ``hidden``: those of ``cls`` dotted from
    it that its own parents set): not written, not listed."""
    prefix = f"{field}."
    return frozenset(k[len(prefix):] for k in (*getattr(cls, "SHARED_OPTIONS", {}), *hidden) if k.startswith(prefix))


def plain(value: Any) -> Any:
    """A field value as TOML-ready data: Enums to their values, tuples to lists, dataclasses to tables."""
    if isinstance(value, enum.Enum):
        return value.value
    if dataclasses.is_dataclass(value):
        return table_of(value)
    if isinstance(value, tuple):
        return [plain(v) for v in value]
    return value
