"""Shadow mode: every backend on the very same planning instances of one closed-loop run.

One backend flies (its first commands are applied, as in ``covert-nmpc run``). At every
slot, after the flying plans, each UAV i also hands its own planning instance to every
shadow backend, through one planner object per (UAV, backend) built with
:func:`~covert_nmpc.planners.make_planner`, so a backend's warm start follows its own
previous plans as it would in flight. Each plan, the flying one included, is re-scored
by the shared model (:func:`~covert_nmpc.model.score_plan`): exact J (13), feasibility
and the worst margin of every constraint (17)-(20), and compared with the flying plan:
whether UAV i's first command agrees.

A shadow directory holds ``run/`` (the ordinary run directory of the flight),
``shadow.npz`` (the arrays of :class:`ShadowData`), ``shadow.csv`` (tidy, one row per
slot, UAV and lane), ``shadow.md``/``shadow.html`` (a table per UAV) and ``figures/``.
It is assembled under a temporary name and renamed into place at the end.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from covert_nmpc.config.scenario import Scenario
from covert_nmpc.errors import InputError
from covert_nmpc.io_utils import StagedDirectory, load_npz, save_npz
from covert_nmpc.model import Constraint, PlanningInstance, score_plan
from covert_nmpc.model.agreement import COMMAND_AGREEMENT_TOL, command_distance
from covert_nmpc.planners import PlannerContext, PlanResult, PlanStatus, finish_plan, make_planner
from covert_nmpc.planners.base import SearchOutcome
from covert_nmpc.planners.registry import backend_names
from covert_nmpc.sim.simulator import SlotRecord

SHADOW_FORMAT = "covert-shadow/1"
#: Constraints in the order of the last axis of ``ShadowData.worst``.
CONSTRAINTS = tuple(Constraint)


@dataclass
class ShadowData:
    """Arrays of a shadow run: K slots, N UAVs, B lanes (lane 0 is the flying backend).

    ``worst[k, i, b, c]`` is the smallest margin of constraint ``CONSTRAINTS[c]`` of lane
    b's plan on UAV i's instance at slot k (m, dB, rad; +inf when the constraint has no
    entries, NaN for an unbounded flight path).
    """

    meta: dict
    objective: np.ndarray  #: (K, N, B) exact J of the plan
    feasible: np.ndarray  #: (K, N, B) passes the shared checker
    status: np.ndarray  #: (K, N, B) PlanStatus codes
    fallback: np.ndarray  #: (K, N, B) the plan is the fallback rule's
    total_violation: np.ndarray  #: (K, N, B) weighted violation (0 if feasible)
    worst: np.ndarray  #: (K, N, B, C) worst margins
    solve_time: np.ndarray  #: (K, N, B) wall-clock seconds of the plan() call
    first_command: np.ndarray  #: (K, N, B, 3) UAV i's first command [v, mu, phi]
    command_distance: np.ndarray  #: (K, N, B) max |difference| to the flying command, in fractions of the bounds
    agrees: np.ndarray  #: (K, N, B) command_distance <= COMMAND_AGREEMENT_TOL

    @classmethod
    def empty(cls, meta: dict, slots: int, n: int, lanes: int) -> "ShadowData":
        shape = (slots, n, lanes)
        return cls(
            meta=meta,
            objective=np.full(shape, np.nan),
            feasible=np.zeros(shape, bool),
            status=np.full(shape, -1, np.int8),
            fallback=np.zeros(shape, bool),
            total_violation=np.full(shape, np.nan),
            worst=np.full(shape + (len(CONSTRAINTS),), np.nan),
            solve_time=np.full(shape, np.nan),
            first_command=np.full(shape + (3,), np.nan),
            command_distance=np.full(shape, np.nan),
            agrees=np.zeros(shape, bool),
        )

    @property
    def lanes(self) -> list[str]:
        """Labels of the lanes: ``<backend> (flying)`` first, then the shadows."""
        return list(self.meta["lanes"])

    @property
    def slots_done(self) -> int:
        return int(self.meta["slots_done"])

    def truncated(self, slots: int) -> "ShadowData":
        arrays = {f.name: getattr(self, f.name)[:slots] for f in fields(self) if f.name != "meta"}
        return ShadowData(meta=dict(self.meta, slots_done=slots), **arrays)

    def save(self, path: Path) -> None:
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "meta"}
        save_npz(Path(path), SHADOW_FORMAT, self.meta, arrays)

    @classmethod
    def load(cls, path: Path) -> "ShadowData":
        meta, arrays = load_npz(Path(path), SHADOW_FORMAT, [f.name for f in fields(cls) if f.name != "meta"])
        return cls(meta=meta, **arrays)


def lane_labels(fly: str, shadows: Sequence[str]) -> list[str]:
    return [f"{fly} (flying)"] + list(shadows)


class ShadowRecorder:
    """The ``on_slot`` callback of the flight: plans every shadow lane and records all."""

    def __init__(self, scenario: Scenario, shadows: Sequence[str]) -> None:
        self.scenario = scenario
        self.shadows = tuple(shadows)
        s = scenario
        weights = s.planner.fallback
        self.planners = [
            [
                make_planner(b, PlannerContext(uav=i, seed=s.run.seed, fallback_weights=weights), s.with_backend(b).planner.options)
                for b in self.shadows
            ]
            for i in range(s.n_uavs)
        ]
        p = s.model
        meta = {
            "scenario": s.run.name,
            "fly": s.planner.backend,
            "shadows": list(self.shadows),
            "lanes": lane_labels(s.planner.backend, self.shadows),
            "constraints": s.planner.constraints.value,
            "seed": s.run.seed,
            "tau": p.tau,
            "uav_names": [u.name or f"UAV{h + 1}" for h, u in enumerate(s.uavs)],
            "status_names": [st.value for st in PlanStatus],
            "constraint_names": [c.value for c in CONSTRAINTS],
            "constraint_units": [c.unit for c in CONSTRAINTS],
            "agree_tol": COMMAND_AGREEMENT_TOL,
            "slots_done": 0,
        }
        self.data = ShadowData.empty(meta, s.run.slots, s.n_uavs, 1 + len(self.shadows))

    def _plan(self, i: int, b: int, instance: PlanningInstance) -> tuple[PlanResult, float]:
        """Shadow lane ``b`` of UAV ``i``, with the simulator's rule at the backend
        boundary: an exception becomes status ``failed`` with the shared fallback."""
        started = time.perf_counter()
        try:
            result = self.planners[i][b].plan(instance)
        except Exception as err:
            result = finish_plan(instance, SearchOutcome.failed(f"backend raised {type(err).__name__}: {err}"), started, self.scenario.planner.fallback)
        return result, time.perf_counter() - started

    def _store(self, k: int, i: int, b: int, instance: PlanningInstance, result: PlanResult, elapsed: float) -> None:
        d = self.data
        score = score_plan(instance, result.controls)
        worst = score.margins.worst()
        d.objective[k, i, b] = score.objective
        d.feasible[k, i, b] = score.feasible
        d.status[k, i, b] = result.status.code
        d.fallback[k, i, b] = result.fallback
        d.total_violation[k, i, b] = result.total_violation
        d.worst[k, i, b] = [float(worst[c]) if c in worst else np.nan for c in CONSTRAINTS]
        d.solve_time[k, i, b] = elapsed
        d.first_command[k, i, b] = result.controls[i, 0]
        distance = float(command_distance(result.controls[i, 0], d.first_command[k, i, 0], self.scenario.model))
        d.command_distance[k, i, b] = distance
        d.agrees[k, i, b] = distance <= COMMAND_AGREEMENT_TOL

    def __call__(self, record: SlotRecord) -> None:
        k = record.slot
        for i, (instance, flown) in enumerate(zip(record.instances, record.results)):
            self._store(k, i, 0, instance, flown, flown.solve_time_s)
            for b in range(len(self.shadows)):
                result, elapsed = self._plan(i, b, instance)
                self._store(k, i, b + 1, instance, result, elapsed)
        self.data.meta["slots_done"] = k + 1


@dataclass(frozen=True)
class ShadowOutcome:
    out_dir: Path
    data: ShadowData
    metrics: dict
    error: str | None
    interrupted: bool = False  #: the flight was stopped by Ctrl-C


def check_backends(fly: str, shadows: Sequence[str]) -> None:
    known = backend_names()
    for field, names in (("--fly", [fly]), ("--shadow", list(shadows))):
        for name in names:
            if name not in known:
                raise InputError(field, f"unknown backend {name!r} (known: {', '.join(known)})")
    if not shadows:
        raise InputError("--shadow", "needs at least one backend")
    if len(set(shadows)) != len(shadows):
        raise InputError("--shadow", f"names a backend twice: {', '.join(shadows)}")


def run_shadow(
    scenario: Scenario,
    fly: str,
    shadows: Sequence[str],
    out_dir: Path,
    *,
    force: bool = False,
    plots: bool = True,
    on_slot: Callable[[SlotRecord], None] | None = None,
) -> ShadowOutcome:
    """Fly ``scenario`` with ``fly`` and shadow it with ``shadows``; write ``out_dir``
    (``plots``: the PNG figures of the run and of the shadow lanes)."""
    from comparisons.shadow_report import write_shadow_outputs
    from covert_nmpc.runs import prepare_out_dir, run_scenario

    check_backends(fly, shadows)
    out_dir = Path(out_dir)
    prepare_out_dir(out_dir, force)
    scenario = scenario.with_backend(fly)
    recorder = ShadowRecorder(scenario, shadows)

    def callback(record: SlotRecord) -> None:
        recorder(record)
        if on_slot is not None:
            on_slot(record)

    with StagedDirectory(out_dir) as stage:
        tmp = stage.path
        outcome = run_scenario(scenario, tmp / "run", force=True, plots=plots, on_slot=callback)
        stage.keep()  # from here on, an interrupt (while saving, of the figures) keeps the run
        # a slot interrupted inside the callback is flown but not fully shadowed: drop it
        data = recorder.data.truncated(min(outcome.log.slots_done, recorder.data.slots_done))
        # the flying lane's time is the simulator's wall clock of the same call
        data.solve_time[:, :, 0] = outcome.log.solve_time[: data.slots_done]
        data.meta["partial"] = not outcome.complete
        error = outcome.log.meta.get("error") if outcome.error is not None else None
        if error:
            data.meta["error"] = error
        data.save(tmp / "shadow.npz")
        write_shadow_outputs(data, tmp, figures=plots and not outcome.interrupted)
    return ShadowOutcome(out_dir, data, outcome.metrics, error, outcome.interrupted)
