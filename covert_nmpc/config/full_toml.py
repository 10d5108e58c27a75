"""A scenario written out in full: every table, every key, every default.

``covert-nmpc scenarios NAME --full`` prints it. Beyond the tables of the scenario it
writes ``[estimation.kalman]``, ``[planner.fallback]`` and one ``[planner.<backend>]``
table per registered backend, with its sub-tables such as ``[planner.nmpc.solver]``
(the scenario's own values where it gives a table, the defaults elsewhere). A key whose value is unset (None) cannot be written (TOML has no
null); each table lists such keys in a comment. :func:`~covert_nmpc.config.scenario.parse_scenario`
of the text flies exactly like the scenario it came from.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import tomli_w

from covert_nmpc.config.docfield import INTERNAL
from covert_nmpc.config.scenario import Scenario, backend_options
from covert_nmpc.config.tables import hidden_keys, plain
from covert_nmpc.planners.registry import backend_names

_BARE = set("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")


def _key(key: str) -> str:
    return key if key and set(key) <= _BARE else tomli_w.dumps({key: 0}).rsplit(" = ", 1)[0]


def _value(value: Any) -> str:
    """A TOML value on one line (arrays and inline tables are not broken up)."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }" if value else "{}"
    return tomli_w.dumps({"v": value})[len("v = "):].rstrip("\n")


def _table(header: str, obj: Any, skip: tuple[str, ...] = (), hidden: frozenset[str] = frozenset()) -> str:
    """``[header]`` with the keys of dataclass ``obj`` but ``skip`` (nested tables are
    written separately), and a comment naming the keys that are unset (None). A field
    that is itself an options dataclass follows as the sub-table ``[header.field]``;
    ``hidden``: keys (dotted from ``obj``) a parent sets itself (not written)."""
    lines, unset, nested = [header], [], []
    for f in dataclasses.fields(obj):
        if f.metadata.get(INTERNAL) or f.name in skip or f.name in hidden:
            continue
        value = getattr(obj, f.name)
        if value is None:
            unset.append(f.name)
        elif dataclasses.is_dataclass(value):
            nested.append(_table(f"{header[:-1]}.{_key(f.name)}]", value, hidden=hidden_keys(type(obj), f.name, hidden)))
        else:
            lines.append(f"{_key(f.name)} = {_value(plain(value))}")
    if unset:
        lines.append(f"# unset (no value; add the key to set it): {', '.join(unset)}")
    return "\n".join(["\n".join(lines) + "\n", *nested])


def scenario_to_full_toml(s: Scenario, title: str = "") -> str:
    """The whole scenario as TOML text with every table and every default."""
    name = title or s.run.name
    parts = [
        f"# {name}: every table with every key (covert-nmpc scenarios {name} --full).\n"
        "# covert-nmpc options lists the meaning, unit and default of each key.\n",
        _table("[scenario]", s.run),
        _table("[model]", s.model),
    ]
    for array, items in (("uavs", s.uavs), ("roads", s.roads), ("nodes", s.nodes), ("faults", s.faults), ("no_fly", s.no_fly), ("keep_in", s.keep_in)):
        parts += [_table(f"[[{array}]]", item) for item in items]
    parts.append(_table("[estimation]", s.estimation, skip=("kalman",)))
    parts.append(_table("[estimation.kalman]", s.estimation.kalman))
    parts.append(_table("[planner]", s.planner, skip=("fallback",)))
    parts.append(_table("[planner.fallback]", s.planner.fallback))
    parts.append(_table("[energy]", s.energy))
    for backend in backend_names():
        if backend == s.planner.backend:
            options = s.planner.options
        else:
            options = backend_options(backend, s.planner.other_options.get(backend, {}), f"planner.{backend}")
        parts.append(_table(f"[planner.{_key(backend)}]", options))
    return "\n".join(parts)
