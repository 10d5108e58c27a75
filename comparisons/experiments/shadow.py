"""Shadow mode: every backend on the very same planning instances of one closed-loop run.

One backend flies (its first commands are applied, as in ``covert-nmpc run``). At every
slot, after the flying plans, each UAV i also hands its own planning instance to every
shadow backend, through one planner object per (UAV, backend) built with
:func:`~covert_nmpc.planners.make_planner`, so a backend's warm start follows its own
previous plans as it would in flight. Each plan, the flying one included, is re-scored
by the shared model (:func:`~covert_nmpc.model.score_plan`): exact J (13), feasibility
and the worst margin of every constraint (17)-(20), and compared with the flying plan:
whether UAV i's first command agrees.

A shadow lane is a backend at its own horizon (its ``[planner.<backend>] horizon``, else
``[model] L``), or at one given as ``nmpc@L=10``
(:class:`~covert_nmpc.planners.horizon.Lane`): the UAVs then predict the nodes as far
as the longest lane plans, and each lane plans the first slots of that prediction
(:meth:`~covert_nmpc.model.PlanningInstance.cut`), the flying lane its own horizon. Its
J is over its own horizon: the agreement of the first commands compares lanes of other
horizons, J does not.

A shadow directory holds ``run/`` (the ordinary run directory of the flight),
``shadow.npz`` (the arrays of :class:`~comparisons.experiments.shadow_data.ShadowData`),
and what the caller's writers draw from them: ``shadow.csv`` (tidy, one row per slot, UAV
and lane), ``shadow.md``/``shadow.html`` (a table per UAV) and ``figures/`` (the CLI
passes :func:`comparisons.reporting.shadow_report.write_shadow_outputs` and the run
figures; the experiment itself draws nothing). It is assembled under a temporary name
and renamed into place at the end.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from comparisons.experiments.shadow_data import CONSTRAINTS, ShadowData, lane_labels
from covert_nmpc.config.scenario import Scenario
from covert_nmpc.errors import InputError
from covert_nmpc.io_utils import StagedDirectory
from covert_nmpc.model import PlanningInstance, score_plan
from covert_nmpc.model.agreement import COMMAND_AGREEMENT_TOL, command_distance
from covert_nmpc.planners import PlannerContext, PlanResult, PlanStatus, finish_plan, make_planner
from covert_nmpc.planners.base import SearchOutcome
from covert_nmpc.planners.budget import ProblemSize
from covert_nmpc.planners.horizon import Lane, horizon_of, planning_params
from covert_nmpc.planners.registry import backend_names, get_backend
from covert_nmpc.runs import FigureWriter, prepare_out_dir, run_scenario
from covert_nmpc.sim.metrics_record import RunMetrics
from covert_nmpc.sim.simulator import SlotRecord

#: Writes the tables of a shadow directory from its data, and with ``figures`` its
#: figures: :func:`comparisons.reporting.shadow_report.write_shadow_outputs`.
OutputWriter = Callable[[ShadowData, Path, bool], object]


class ShadowRecorder:
    """The ``on_slot`` callback of the flight: plans every shadow lane and records all."""

    def __init__(self, scenario: Scenario, shadows: Sequence[str], horizon: int | None = None) -> None:
        self.scenario = scenario
        self.shadows = tuple(shadows)
        s = scenario
        weights = s.planner.fallback
        options = [lane_options(s, label, horizon) for label in self.shadows]
        #: the horizon of each shadow lane
        self.horizons = [horizon_of(o, s.model) for o in options]
        self.planners = [
            [
                make_planner(Lane.parse(b, "--shadow").backend, PlannerContext(uav=i, seed=s.run.seed, fallback_weights=weights), o)
                for b, o in zip(self.shadows, options)
            ]
            for i in range(s.n_uavs)
        ]
        p = s.model
        meta = {
            "scenario": s.run.name,
            "fly": s.planner.backend,
            "shadows": list(self.shadows),
            "lanes": lane_labels(s.planner.backend, self.shadows),
            "horizons": [s.horizon] + self.horizons,
            "constraints": s.planner.constraints.value,
            "seed": s.run.seed,
            "tau": p.tau,
            "uav_names": s.uav_names,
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

    @property
    def predict_horizon(self) -> int:
        """How far the UAVs must predict for every lane (:class:`~covert_nmpc.sim.simulator.Simulation`)."""
        return max([self.scenario.horizon, *self.horizons])

    def __call__(self, record: SlotRecord) -> None:
        k = record.slot
        for i, (instance, flown, predicted) in enumerate(zip(record.instances, record.results, record.predicted)):
            self._store(k, i, 0, instance, flown, flown.solve_time_s)
            for b, horizon in enumerate(self.horizons):
                lane_instance = predicted.cut(horizon)
                result, elapsed = self._plan(i, b, lane_instance)
                self._store(k, i, b + 1, lane_instance, result, elapsed)
        self.data.meta["slots_done"] = k + 1


@dataclass(frozen=True)
class ShadowOutcome:
    out_dir: Path
    data: ShadowData
    metrics: RunMetrics
    error: str | None
    interrupted: bool = False  #: the flight was stopped by Ctrl-C


def lane_options(scenario: Scenario, label: str, horizon: int | None = None) -> object:
    """The options of shadow lane ``label`` (``nmpc`` or ``nmpc@L=10``): its table's in
    ``scenario``, at the label's horizon, else at ``horizon`` (``--horizon``) if given."""
    lane = Lane.parse(label, "--shadow")
    given = lane.horizon if lane.horizon is not None else horizon
    return scenario.with_backend(lane.backend).with_horizon(given, "--shadow" if lane.horizon is not None else "--horizon").planner.options


def check_backends(fly: str, shadows: Sequence[str]) -> None:
    known = backend_names()
    for field, names in (("--fly", [fly]), ("--shadow", [Lane.parse(b, "--shadow").backend for b in shadows])):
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
    figures: FigureWriter | None = None,
    outputs: OutputWriter | None = None,
    on_slot: Callable[[SlotRecord], None] | None = None,
    horizon: int | None = None,
) -> ShadowOutcome:
    """Fly ``scenario`` with ``fly`` and shadow it with ``shadows`` (lane labels; those
    without a horizon of their own at ``horizon`` if given); write ``out_dir``:
    ``run/`` (with ``plots/`` drawn by ``figures``, None: no figures), ``shadow.npz``,
    and what ``outputs`` writes from the data (its figures too when ``figures`` is
    given and the flight was not interrupted)."""
    check_backends(fly, shadows)
    out_dir = Path(out_dir)
    prepare_out_dir(out_dir, force)
    scenario = scenario.with_backend(fly)
    for label in shadows:  # a shadow beyond its memory limit is refused before the flight, like the flown one
        options = lane_options(scenario, label, horizon)
        size = ProblemSize.of(planning_params(scenario.model, options), scenario.n_uavs, scenario.n_nodes, scenario.planner.first_step_safe)
        get_backend(Lane.parse(label, "--shadow").backend, "--shadow").check_size(size, options)
    recorder = ShadowRecorder(scenario, shadows, horizon)

    def callback(record: SlotRecord) -> None:
        recorder(record)
        if on_slot is not None:
            on_slot(record)

    with StagedDirectory(out_dir) as stage:
        tmp = stage.path
        outcome = run_scenario(scenario, tmp / "run", force=True, figures=figures, on_slot=callback, predict_horizon=recorder.predict_horizon)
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
        if outputs is not None:
            outputs(data, tmp, figures is not None and not outcome.interrupted)
    return ShadowOutcome(out_dir, data, outcome.metrics, error, outcome.interrupted)
