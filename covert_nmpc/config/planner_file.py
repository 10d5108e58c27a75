"""Backend options from a file: a whole scenario, a preset, or a planner-only file.

A planner-only file holds nothing but ``[planner]`` and its ``[planner.<backend>]``
tables (with their sub-tables), for example::

    [planner.nmpc.solver]
    name = "fatrop"

    [planner.nmpc.build]
    jit = true

It is checked like the ``[planner]`` table of a scenario (every backend table is
validated), and it must hold a table for the backend asked for or a
``[planner.fallback]`` table: a file of options that gives neither is a mistake
(usually a forgotten ``--backend``). Its ``[planner.fallback]`` weights (a scenario's
included) are those of the fallback rule (:func:`load_fallback_weights`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from covert_nmpc.config.overrides import Override, apply_overrides
from covert_nmpc.config.scenario import backend_options, parse_toml, planner_table, scenario_from_dict, source_text
from covert_nmpc.errors import InputError
from covert_nmpc.model import ViolationWeights


def _read(source: str | Path | None, overrides: Sequence[Override]) -> tuple[dict[str, Any], bool]:
    """The parsed TOML of ``source`` (None: no file, an empty planner-only one) with
    ``overrides`` (``--set planner.*``) applied, and whether it is a whole scenario."""
    data = parse_toml(source_text(source)) if source is not None else {}
    return apply_overrides(data, overrides, only="planner"), bool(set(data) - {"planner"})


def load_planner_options(source: str | Path | None, backend: str, overrides: Sequence[Override] = ()) -> Any:
    """The options dataclass of ``backend`` from ``source``: a preset name, a scenario
    file or a planner-only file (its ``[planner.<backend>]`` table; defaults for keys it
    leaves out), with ``overrides`` set (``--set planner.<backend>.<key>=VALUE``);
    None: the defaults with the overrides."""
    data, whole = _read(source, overrides)
    if whole:
        return scenario_from_dict(data).with_backend(backend).planner.options
    table = data.get("planner", {})
    planner_table(table)  # validates [planner] and every [planner.<backend>] table in it
    if source is not None and not isinstance(table.get(backend), dict) and "fallback" not in table:
        given = [f"[planner.{k}]" for k, v in table.items() if isinstance(v, dict) and k != "fallback"]
        raise InputError(
            f"planner.{backend}",
            f"the planner-only file {str(source)!r} has no [planner.{backend}] table (it has: {', '.join(given) or 'none'}); "
            "give the backend whose table it holds, or add the table",
        )
    return backend_options(backend, table.get(backend, {}), f"planner.{backend}")


def load_fallback_weights(source: str | Path | None, overrides: Sequence[Override] = ()) -> ViolationWeights:
    """The ``[planner.fallback]`` weights of ``source`` (a preset, a scenario file or a
    planner-only file; None: none) with ``overrides``; the defaults for keys left out."""
    data, whole = _read(source, overrides)
    if whole:
        return scenario_from_dict(data).planner.fallback
    return planner_table(data.get("planner", {})).fallback
