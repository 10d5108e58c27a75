"""Scaling study: plan time against N (UAVs) and M (nodes) per backend (the paper's Fig. 8).

For each backend and each (N, M) of a grid, one planner (UAV 0, the backend's default
options) plans once on a warm-up instance (not timed: one-off set-up such as building
an NLP) and then ``repeats`` times on generated instances
(:func:`comparisons.experiments.instances.random_instance`, the same instances for every backend),
with ``reset()`` before each timed plan so no warm start carries over between unrelated
instances. The median wall-clock time of ``plan()`` is reported beside the operation
count of section IV-A,

    O(N + M L) + O(M (n_v (2 n_mu + 1)(2 n_phi + 1))^(L N)),

taken with unit constants (:func:`operation_count`).

Each backend runs in its own worker process. A plan that takes longer than
``plan_timeout_s`` is abandoned (the worker is killed, the cell is ``timeout``; a worker
that dies is ``crashed``); a cell whose median exceeds ``slow_limit_s``, or that timed
out or crashed, stops every cell with at least as many UAVs and nodes (``skipped``). A cell where every plan failed (``tree-brute``
refuses large enumerations) is ``refused``: no time is reported for it.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from covert_nmpc.io_utils import atomic_write_text
from covert_nmpc.provenance import scaling_code_fingerprint
from covert_nmpc.model import ControlGrid, ModelParams

SCALING_FORMAT = "covert-scaling/1"
MEASURED, REFUSED, TIMEOUT, CRASHED, SKIPPED = "measured", "refused", "timeout", "crashed", "skipped"


@dataclass(frozen=True)
class ScalingSpec:
    """The grid and budgets of a scaling study (times in seconds)."""

    backends: tuple[str, ...]
    n_uavs: tuple[int, ...] = (1, 2, 3, 4)
    n_nodes: tuple[int, ...] = (1, 2, 3, 4, 5)
    repeats: int = 5  #: timed plans per cell (the median is reported)
    seed: int = 0  #: instances of cell (N, M) come from default_rng([seed, N, M])
    robust: bool = True  #: instances carry error margins (the robust problem)
    slow_limit_s: float = 5.0  #: a larger median stops the bigger cells
    plan_timeout_s: float = 60.0  #: a single plan abandoned after this
    setup_timeout_s: float = 180.0  #: the warm-up plan (with one-off set-up) abandoned after this
    team_nodes: int = 2  #: M of the search for the largest team planned within tau
    team_max_uavs: int = 12  #: that search goes up to this N

    def __post_init__(self) -> None:
        if not self.backends:
            raise ValueError("a scaling study needs at least one backend")
        if min(self.n_uavs) < 1 or min(self.n_nodes) < 1 or self.repeats < 1:
            raise ValueError("N, M and repeats must be >= 1")
        if self.team_nodes not in self.n_nodes:
            raise ValueError(f"team_nodes = {self.team_nodes} must be one of n_nodes {self.n_nodes}")

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def quick_spec(backends: tuple[str, ...]) -> ScalingSpec:
    """The reduced study of ``compare --quick``: N, M in 1..3, 3 repeats, the team
    search at M = 2 up to N = 6."""
    return ScalingSpec(
        backends, (1, 2, 3), (1, 2, 3), repeats=3, slow_limit_s=2.0, plan_timeout_s=10.0, setup_timeout_s=60.0, team_max_uavs=6
    )


def full_spec(backends: tuple[str, ...]) -> ScalingSpec:
    """The study of the full comparison: N in 1..4, M in 1..5, 5 repeats, the team
    search at M = 2 up to N = 12."""
    return ScalingSpec(backends)


def operation_count(params: ModelParams, n_uavs: int, n_nodes: int) -> int:
    """Section IV-A with unit constants: (N + M L) + M K^(L N), K = n_v (2 n_mu + 1)(2 n_phi + 1)."""
    K = ControlGrid(params).size
    return (n_uavs + n_nodes * params.L) + n_nodes * K ** (params.L * n_uavs)


@dataclass
class CellResult:
    """One (backend, N, M) cell of the study."""

    backend: str
    n_uavs: int
    n_nodes: int
    state: str = MEASURED
    times_s: list[float] = field(default_factory=list)  #: timed plans
    statuses: list[str] = field(default_factory=list)
    setup_s: float | None = None  #: the warm-up plan, with one-off set-up
    note: str = ""

    def _finite(self) -> np.ndarray:
        """The timed plans of a measured cell (failed plans too: they took that time)."""
        return np.array(self.times_s if self.state == MEASURED else [], dtype=float)

    @property
    def median_s(self) -> float:
        t = self._finite()
        return float(np.median(t)) if t.size else float("nan")

    def quantile_s(self, q: float) -> float:
        t = self._finite()
        return float(np.quantile(t, q)) if t.size else float("nan")


@dataclass
class ScalingResult:
    spec: ScalingSpec
    params: ModelParams
    cells: list[CellResult]
    meta: dict = field(default_factory=dict)

    def cell(self, backend: str, n_uavs: int, n_nodes: int) -> CellResult | None:
        for c in self.cells:
            if (c.backend, c.n_uavs, c.n_nodes) == (backend, n_uavs, n_nodes):
                return c
        return None

    def largest_team(self, backend: str, n_nodes: int, limit_s: float) -> int | None:
        """Largest N measured such that every N' <= N (from the smallest of the grid, no
        gap) plans within ``limit_s`` (median) at ``n_nodes`` nodes; None if even the
        smallest does not."""
        best = None
        measured = {c.n_uavs: c for c in self.cells if c.backend == backend and c.n_nodes == n_nodes}
        n = min(self.spec.n_uavs)
        while n in measured:
            c = measured[n]
            if c.state != MEASURED or not c.median_s <= limit_s:
                break
            best = n
            n += 1
        return best

    def searched_up_to(self, backend: str, n_nodes: int) -> int:
        """The largest N with a cell at ``n_nodes`` nodes (any state)."""
        return max(c.n_uavs for c in self.cells if c.backend == backend and c.n_nodes == n_nodes)

    def to_dict(self) -> dict:
        return {
            "format": SCALING_FORMAT,
            "spec": self.spec.to_dict(),
            "params": self.params.to_dict(),
            "cells": [asdict(c) for c in self.cells],
            "meta": self.meta,
        }

    def save(self, path: Path) -> None:
        atomic_write_text(Path(path), json.dumps(self.to_dict(), indent=1))

    @classmethod
    def from_dict(cls, data: dict) -> "ScalingResult":
        if data.get("format") != SCALING_FORMAT:
            raise ValueError(f"not a {SCALING_FORMAT} file")
        s = data["spec"]
        spec = ScalingSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in s.items()})
        return cls(spec, ModelParams(**data["params"]), [CellResult(**c) for c in data["cells"]], data.get("meta", {}))

    @classmethod
    def load(cls, path: Path) -> "ScalingResult":
        return cls.from_dict(json.loads(Path(path).read_text()))


# -- the worker process -------------------------------------------------------------


def _worker_main(backend: str, spec: ScalingSpec, params: ModelParams, conn) -> None:
    """Plan the cells the parent sends, reporting after every plan."""
    from comparisons.experiments.instances import random_instance
    from covert_nmpc.planners import PlannerContext, make_planner

    while True:
        msg = conn.recv()
        if msg is None:
            return
        n, m = msg
        planner = make_planner(backend, PlannerContext(uav=0, seed=spec.seed))
        rng = np.random.default_rng([spec.seed, n, m])
        for r in range(spec.repeats + 1):  # r = 0: the warm-up
            instance = random_instance(rng, n, m, params, spec.robust)
            planner.reset()
            started = time.perf_counter()
            try:
                result = planner.plan(instance)
                status, message = result.status.value, result.message
            except Exception as err:  # the backend boundary, as in flight
                status, message = "failed", f"backend raised {type(err).__name__}: {err}"
            conn.send((time.perf_counter() - started, status, message[:300]))


#: What :meth:`_Worker.receive` returns when the worker process has gone.
EOF = object()


class _Worker:
    def __init__(self, backend: str, spec: ScalingSpec, params: ModelParams) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(backend, spec, params, child), daemon=True)
        self.process.start()
        child.close()

    def receive(self, timeout: float):
        """The next report; None after ``timeout`` seconds; EOF if the worker died."""
        if self.conn.poll(timeout):
            try:
                return self.conn.recv()
            except EOFError:
                self.process.join(5.0)
                return EOF
        return None

    def close(self, kill: bool = False) -> None:
        if not kill:
            try:
                self.conn.send(None)
            except (BrokenPipeError, OSError):
                kill = True
            self.process.join(5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


def _measure(worker: _Worker, cell: CellResult, spec: ScalingSpec) -> bool:
    """Fill ``cell`` from the worker's reports; False if the worker had to be abandoned."""
    worker.conn.send((cell.n_uavs, cell.n_nodes))
    for r in range(spec.repeats + 1):
        timeout = spec.setup_timeout_s if r == 0 else spec.plan_timeout_s
        report = worker.receive(timeout)
        if report is None or report is EOF:
            what = "warm-up" if r == 0 else f"plan {r}"
            if report is None:
                cell.state, cell.note = TIMEOUT, f"{what} took more than {timeout:g} s (abandoned)"
            else:
                cell.state, cell.note = CRASHED, f"the worker process died during the {what} (exit code {worker.process.exitcode})"
            return False
        elapsed, status, message = report
        if r == 0:
            cell.setup_s = elapsed
        else:
            cell.times_s.append(elapsed)
            cell.statuses.append(status)
            if status == "failed" and not cell.note:
                cell.note = message
    failed = sum(s == "failed" for s in cell.statuses)
    if failed == len(cell.statuses):
        cell.state = REFUSED
    elif failed:
        cell.note = f"{failed} of {len(cell.statuses)} plans failed: {cell.note}"
    return True


def _blocked(done: list[CellResult], n: int, m: int, spec: ScalingSpec) -> CellResult | None:
    for c in done:
        if c.n_uavs <= n and c.n_nodes <= m and (c.n_uavs, c.n_nodes) != (n, m):
            if c.state in (TIMEOUT, CRASHED) or (c.state == MEASURED and c.median_s > spec.slow_limit_s):
                return c
    return None


def _team_sizes(spec: ScalingSpec) -> range:
    return range(max(spec.n_uavs) + 1, spec.team_max_uavs + 1)


def total_cells(spec: ScalingSpec) -> int:
    """Cells of the grid plus the most the team search can add: what the progress
    reports of :func:`run_scaling` and :func:`ensure_scaling` add up to."""
    return len(spec.backends) * (len(spec.n_uavs) * len(spec.n_nodes) + len(_team_sizes(spec)))


def run_scaling(
    spec: ScalingSpec,
    params: ModelParams | None = None,
    on_progress: Callable[[int], None] | None = None,
) -> ScalingResult:
    """Run the study (serially: one worker process at a time, so plans do not compete).

    Per backend: the grid n_uavs x n_nodes, then the team search at M = team_nodes with
    N = max(n_uavs) + 1, ... while the previous N planned within tau (median), up to
    team_max_uavs. ``on_progress(k)``: k more of the :func:`total_cells` are done (1 per
    cell planned, refused, timed out or skipped; the sizes a team search did not need
    when it stops), so the reports add up to ``total_cells(spec)``.
    """
    params = params or ModelParams()
    started = time.perf_counter()
    cells: list[CellResult] = []

    def progress(k: int) -> None:
        if on_progress is not None and k:
            on_progress(k)

    for backend in spec.backends:
        done: list[CellResult] = []
        worker: _Worker | None = None

        def measure(n: int, m: int) -> CellResult:
            nonlocal worker
            cell = CellResult(backend, n, m)
            blocker = _blocked(done, n, m, spec)
            if blocker is not None:
                cell.state = SKIPPED
                why = blocker.state if blocker.state != MEASURED else f"slower than {spec.slow_limit_s:g} s"
                cell.note = f"not run: N = {blocker.n_uavs}, M = {blocker.n_nodes} was {why}"
            else:
                worker = worker or _Worker(backend, spec, params)
                if not _measure(worker, cell, spec):
                    worker.close(kill=True)
                    worker = None
            done.append(cell)
            cells.append(cell)
            progress(1)
            return cell

        try:
            for n in sorted(spec.n_uavs):
                for m in sorted(spec.n_nodes):
                    measure(n, m)
            last = next(c for c in done if c.n_uavs == max(spec.n_uavs) and c.n_nodes == spec.team_nodes)
            searched = 0
            for n in _team_sizes(spec):
                if last.state != MEASURED or not last.median_s <= params.tau:
                    break
                last = measure(n, spec.team_nodes)
                searched += 1
            progress(len(_team_sizes(spec)) - searched)  # the sizes the search did not need
        finally:
            if worker is not None:
                worker.close()
    meta = {"wall_time_s": time.perf_counter() - started, "load_average": _load_average(), "cpu_count": os.cpu_count()}
    return ScalingResult(spec, params, cells, meta)


def _load_average() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def ensure_scaling(
    out_dir: Path,
    spec: ScalingSpec,
    params: ModelParams | None = None,
    on_progress: Callable[[int], None] | None = None,
) -> tuple[ScalingResult, bool]:
    """The study saved in ``out_dir/scaling.json`` if it has this spec and parameters
    and was made by this code (:func:`~covert_nmpc.provenance.scaling_code_fingerprint`:
    the run and plan code, the instance generator and this module), else a new one
    (run and saved). Returns (result, whether it was run now). ``on_progress`` as in
    :func:`run_scaling` (a reused study reports all its cells at once)."""
    params = params or ModelParams()
    path = Path(out_dir) / "scaling.json"
    if path.exists():
        try:
            saved = ScalingResult.load(path)
        except (OSError, ValueError, KeyError, TypeError):
            saved = None
        if saved is not None and saved.spec == spec and saved.params == params and saved.meta.get("code") == scaling_code_fingerprint():
            if on_progress is not None:
                on_progress(total_cells(spec))
            return saved, False
    result = run_scaling(spec, params, on_progress)
    result.meta["code"] = scaling_code_fingerprint()
    result.save(path)
    return result, True
