"""Tidy tables: one observation per row, one variable per column (CSV, and Parquet
when pyarrow is importable).

A table is a list of column names and a list of rows (dicts). CSV cells are written
with Python's ``csv`` module: numbers as ``repr`` floats, booleans as ``True``/``False``,
missing values (None, NaN) as empty cells, so ``pandas.read_csv`` gives numeric,
boolean and NaN columns without options. The metrics tables of a compare directory
are built here from each cell's ``metrics.json`` (docs/comparisons.md lists the columns).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from covert_nmpc.io_utils import atomic_write_bytes, atomic_write_text
from covert_nmpc.sim.metrics_record import RunMetrics


@dataclass(frozen=True)
class Table:
    """Named columns and rows; a row lacking a column has a missing value there."""

    name: str
    columns: tuple[str, ...]
    rows: tuple[dict[str, Any], ...]

    def column(self, name: str) -> list[Any]:
        return [r.get(name) for r in self.rows]


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def csv_text(table: Table) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(table.columns)
    for row in table.rows:
        writer.writerow([_cell(row.get(c)) for c in table.columns])
    return buffer.getvalue()


def parquet_available() -> bool:
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


def _parquet_bytes(table: Table) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    def clean(v: Any) -> Any:
        return None if isinstance(v, float) and math.isnan(v) else v

    data = {c: [clean(r.get(c)) for r in table.rows] for c in table.columns}
    sink = io.BytesIO()
    pq.write_table(pa.table(data), sink)
    return sink.getvalue()


def write_tables(tables: Iterable[Table], out_dir: Path) -> tuple[list[Path], bool]:
    """Write ``<name>.csv`` for every table, and ``<name>.parquet`` when pyarrow is
    importable. Returns the paths written and whether Parquet was written."""
    out_dir = Path(out_dir)
    parquet = parquet_available()
    paths = []
    for table in tables:
        path = out_dir / f"{table.name}.csv"
        atomic_write_text(path, csv_text(table))
        paths.append(path)
        if parquet:
            path = out_dir / f"{table.name}.parquet"
            atomic_write_bytes(path, _parquet_bytes(table))
            paths.append(path)
    return paths, parquet


# -- the metrics of a compare directory -------------------------------------------

#: Identity of a cell, first in every metrics table.
CELL_KEYS = ("cell", "scenario", "backend", "horizon", "constraints", "estimation", "seed", "slots", "complete")


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten(f"{prefix}_{key}" if prefix else key, item, out)
    else:
        out[prefix] = value


def _columns(rows: list[dict[str, Any]], first: tuple[str, ...]) -> tuple[str, ...]:
    seen = list(first)
    for row in rows:
        for key in row:
            if key not in seen:
                seen.append(key)
    return tuple(seen)


def metrics_tables(cells: list[tuple[str, RunMetrics]]) -> list[Table]:
    """The tidy tables of ``(cell id, metrics)`` pairs.

    ``metrics``: one row per cell, every scalar of its ``metrics.json``
    (:meth:`RunMetrics.to_dict`; nested objects flattened with ``_``, for example
    ``solve_time_median_s``). ``metrics_per_uav``: one row per (cell, UAV).
    ``metrics_per_uav_node``: one row per (cell, UAV, node) with the per-node disguise.
    """
    per_cell, per_uav, per_node = [], [], []
    for cell_id, m in cells:
        d = m.to_dict()
        ident = {"cell": cell_id, **{k: d[k] for k in CELL_KEYS[1:]}}
        row: dict[str, Any] = dict(ident)
        for key, value in d.items():
            if key != "per_uav" and key not in ident:
                _flatten(key, value, row)
        per_cell.append(row)
        for h, (u, ud) in enumerate(zip(m.per_uav, d["per_uav"])):
            urow: dict[str, Any] = {**ident, "uav": h, "uav_name": u.name}
            means = u.disguise_mean_per_slot_per_node
            totals = u.disguise_cumulative_per_node
            for key, value in ud.items():
                if key in ("name", "disguise_mean_per_slot_per_node", "disguise_cumulative_per_node"):
                    continue
                _flatten(key, value, urow)
            urow["disguise_mean_per_slot"] = sum(means) / len(means) if means else None
            urow["disguise_cumulative"] = sum(totals) if totals else 0.0
            per_uav.append(urow)
            for j, total in enumerate(totals):
                per_node.append(
                    {
                        **ident,
                        "uav": h,
                        "node": j,
                        "disguise_mean_per_slot": means[j] if j < len(means) else None,
                        "disguise_cumulative": total,
                    }
                )
    return [
        Table("metrics", _columns(per_cell, CELL_KEYS), tuple(per_cell)),
        Table("metrics_per_uav", _columns(per_uav, CELL_KEYS + ("uav", "uav_name")), tuple(per_uav)),
        Table("metrics_per_uav_node", _columns(per_node, CELL_KEYS + ("uav", "node")), tuple(per_node)),
    ]
