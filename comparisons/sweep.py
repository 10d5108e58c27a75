"""Closed-loop sweeps: scenarios x backends x constraints x seeds, one run per cell.

Each cell is an ordinary run directory (``<out>/runs/<cell id>/``, written atomically
by :func:`covert_nmpc.runs.run_scenario`), so an interrupted sweep resumes where it
stopped and a finished sweep reruns nothing. Cells run on a local process pool, or on
an existing Dask cluster given its scheduler address; a cell's result depends only on
the cell (its seed fixes every random draw), so both give the same results.
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from covert_nmpc.config.scenario import ConstraintMode, load_scenario
from covert_nmpc.errors import InputError
from covert_nmpc.io_utils import atomic_write_text
from covert_nmpc.provenance import code_fingerprint


@dataclass(frozen=True)
class Cell:
    """One closed-loop run of a sweep."""

    scenario: str  #: preset name or scenario file
    backend: str
    constraints: ConstraintMode
    seed: int
    slots: int

    @property
    def id(self) -> str:
        name = Path(self.scenario).stem if self.scenario.endswith(".toml") else self.scenario
        return f"{name}__{self.backend}__{self.constraints.value}__seed{self.seed}__k{self.slots}"


@dataclass(frozen=True)
class SweepSpec:
    scenarios: tuple[str, ...]
    backends: tuple[str, ...]
    constraints: tuple[ConstraintMode, ...]
    seeds: tuple[int, ...]
    slots: int | None = None  #: None: each scenario's own

    def cells(self) -> list[Cell]:
        out = []
        for scen in self.scenarios:
            slots = self.slots or load_scenario(scen).run.slots
            for backend in self.backends:
                for mode in self.constraints:
                    if backend == "random" and mode is ConstraintMode.NOMINAL and ConstraintMode.ROBUST in self.constraints:
                        continue  # the baseline ignores constraints: one mode is enough
                    for seed in self.seeds:
                        out.append(Cell(scen, backend, mode, seed, slots))
        return out


def cell_dir(root: Path, cell: Cell) -> Path:
    return root / "runs" / cell.id


#: Written beside a finished cell's run: the code fingerprint that produced it.
PROVENANCE_FILE = "provenance.json"


def cell_done(root: Path, cell: Cell) -> dict | None:
    """The metrics of a finished cell, or None if it must (re)run: missing, partial, or
    computed by other code (its :data:`PROVENANCE_FILE` does not name this code's
    :func:`~covert_nmpc.provenance.code_fingerprint`)."""
    directory = cell_dir(root, cell)
    try:
        metrics = json.loads((directory / "metrics.json").read_text())
        provenance = json.loads((directory / PROVENANCE_FILE).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if not isinstance(provenance, dict) or provenance.get("code") != code_fingerprint():
        return None
    return metrics if metrics.get("complete") else None


def run_cell(cell: Cell, root: str) -> dict:
    """Run one cell (in a worker process) and return its metrics."""
    from covert_nmpc.runs import run_scenario

    root_path = Path(root)
    done = cell_done(root_path, cell)
    if done is not None:
        return done
    scenario = load_scenario(cell.scenario).with_backend(cell.backend, cell.constraints)
    scenario = scenario.with_run(seed=cell.seed, slots=cell.slots)
    outcome = run_scenario(scenario, cell_dir(root_path, cell), force=True, plots=False)
    if outcome.error is not None:
        raise RuntimeError(f"cell {cell.id} failed: {outcome.log.meta.get('error')}")
    atomic_write_text(cell_dir(root_path, cell) / PROVENANCE_FILE, json.dumps({"code": code_fingerprint()}))
    return outcome.metrics


def run_sweep(
    spec: SweepSpec,
    root: Path,
    *,
    workers: int = 1,
    dask_scheduler: str | None = None,
    on_done: Callable[[Cell, dict], None] | None = None,
) -> dict[str, dict]:
    """Run every cell not already done; returns metrics by cell id."""
    root = Path(root)
    (root / "runs").mkdir(parents=True, exist_ok=True)
    cells = spec.cells()
    results: dict[str, dict] = {}
    todo = []
    for cell in cells:
        done = cell_done(root, cell)
        if done is None:
            todo.append(cell)
        else:
            results[cell.id] = done
            if on_done:
                on_done(cell, done)
    if dask_scheduler:
        _run_dask(todo, root, dask_scheduler, results, on_done)
    elif workers <= 1:
        for cell in todo:
            results[cell.id] = run_cell(cell, str(root))
            if on_done:
                on_done(cell, results[cell.id])
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(run_cell, cell, str(root)): cell for cell in todo}
            for fut in as_completed(futures):
                cell = futures[fut]
                results[cell.id] = fut.result()
                if on_done:
                    on_done(cell, results[cell.id])
    return {c.id: results[c.id] for c in cells}


def _run_dask(todo: Iterable[Cell], root: Path, address: str, results: dict, on_done) -> None:
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:
        raise InputError("--dask-scheduler", "needs the dask extra: pip install 'covert-nmpc[dask]'") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as err:
        raise InputError("--dask-scheduler", f"cannot connect to {address}: {err}") from None
    with client:
        futures = {client.submit(run_cell, cell, str(root), pure=False): cell for cell in todo}
        for fut in dask_completed(list(futures)):
            cell = futures[fut]
            results[cell.id] = fut.result()
            if on_done:
                on_done(cell, results[cell.id])
