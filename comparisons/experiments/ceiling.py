"""The whole-mission ceiling: the plan a clairvoyant planner would fly (docs/comparisons.md).

One NLP over every slot of the mission, all UAVs jointly, on the world's true node
trajectories, with no estimation error (every margin 0, the nominal constraints): a
:class:`~covert_nmpc.model.PlanningInstance` whose horizon L is the mission's slots, whose
node tracks and schedule are the truth from t = 0, and whose average distance (12) is
kept in every window of the scenario's W slots (``rolling`` windows with no history: the
windows ending at instants W..slots, exactly those the closed loop is judged on). The
other constraints are the registered specs of that instance (altitude band, theta
envelope when set, SNR (7) and collision (8) at every instant, no-fly zones); first-step
safety is a rule of one planning step and is not part of it. The objective is J (13)
over the mission with the scenario's weights (1/S_h unless given) and every slot weighed
alike (fading lambda = 1, as the measured disguise weighs the slots).

The NLP is the NMPC's own (:func:`covert_nmpc.nmpc.nlp.build_problem`: variables, the exact
slot map, the specs' rows, the smoothed cost), solved by IPOPT from many starts: the
closed-loop flights of some backends (their flown commands, with the scenario's seed), the
constant grid plans of :func:`~covert_nmpc.nmpc.warm_start.constant_grid_plans` and seeded
random plans of grid commands held for a few slots. Every NLP result and every start is
scored by the shared checker on the mission instance; the ceiling is the feasible plan of
largest exact J, and its disguise per UAV per node per slot is the number a closed-loop
run's ``disguise_mean_per_uav_per_node_per_slot`` is compared with
(:func:`share_of_ceiling`).

Run it with ``covert-nmpc ceiling <scenario>``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from covert_nmpc.config.scenario import Scenario
from covert_nmpc.errors import InputError
from covert_nmpc.io_utils import atomic_write_text
from covert_nmpc.model import ControlGrid, PlanningInstance
from covert_nmpc.model.disguise import disguise_terms
from covert_nmpc.model.history import AvgConstraint
from covert_nmpc.model.plan import plan_tracks, score_plan
from covert_nmpc.nmpc.constraints import constraint_bounds
from covert_nmpc.nmpc.options import AbsMode, NlpSolver, NmpcBuild, NmpcOptions, NmpcOrchestration, ProblemShape
from covert_nmpc.nmpc.parameters import instance_values
from covert_nmpc.nmpc.solver import BuiltSolver
from covert_nmpc.nmpc.warm_start import constant_grid_plans, initial_vector, into_box
from covert_nmpc.planners.horizon import Lane
from covert_nmpc.planners.registry import backend_names
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation, build_world

CEILING_FORMAT = "covert-ceiling/1"
#: the closed-loop flights used as starts (and reported as shares of the ceiling) by default
DEFAULT_FLIGHTS = ("tree-paper", "tree-exact", "nmpc")


@dataclass(frozen=True)
class CeilingOptions:
    """What the ceiling search tries.

    ``flights``: backends flown in closed loop (the scenario's seed and constraints, each
    backend at its own horizon, or at N slots written ``nmpc@L=N``) whose flown commands
    are starts; ``constant_starts``: constant grid
    plans; ``random_starts``: random grid plans whose commands change every
    ``hold_slots`` slots (generator seeded by ``seed``); ``max_iter``: IPOPT's iteration
    limit per solve; ``slots``: the mission's length (None: the scenario's).
    """

    flights: tuple[str, ...] = DEFAULT_FLIGHTS
    constant_starts: int = 8
    random_starts: int = 4
    hold_slots: int = 10
    max_iter: int = 3000
    seed: int = 0
    slots: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "flights", tuple(self.flights))
        known = backend_names()
        for text in self.flights:
            lane = Lane.parse(text, "flights")
            if lane.backend not in known:
                raise InputError("flights", f"unknown backend {lane.backend!r} (known: {', '.join(known)})")
        for name, least in (("constant_starts", 0), ("random_starts", 0), ("hold_slots", 1), ("max_iter", 1), ("seed", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise InputError(name, f"must be an integer >= {least}, got {value!r}")
        if self.slots is not None and (isinstance(self.slots, bool) or not isinstance(self.slots, int) or self.slots < 1):
            raise InputError("slots", f"must be an integer >= 1, got {self.slots!r}")
        if not self.flights and self.constant_starts + self.random_starts == 0:
            raise InputError("constant_starts", "no start at all: give a flight, a constant or a random start")


@dataclass(frozen=True)
class StartRecord:
    """One start of the search: its label, the solve from it and what the checker says of
    the NLP result (``None`` where there is none) and of the start itself."""

    label: str
    status: str
    iterations: int
    time_s: float
    feasible: bool  #: the NLP result passes the shared checker
    objective: float | None  #: exact J of the NLP result
    disguise: float | None  #: its disguise per UAV per node per slot
    start_feasible: bool
    start_objective: float
    start_disguise: float


@dataclass(frozen=True)
class FlightRecord:
    """A closed-loop flight: its metrics' disguise and truth, and its share of the ceiling."""

    backend: str  #: the lane flown: a backend, or a backend at a horizon (``nmpc@L=10``)
    horizon: int
    disguise: float | None  #: ``disguise_mean_per_uav_per_node_per_slot`` of its metrics
    feasible_on_mission: bool  #: its flown plan passes the checker on the mission instance
    objective_on_mission: float  #: its flown plan's J on the mission instance
    wall_time_s: float


@dataclass(frozen=True)
class CeilingResult:
    """The ceiling of one scenario: the best feasible plan and how it was found."""

    scenario: str
    slots: int
    window_slots: int
    instance: PlanningInstance
    controls: np.ndarray | None  #: (N, slots, 3) of the best feasible plan, None if none
    objective: float | None
    disguise: float | None  #: the ceiling: disguise per UAV per node per slot of that plan
    best_start: str | None
    starts: tuple[StartRecord, ...]
    flights: tuple[FlightRecord, ...]
    build_time_s: float
    wall_time_s: float
    options: CeilingOptions = field(default_factory=CeilingOptions)

    def share(self, disguise: float | None) -> float | None:
        """``disguise`` as a percentage of this ceiling (:func:`share_of_ceiling`)."""
        return share_of_ceiling(disguise, self.disguise)

    def to_dict(self) -> dict:
        return {
            "format": CEILING_FORMAT,
            "scenario": self.scenario,
            "slots": self.slots,
            "window_slots": self.window_slots,
            "ceiling_disguise_per_uav_per_node_per_slot": self.disguise,
            "ceiling_objective": self.objective,
            "best_start": self.best_start,
            "build_time_s": self.build_time_s,
            "wall_time_s": self.wall_time_s,
            "solve_time_s": sum(s.time_s for s in self.starts),
            "options": {**self.options.__dict__, "flights": list(self.options.flights)},
            "flights": [{**f.__dict__, "share_of_ceiling_pct": self.share(f.disguise)} for f in self.flights],
            "starts": [s.__dict__ for s in self.starts],
            "plan": None if self.controls is None else self.controls.tolist(),
        }


def share_of_ceiling(disguise: float | None, ceiling: float | None) -> float | None:
    """A closed-loop disguise (per UAV per node per slot) as a percentage of the ceiling's;
    None when either is unknown or the ceiling is not positive."""
    if disguise is None or ceiling is None or not np.isfinite(disguise) or not ceiling > 0:
        return None
    return 100.0 * float(disguise) / float(ceiling)


def mission_instance(scenario: Scenario, slots: int | None = None) -> PlanningInstance:
    """The clairvoyant planning instance of the whole mission (see the module docstring)."""
    if scenario.faults:
        raise InputError("faults", f"the ceiling flies the whole team fault-free: remove the {len(scenario.faults)} [[faults]] table(s)")
    slots = scenario.run.slots if slots is None else slots
    model = scenario.model
    world = build_world(scenario)
    nodes = world.positions(np.arange(slots + 1) * model.tau)  # (M, slots+1, 3), the truth
    schedule = world.schedule(np.arange(slots + 1)) if world.has_schedule else None
    weights = None
    if any(u.weight is not None for u in scenario.uavs):
        weights = np.array([u.weight if u.weight is not None else 1.0 / u.S for u in scenario.uavs])
    try:
        params = replace(model, L=slots, avg_window=model.W, fading=1.0)  # W > slots: no window, as on the truth
    except InputError as err:
        raise InputError("slots", f"a mission of {slots} slots is one NLP of horizon {slots}: {err}") from None
    return PlanningInstance(
        params=params,
        planner=0,
        uav_states=np.array([u.state for u in scenario.uavs], dtype=float),
        uav_S=np.array([u.S for u in scenario.uavs], dtype=float),
        uav_margins=np.zeros(scenario.n_uavs),
        node_trajectories=nodes,
        node_margins=np.zeros(scenario.n_nodes),
        schedule=schedule,
        weights=weights,
        meta={"scenario": scenario.run.name, "ceiling": True},
        no_fly=scenario.no_fly,
        keep_in=scenario.keep_in,
        keep_in_sensing_range=scenario.keep_in_sensing_range,
        avg_constraint=AvgConstraint.ROLLING,
    )


def mission_disguise(instance: PlanningInstance, controls: np.ndarray) -> float:
    """Disguise per UAV per node per slot of a mission plan: g_hj (10) without weights on
    its tracks, as metrics.json's ``disguise_mean_per_uav_per_node_per_slot``."""
    tracks = plan_tracks(instance, np.asarray(controls, dtype=float))
    return float(np.mean(disguise_terms(tracks, instance.node_trajectories, instance.params.kappa)))


def flown_plan(scenario: Scenario, lane: str, slots: int) -> tuple[np.ndarray, float | None, int, float]:
    """Fly ``lane`` (a backend, or a backend at a horizon: ``nmpc@L=10``) in closed loop
    over ``slots`` slots; returns its flown commands ``(N, slots, 3)``, its metrics'
    disguise, its horizon and the wall time (s)."""
    started = time.perf_counter()
    parsed = Lane.parse(lane, "flights")
    flying = scenario.with_backend(parsed.backend).with_horizon(parsed.horizon, "flights").with_run(slots=slots)
    log = Simulation(flying).run()
    metrics = compute_metrics(log)
    return log.commands[:slots].transpose(1, 0, 2).copy(), metrics.disguise_mean_per_uav_per_node_per_slot, flying.horizon, time.perf_counter() - started


def random_plans(instance: PlanningInstance, count: int, hold: int, seed: int) -> list[tuple[str, np.ndarray]]:
    """``count`` plans of random grid commands, each UAV's held ``hold`` slots at a time."""
    grid = ControlGrid(instance.params)
    rng = np.random.default_rng([seed, 12, 4])
    N, L = instance.n_uavs, instance.L
    out = []
    for r in range(count):
        picks = rng.integers(grid.size, size=(N, -(-L // hold)))
        controls = np.repeat(grid.commands[picks], hold, axis=1)[:, :L]
        out.append((f"random {r}", controls))
    return out


def nlp_options(scenario: Scenario, max_iter: int) -> NmpcOptions:
    """The NMPC's options of the scenario for the mission NLP: its formulation in smooth
    mode (one solve per start), IPOPT (the rolling windows span stages), no time budget,
    no compiled C (a 90-slot NLP would take minutes to compile)."""
    base = scenario.with_backend("nmpc").planner.options
    return replace(
        base,
        nlp=replace(base.nlp, abs_mode=AbsMode.SMOOTH),
        solver=replace(base.solver, name=NlpSolver.IPOPT, max_iter=max_iter),
        orchestration=NmpcOrchestration(time_budget_s=None),
        build=NmpcBuild(memory_limit_gib=base.build.memory_limit_gib),
    )


def solve_ceiling(scenario: Scenario, options: CeilingOptions = CeilingOptions(), progress=None) -> CeilingResult:
    """The ceiling of ``scenario`` (``progress``: called with one line per start, or None)."""
    started = time.perf_counter()
    slots = scenario.run.slots if options.slots is None else options.slots
    instance = mission_instance(scenario, slots)
    say = progress or (lambda line: None)
    starts: list[tuple[str, np.ndarray]] = []
    flights = []
    for backend in options.flights:
        controls, disguise, horizon, wall = flown_plan(scenario, backend, slots)
        score = score_plan(instance, controls)
        flights.append(FlightRecord(backend, horizon, disguise, score.feasible, score.objective, wall))
        starts.append((f"flight {backend}", controls))
        say(f"flight {backend} (L = {horizon}): disguise {disguise}, {wall:.1f} s")
    grid = ControlGrid(instance.params)
    starts += [(s.label, s.controls) for s in constant_grid_plans(grid, instance.n_uavs, slots, options.constant_starts)]
    starts += random_plans(instance, options.random_starts, options.hold_slots, options.seed)

    nmpc = nlp_options(scenario, options.max_iter)
    built = BuiltSolver(ProblemShape.of(instance), nmpc, None)
    V = built.problem.variables
    lbx, ubx = V.bounds(instance, nmpc.nlp.backoff)
    if np.any(lbx > ubx):
        raise InputError("model.Z_min", "the altitude band (or the theta envelope) is empty: no plan exists")
    lbg, ubg = constraint_bounds(list(built.problem.groups), instance, nmpc.nlp.backoff)
    p = built.problem.parameters.pack(instance_values(instance, with_signs=False))
    records: list[StartRecord] = []
    best: tuple[float, str, np.ndarray] | None = None
    for label, controls in starts:
        start = into_box(instance, controls)
        start_score = score_plan(instance, start)
        out = built.solve(initial_vector(V, instance, start), p, lbx, ubx, lbg, ubg)
        result = into_box(instance, V.controls(out.w)) if out.w is not None and np.all(np.isfinite(out.w)) else None
        score = score_plan(instance, result) if result is not None else None
        feasible = score is not None and score.feasible
        records.append(
            StartRecord(
                label, out.status, out.iterations, out.time_s, feasible,
                None if score is None else score.objective, None if result is None else mission_disguise(instance, result),
                start_score.feasible, start_score.objective, mission_disguise(instance, start),
            )
        )
        say(f"start {label}: {out.status} ({out.iterations} it, {out.time_s:.1f} s), J {records[-1].objective}, feasible {feasible}")
        for name, plan, sc in ((f"nlp from {label}", result, score), (label, start, start_score)):
            if sc is not None and sc.feasible and (best is None or sc.objective > best[0]):
                best = (sc.objective, name, plan)
    controls = None if best is None else best[2]
    return CeilingResult(
        scenario=scenario.run.name,
        slots=slots,
        window_slots=instance.params.W,
        instance=instance,
        controls=controls,
        objective=None if best is None else best[0],
        disguise=None if controls is None else mission_disguise(instance, controls),
        best_start=None if best is None else best[1],
        starts=tuple(records),
        flights=tuple(flights),
        build_time_s=built.build_time_s,
        wall_time_s=time.perf_counter() - started,
        options=options,
    )


def summary_lines(result: CeilingResult) -> list[str]:
    """The ceiling and every flight's share of it, as printed."""
    if result.disguise is None:
        head = f"{result.scenario}: no feasible mission plan among {len(result.starts)} starts ({result.wall_time_s:.0f} s)"
    else:
        head = (
            f"{result.scenario}: ceiling {result.disguise:.2f} disguise per UAV per node per slot (J {result.objective:.2f}, "
            f"{result.slots} slots, W = {result.window_slots}, best: {result.best_start}; {len(result.starts)} starts, {result.wall_time_s:.0f} s)"
        )
    lines = [head]
    for f in result.flights:
        share = result.share(f.disguise)
        pct = "n/a" if share is None else f"{share:.1f} %"
        flown = "n/a" if f.disguise is None else f"{f.disguise:.2f}"
        lines.append(f"  {f.backend} (L = {f.horizon}) closed loop: {flown}, {pct} of the ceiling")
    return lines


def write_result(result: CeilingResult, out: Path) -> None:
    """Write the result's JSON (format ``covert-ceiling/1``, docs/comparisons.md) to ``out``."""
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(result.to_dict(), indent=1) + "\n")
