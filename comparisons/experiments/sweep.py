"""Closed-loop sweeps: scenarios x backends (at horizons) x constraints x seeds, one run per cell.

Each cell is an ordinary run directory (``<out>/runs/<cell id>/``, written atomically
by :func:`covert_nmpc.runs.run_scenario`), so an interrupted sweep resumes where it
stopped and a finished sweep reruns nothing. A cell is reused only if it has the
identity it would have now (:func:`cell_identity`: the code and the scenario as flown,
so an edited scenario file or other code reruns it, replacing the old directory).
Cells run on a local process pool, or on an existing Dask cluster given its scheduler
address; a cell's result depends only on the cell (its seed fixes every random draw),
so both give the same results.

A backend is flown at its own horizon (its ``[planner.<backend>] horizon``, else the
scenario's ``[model] L``), or at one given as a lane label ``nmpc@L=10``
(:class:`~covert_nmpc.planners.horizon.Lane`) or by ``horizons`` (every backend without
a horizon of its own label at each of them): one backend at several horizons gives
several cells side by side, filed under ``<scenario>__nmpc@L=10__...``.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from covert_nmpc.config.scenario import ConstraintMode, Scenario, load_scenario
from covert_nmpc.config.overrides import Override
from covert_nmpc.errors import InputError
from covert_nmpc.io_utils import atomic_write_text
from covert_nmpc.planners.horizon import Lane
from covert_nmpc.planners.budget import ProblemSize
from covert_nmpc.planners.registry import capabilities_of, get_backend
from covert_nmpc.feasibility import solver_refusal
from covert_nmpc.provenance import code_fingerprint, scenario_fingerprint
from covert_nmpc.sim.metrics_record import RunMetrics


@dataclass(frozen=True)
class Cell:
    """One closed-loop run of a sweep."""

    scenario: str  #: preset name or scenario file
    backend: str
    constraints: ConstraintMode
    seed: int
    slots: int
    horizon: int | None = None  #: None: the backend's own (its table's, else [model] L)

    @property
    def lane(self) -> Lane:
        return Lane(self.backend, self.horizon)

    @property
    def id(self) -> str:
        return f"{scenario_label(self.scenario)}__{self.lane.label}__{self.constraints.value}__seed{self.seed}__k{self.slots}"


def scenario_label(scenario: str) -> str:
    """The name a scenario's cells are filed under: a preset's name, a file's stem."""
    return Path(scenario).stem if scenario.endswith(".toml") else scenario


@dataclass(frozen=True)
class SweepSpec:
    scenarios: tuple[str, ...]
    backends: tuple[str, ...]
    constraints: tuple[ConstraintMode, ...]
    seeds: tuple[int, ...]
    slots: int | None = None  #: None: each scenario's own
    #: every backend named without its own ``@L=N`` is flown at each of these (empty: at its own)
    horizons: tuple[int, ...] = ()
    #: ``--set KEY=VALUE`` applied to every scenario before it is built (they enter each cell's identity)
    overrides: tuple[Override, ...] = ()

    def base(self, scenario: str) -> Scenario:
        """The scenario ``scenario`` as the sweep loads it: with its overrides."""
        return load_scenario(scenario, self.overrides)

    def lanes(self) -> list[Lane]:
        """The backends at their horizons, in the order given (``backends`` may hold lane
        labels ``nmpc@L=10``)."""
        out: list[Lane] = []
        for label in self.backends:
            lane = Lane.parse(label, "--backends")
            given = (lane,) if lane.horizon is not None or not self.horizons else tuple(Lane(lane.backend, h) for h in self.horizons)
            out += [g for g in given if g not in out]
        return out

    def __post_init__(self) -> None:
        seen: dict[str, str] = {}
        for scen in self.scenarios:
            label = scenario_label(scen)
            if label in seen:
                raise InputError(
                    "--scenarios",
                    f"{seen[label]!r} and {scen!r} would share the run directories {label}__*; rename one of the files",
                )
            seen[label] = scen

    def cells(self) -> list[Cell]:
        out = []
        lanes = self.lanes()
        for scen in self.scenarios:
            base = self.base(scen)
            slots = self.slots or base.run.slots
            flown: dict[tuple[str, int], str] = {}
            for lane in lanes:
                horizon = base.with_backend(lane.backend).with_horizon(lane.horizon, "--backends").horizon
                twin = flown.setdefault((lane.backend, horizon), lane.label)
                if twin != lane.label:
                    raise InputError("--backends", f"{twin} and {lane.label} both fly {lane.backend} at horizon {horizon} in {scen}; name it once")
                enforces = capabilities_of(lane.backend).enforces_constraints
                for mode in self.constraints:
                    if not enforces and mode is ConstraintMode.NOMINAL and ConstraintMode.ROBUST in self.constraints:
                        continue  # a baseline that ignores the constraints: one mode is enough
                    for seed in self.seeds:
                        out.append(Cell(scen, lane.backend, mode, seed, slots, lane.horizon))
        return out


def cell_dir(root: Path, cell: Cell) -> Path:
    return root / "runs" / cell.id


def flown_scenario(cell: Cell, base: Scenario | None = None) -> Scenario:
    """The scenario exactly as the cell flies it: ``base`` (default: its scenario
    loaded afresh) with the cell's backend at its horizon, constraints, seed and slots."""
    base = base if base is not None else load_scenario(cell.scenario)
    flown = base.with_backend(cell.backend, cell.constraints).with_horizon(cell.horizon, "--backends")
    return flown.with_run(seed=cell.seed, slots=cell.slots)


def check_flyable(cell: Cell, scenario: Scenario) -> None:
    """Raise :class:`InputError` (one line naming the cell's lane) when the cell's
    backend at its horizon is beyond its memory limit, or its solver cannot hold what its
    plans keep (:func:`covert_nmpc.feasibility.solver_refusal`; ``scenario``: as flown)."""
    s = scenario
    size = ProblemSize.of(s.planning_params, s.n_uavs, s.n_nodes, s.planner.first_step_safe)
    try:
        get_backend(cell.backend).check_size(size, s.planner.options)
        refused = solver_refusal(s)
        if refused is not None:
            raise InputError(*refused)
    except InputError as err:
        raise InputError(err.field, f"{cell.lane.label} in {scenario_label(cell.scenario)}: {err.message}") from None


def cell_identity(scenario: Scenario) -> dict[str, str]:
    """What decides a cell's result: the code and the scenario as flown."""
    return {"code": code_fingerprint(), "scenario": scenario_fingerprint(scenario)}


#: Written beside a finished cell's run: the identity (:func:`cell_identity`) that produced it.
PROVENANCE_FILE = "provenance.json"
#: Written in the compare directory: the cells of the last sweep and their identities.
SWEEP_FILE = "sweep.json"
SWEEP_FORMAT = "covert-sweep/1"


def _read_json(path: Path) -> object:
    """The JSON in ``path``; None if it is missing or broken."""
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _read_metrics(path: Path) -> RunMetrics | None:
    """The metrics in ``path``; None if it is missing, damaged or not a run's metrics."""
    try:
        return RunMetrics.load(path)
    except InputError:
        return None


def _log_readable(directory: Path) -> bool:
    """The cell's ``log.npz`` reads whole (a truncated or damaged log does not)."""
    from covert_nmpc.sim.log import SimLog

    try:
        SimLog.load(directory / "log.npz")
    except InputError:
        return False
    return True


def cell_done(root: Path, cell: Cell, identity: dict[str, str]) -> RunMetrics | None:
    """The metrics of a finished cell, or None if it must (re)run: missing, partial,
    damaged (its metrics.json or log.npz does not read whole), or of another identity
    (its :data:`PROVENANCE_FILE` does not name ``identity``: other code, or an edited
    scenario file)."""
    directory = cell_dir(root, cell)
    if _read_json(directory / PROVENANCE_FILE) != identity:
        return None
    metrics = _read_metrics(directory / "metrics.json")
    if metrics is None or not metrics.complete or not _log_readable(directory):
        return None
    return metrics


def stop_marker(root: Path, sweep_pid: int) -> Path:
    """The file whose presence tells the workers of the sweep run by process
    ``sweep_pid`` that it was interrupted: a cell queued to a worker then starts no flight."""
    return Path(root) / f".compare-interrupted-{sweep_pid}"


def run_cell(cell: Cell, scenario: Scenario, root: str, stop: str | None = None) -> RunMetrics:
    """Run one cell flying ``scenario`` (:func:`flown_scenario`; in a worker process)
    and return its metrics. A directory of another identity is replaced. ``stop``: a
    :func:`stop_marker`; when it exists the sweep was interrupted and the cell raises
    KeyboardInterrupt at once instead of flying."""
    from covert_nmpc.runs import run_scenario

    if stop is not None and Path(stop).exists():
        raise KeyboardInterrupt(f"cell {cell.id} not flown: the sweep was interrupted")
    root_path = Path(root)
    identity = cell_identity(scenario)
    done = cell_done(root_path, cell, identity)
    if done is not None:
        return done
    outcome = run_scenario(scenario, cell_dir(root_path, cell), force=True)
    if outcome.error is not None:
        raise RuntimeError(f"cell {cell.id} failed: {outcome.log.meta.get('error')}")
    atomic_write_text(cell_dir(root_path, cell) / PROVENANCE_FILE, json.dumps(identity))
    return outcome.metrics


def run_sweep(
    spec: SweepSpec,
    root: Path,
    *,
    workers: int = 1,
    dask_scheduler: str | None = None,
    on_done: Callable[[Cell, RunMetrics], None] | None = None,
) -> dict[str, RunMetrics]:
    """Run every cell not already done with its current identity; returns metrics by
    cell id. The cells and their identities are first written to :data:`SWEEP_FILE`,
    which decides what the report shows (:func:`reported_cells`)."""
    root = Path(root)
    cells = spec.cells()
    bases = {name: spec.base(name) for name in spec.scenarios}
    flown = {cell.id: flown_scenario(cell, bases[cell.scenario]) for cell in cells}
    for cell in cells:  # a cell beyond its backend's memory limit is refused before any work
        check_flyable(cell, flown[cell.id])
    (root / "runs").mkdir(parents=True, exist_ok=True)
    identities = {cell.id: cell_identity(flown[cell.id]) for cell in cells}
    atomic_write_text(root / SWEEP_FILE, json.dumps({"format": SWEEP_FORMAT, "cells": identities}, indent=1))
    results: dict[str, RunMetrics] = {}
    todo = []
    for cell in cells:
        done = cell_done(root, cell, identities[cell.id])
        if done is None:
            todo.append(cell)
        else:
            results[cell.id] = done
            if on_done:
                on_done(cell, done)
    if dask_scheduler:
        _run_dask(todo, flown, root, dask_scheduler, results, on_done)
    elif workers <= 1:
        for cell in todo:
            results[cell.id] = run_cell(cell, flown[cell.id], str(root))
            if on_done:
                on_done(cell, results[cell.id])
    else:
        _run_pool(todo, flown, root, workers, results, on_done)
    return {c.id: results[c.id] for c in cells}


def _run_pool(todo: list[Cell], flown: dict[str, Scenario], root: Path, workers: int, results: dict, on_done) -> None:
    """The cells on a local process pool. On Ctrl-C (which a terminal sends to the
    workers too: each stops its flight within a second and keeps its partial log) the
    cells not begun are cancelled, and those already handed to a worker start no flight
    (:func:`stop_marker`), so the sweep stops as soon as the flights in progress have
    saved their logs, instead of flying every queued cell first."""
    stop = stop_marker(root, os.getpid())
    pool = ProcessPoolExecutor(max_workers=workers)
    try:
        futures = {pool.submit(run_cell, cell, flown[cell.id], str(root), str(stop)): cell for cell in todo}
        for fut in as_completed(futures):
            cell = futures[fut]
            results[cell.id] = fut.result()
            if on_done:
                on_done(cell, results[cell.id])
    except BaseException:
        stop.touch()
        try:
            pool.shutdown(wait=True, cancel_futures=True)
        finally:
            stop.unlink(missing_ok=True)
        raise
    pool.shutdown(wait=True)


def reported_cells(root: Path) -> list[tuple[Path, RunMetrics]]:
    """(run directory, metrics) of the cells a report shows, in cell-id order: those of
    the last sweep (:data:`SWEEP_FILE`) whose provenance names the identity the sweep
    gave them, so run directories of other settings or stale ones are left out. A
    compare directory without that file (an older version's) shows every run."""
    root = Path(root)
    sweep = _read_json(root / SWEEP_FILE)
    out = []
    if isinstance(sweep, dict) and sweep.get("format") == SWEEP_FORMAT:
        for cell_id, identity in sorted(sweep["cells"].items()):
            directory = root / "runs" / cell_id
            if _read_json(directory / PROVENANCE_FILE) == identity and (directory / "metrics.json").exists():
                out.append((directory, RunMetrics.load(directory / "metrics.json")))  # damaged: InputError naming it
        return out
    for path in sorted((root / "runs").glob("*/metrics.json")):
        metrics = _read_metrics(path)
        if metrics is not None:
            out.append((path.parent, metrics))
    return out


def _run_dask(todo: Iterable[Cell], flown: dict[str, Scenario], root: Path, address: str, results: dict, on_done) -> None:
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:
        raise InputError("--dask-scheduler", "needs the dask extra: pip install 'covert-nmpc[dask]'") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as err:
        raise InputError("--dask-scheduler", f"cannot connect to {address}: {err}") from None
    with client:
        futures = {client.submit(run_cell, cell, flown[cell.id], str(root), pure=False): cell for cell in todo}
        for fut in dask_completed(list(futures)):
            cell = futures[fut]
            results[cell.id] = fut.result()
            if on_done:
                on_done(cell, results[cell.id])
