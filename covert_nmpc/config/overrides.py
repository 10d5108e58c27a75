"""``--set KEY=VALUE``: one option of a scenario changed from the command line.

``KEY`` is the dotted path of the option in the scenario's TOML (``model.C_db``,
``planner.nmpc.solver.max_iter``); an array of tables is addressed by index, counted
from 0 (``uavs.0.S``). ``VALUE`` is a TOML value (``5``, ``5.0``, ``true``, ``[1, 2]``,
``"text"``); a bare word that is no TOML value (``nmpc``, ``rolling``) is taken as a
string, so enum values need no quotes. The overrides are applied, in order, to the
parsed TOML before the scenario is built (:func:`apply_overrides`), so every value is
typed and checked by its option's own field, and an unknown key is refused with the
file's own message ("unknown key (known: ...); did you mean ...?").
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

from covert_nmpc.errors import InputError

FIELD = "--set"


def parse_value(text: str) -> Any:
    """``text`` as a TOML value; a bare word that is none (``nmpc``) as the string itself.
    Text that opens like a TOML string, array or inline table must be one."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError as err:
        stripped = text.strip()
        if not stripped or stripped[0] in "\"'[{" or "\n" in text:
            raise InputError(FIELD, f"{text!r} is not a TOML value ({err})") from None
        return stripped


@dataclass(frozen=True)
class Override:
    """One ``--set KEY=VALUE``: the dotted key as given and its parsed value."""

    key: str
    value: Any

    @classmethod
    def parse(cls, text: str) -> "Override":
        key, eq, value = text.partition("=")
        key = key.strip()
        if not eq or not key:
            raise InputError(FIELD, f"needs KEY=VALUE, got {text!r} (for example --set model.C_db=5.0)")
        parts = key.split(".")
        if any(not p.strip() or p != p.strip() for p in parts):
            raise InputError(FIELD, f"{key!r} is no dotted key (for example planner.nmpc.solver.max_iter)")
        return cls(key, parse_value(value))

    @property
    def parts(self) -> tuple[str, ...]:
        return tuple(self.key.split("."))

    @property
    def text(self) -> str:
        """``KEY=VALUE`` with the value in TOML (as recorded in a command line)."""
        return f"{self.key}={toml_value(self.value)}"


def parse_overrides(texts: Iterable[str] | None) -> tuple[Override, ...]:
    """Every ``--set`` of a command line, in order (None: none given)."""
    return tuple(Override.parse(t) for t in texts or ())


def apply_overrides(data: dict[str, Any], overrides: Sequence[Override], *, only: str | None = None) -> dict[str, Any]:
    """A copy of the parsed TOML ``data`` with every override set (a missing table on
    the way is created, an array of tables is indexed); ``only``: the first part every
    key must have (``planner`` on ``solve``)."""
    out = copy.deepcopy(data)
    for o in overrides:
        parts = o.parts
        if only is not None and parts[0] != only:
            raise InputError(f"{FIELD} {o.key}", f"only {only}.* keys can be set here")
        node: Any = out
        for depth, part in enumerate(parts[:-1]):
            node = _step(node, part, parts[: depth + 1], parts[depth + 1], o.key)
        _put(node, parts[-1], o.value, parts, o.key)
    return out


def _where(parts: Sequence[str]) -> str:
    return ".".join(parts)


def _index(node: list, part: str, parts: Sequence[str], key: str) -> int:
    table = _where(parts[:-1])
    if not part.isdigit():
        raise InputError(f"{FIELD} {key}", f"{table} is an array of tables: address one by its index, {table}.0.<key>")
    index = int(part)
    if index >= len(node):
        raise InputError(f"{FIELD} {key}", f"index {index} is beyond the {len(node)} [[{table}]] tables (counted from 0)")
    return index


def _step(node: Any, part: str, parts: Sequence[str], following: str, key: str) -> Any:
    """The table (or array of tables) ``part`` of ``node``, created when missing."""
    if isinstance(node, list):
        node = node[_index(node, part, parts, key)]
        if not isinstance(node, dict):
            raise InputError(f"{FIELD} {key}", f"{_where(parts)} is a value, not a table")
        return node
    if not isinstance(node, dict):
        raise InputError(f"{FIELD} {key}", f"{_where(parts[:-1])} is a value, not a table")
    if part not in node:
        if following.isdigit():
            raise InputError(f"{FIELD} {key}", f"the scenario has no [[{_where(parts)}]] tables to index")
        node[part] = {}
    child = node[part]
    if not isinstance(child, (dict, list)):
        raise InputError(f"{FIELD} {key}", f"{_where(parts)} is a value ({toml_value(child)}), not a table")
    return child


def _put(node: Any, part: str, value: Any, parts: Sequence[str], key: str) -> None:
    if isinstance(node, list):
        node[_index(node, part, parts, key)] = value
    elif isinstance(node, dict):
        if isinstance(node.get(part), (dict, list)) and not isinstance(value, type(node[part])):
            raise InputError(f"{FIELD} {key}", f"is a table: set one of its keys, {key}.<key>")
        node[part] = value
    else:
        raise InputError(f"{FIELD} {key}", f"{_where(parts[:-1])} is a value, not a table")


def toml_value(value: Any) -> str:
    """``value`` written as TOML (the inverse of :func:`parse_value` for plain data)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + " }"
    return repr(value) if isinstance(value, float) else str(value)


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """A parsed TOML dict as dotted keys to values (arrays of tables by index)."""
    out: dict[str, Any] = {}
    if isinstance(data, dict):
        for k, v in data.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(data, list) and data and all(isinstance(v, dict) for v in data):
        for i, v in enumerate(data):
            out.update(flatten(v, f"{prefix}.{i}"))
    else:
        out[prefix] = data
    return out


def changed_options(before: dict[str, Any], after: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """(dotted key, value before, value after) of every option that differs between two
    scenario dicts (:func:`~covert_nmpc.config.scenario.scenario_to_dict`); None: not set."""
    a, b = flatten(before), flatten(after)
    return [(k, a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
