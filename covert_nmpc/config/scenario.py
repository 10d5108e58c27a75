"""Scenario files: TOML loaded into typed, frozen dataclasses.

A scenario holds the model parameters (``[model]``), the UAV team (``[[uavs]]``), the
roads and nodes (``[[roads]]``, ``[[nodes]]``), optional no-fly zones (``[[no_fly]]``),
estimation (``[estimation]``), the planner (``[planner]`` with ``backend`` and a table
per backend for its options) and the run (``[scenario]``). See docs/configuration.md
for every key.
"""

from __future__ import annotations

import difflib
import enum
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from covert_nmpc.config.docfield import internal, option
from covert_nmpc.config.overrides import Override, apply_overrides
from covert_nmpc.config.faults import FaultConfig, FaultSchedule, TargetKind
from covert_nmpc.config.tables import convert, load_table, table_of
from covert_nmpc.errors import InputError, unknown_key
from covert_nmpc.model import ModelParams, ViolationWeights
from covert_nmpc.model.energy import EnergyParams
from covert_nmpc.model.history import AvgConstraint
from covert_nmpc.model.formulation import FirstStepMode, Formulation, TerminalSet
from covert_nmpc.model.zones import KeepInArea, NoFlyZone
from covert_nmpc.planners.horizon import PlannerOptions, first_step_of, horizon_of, planning_params, with_horizon
from covert_nmpc.planners.registry import backend_names, get_backend
from covert_nmpc.world.nodes import NodeConfig
from covert_nmpc.world.roads import Road, RoadConfig


#: Largest position, length or error bound accepted in a scenario (m): a sanity bound.
MAX_DISTANCE = 1e7
#: Upper limit of [scenario] slots (a sanity bound: the log holds every slot in memory).
MAX_SLOTS = 100_000


class ConstraintMode(enum.Enum):
    ROBUST = "robust"  #: error-bound-tightened constraints (17)-(20)
    NOMINAL = "nominal"  #: the constraints (2), (7), (8), (12) on the estimates


class EstimationMode(enum.Enum):
    BOUNDED = "bounded"  #: the paper's: uniform errors in the ball of each bound, every slot
    KALMAN = "kalman"  #: a constant-velocity Kalman filter per tracked object


class NodePredictor(enum.Enum):
    PATH = "path"  #: the node's own future path shifted by the fix error (the paper's bounded mode)
    CONSTANT_VELOCITY = "constant-velocity"  #: the last fix extended at the velocity of the UAV's own fixes


class MarginSource(enum.Enum):
    CONFIG = "config"  #: the configured error bounds
    COVARIANCE = "covariance"  #: k standard deviations of the filter's predicted covariance


@dataclass(frozen=True)
class RunConfig:
    """``[scenario]``: identity and length of a run."""

    name: str = option("scenario", "name of the scenario, used in run directories and reports")
    description: str = option("", "one line shown by covert-nmpc scenarios")
    slots: int = option(90, "number of slots flown (the paper: 90)", "slots")
    seed: int = option(0, "seed of every random draw of the run; the same seed gives the same log")
    plan_time_budget: float | None = option(
        None, "wall-clock budget of one planning call (unset: none); a UAV whose planner takes longer flies the shared fallback", "s"
    )

    def __post_init__(self) -> None:
        if self.plan_time_budget is not None and self.plan_time_budget <= 0:
            raise InputError("plan_time_budget", f"must be > 0 s, got {self.plan_time_budget}")
        if not 1 <= self.slots <= MAX_SLOTS:
            raise InputError("slots", f"must be in 1..{MAX_SLOTS}, got {self.slots}")
        if self.seed < 0:
            raise InputError("seed", f"must be >= 0, got {self.seed}")


@dataclass(frozen=True)
class UavConfig:
    """``[[uavs]]``: initial true state [x, y, z, theta, psi], threshold S_h, weight."""

    state: tuple[float, float, float, float, float]
    S: float
    name: str = ""
    weight: float | None = None

    def __post_init__(self) -> None:
        if not 0 < self.S <= MAX_DISTANCE:
            raise InputError("S", f"must be in (0, {MAX_DISTANCE:g}] m, got {self.S}")
        if self.weight is not None and self.weight < 0:
            raise InputError("weight", f"must be >= 0, got {self.weight}")


@dataclass(frozen=True)
class KalmanConfig:
    """``[estimation.kalman]``: measurement and process noise of the filters."""

    uav_measurement_std: float = option(5.0, "standard deviation of a position measurement of another UAV, per axis", "m")
    node_measurement_std: float = option(8.0, "standard deviation of a position measurement of a node, per ground axis", "m")
    process_noise: float = option(1.0, "white-acceleration spectral density of the constant-velocity model", "m^2/s^3")
    margin_sigmas: float = option(3.0, "k of the covariance margins (margin_source = covariance)")

    def __post_init__(self) -> None:
        for name in ("uav_measurement_std", "node_measurement_std", "process_noise", "margin_sigmas"):
            if getattr(self, name) < 0:
                raise InputError(name, f"must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class EstimationConfig:
    """``[estimation]``: how each UAV estimates the others and the nodes (S1).

    ``uav_bounds[i][h]`` is Delta^u_ih and ``node_bounds[i][j]`` is Delta^n_ij (m);
    the diagonal of ``uav_bounds`` is ignored (D_ii = 0). ``angle_bounds[i][h]``
    optionally bounds the error of UAV i's estimate of UAV h's theta and psi (rad).
    """

    mode: EstimationMode = option(
        EstimationMode.BOUNDED, "bounded: the paper's uniform errors in the ball of each bound, every slot; kalman: a constant-velocity filter per tracked object"
    )
    uav_bounds: tuple[tuple[float, ...], ...] = option(
        (), "N x N matrix: uav_bounds[i][h] bounds UAV i's error on UAV h's position (diagonal ignored)", "m", default_text="required"
    )
    node_bounds: tuple[tuple[float, ...], ...] = option(
        (), "N x M matrix: node_bounds[i][j] bounds UAV i's error on node j's position", "m", default_text="required"
    )
    angle_bounds: tuple[tuple[float, ...], ...] | None = option(
        None, "N x N matrix: bound of UAV i's error on UAV h's theta and psi (unset: exact angles)", "rad"
    )
    margin_source: MarginSource = option(
        MarginSource.CONFIG, "margins of the robust constraints: config (the bounds above) or covariance (kalman mode: margin_sigmas standard deviations)"
    )
    kalman: KalmanConfig = option(help="[estimation.kalman]: the filters of kalman mode", factory=KalmanConfig)
    node_margin_growth: float = option(5.0, "added to a node's margin per slot without a measurement of it", "m/slot")
    uav_margin_growth: float | None = option(
        None, "added to a UAV's margin per slot without a measurement of it", "m/slot", default_text="V_max tau"
    )
    lost_track_slots: int = option(1, "a UAV not measured for this many slots is taken as gone and left out of the plans", "slots")
    sensing_range: float | None = option(None, "slant range beyond which a UAV gets no measurement of a node (unset: always measured)", "m")
    pointing_error: float | None = option(
        None, "pointing error bound rho of the cameras: fix errors Delta0 + rho d^2 / z for a node, Delta0 + rho d for a UAV (unset: the bounds alone)", "rad"
    )
    uav_sensing_range: float | None = option(None, "range beyond which a UAV gets no measurement of another UAV (unset: always measured)", "m")
    node_prediction_growth: float | None = option(
        None, "added to a node's margin per slot ahead in the plan (and, with the path predictor, to its prediction error)", "m/slot", default_text="0"
    )
    node_predictor: NodePredictor | None = option(
        None,
        "bounded mode: path (the node's future path shifted by the fix error, the paper's) or constant-velocity (the last fix extended at the velocity of the UAV's own fixes); kalman mode predicts with its filters",
        default_text="path",
    )
    velocity_window: int | None = option(
        None, "constant-velocity predictor: the velocity is the displacement from the oldest fix at most this many slots old to the newest", "slots", default_text="5"
    )

    def __post_init__(self) -> None:
        if self.node_margin_growth < 0:
            raise InputError("node_margin_growth", f"must be >= 0, got {self.node_margin_growth}")
        if self.uav_margin_growth is not None and self.uav_margin_growth < 0:
            raise InputError("uav_margin_growth", f"must be >= 0, got {self.uav_margin_growth}")
        if self.lost_track_slots < 1:
            raise InputError("lost_track_slots", f"must be >= 1, got {self.lost_track_slots}")
        for name in ("sensing_range", "uav_sensing_range"):
            value = getattr(self, name)
            if value is not None and not 0 < value <= MAX_DISTANCE:
                raise InputError(f"estimation.{name}", f"must be > 0 and <= {MAX_DISTANCE:g} m, got {value}")
        if self.pointing_error is not None and not 0 <= self.pointing_error < 1:
            raise InputError("estimation.pointing_error", f"must be >= 0 and < 1 rad (the margins divide by 1 - rho), got {self.pointing_error}")
        if self.node_prediction_growth is not None and not 0 <= self.node_prediction_growth <= MAX_DISTANCE:
            raise InputError("estimation.node_prediction_growth", f"must be >= 0 m per slot, got {self.node_prediction_growth}")
        if self.velocity_window is not None and self.velocity_window < 1:
            raise InputError("estimation.velocity_window", f"must be >= 1 slot, got {self.velocity_window}")
        if self.velocity_window is not None and self.node_predictor is not NodePredictor.CONSTANT_VELOCITY:
            raise InputError("estimation.velocity_window", 'belongs to node_predictor = "constant-velocity" (set it, or leave the window out)')
        if self.mode is EstimationMode.KALMAN and self.node_predictor is not None:
            raise InputError("estimation.node_predictor", f"bounded mode only (kalman mode predicts with its filters), got {self.node_predictor.value!r}")

    @property
    def predictor(self) -> NodePredictor:
        """The node predictor of bounded mode (unset: the path)."""
        return self.node_predictor or NodePredictor.PATH

    @property
    def prediction_growth(self) -> float:
        """node_prediction_growth, 0 when unset."""
        return self.node_prediction_growth or 0.0


@dataclass(frozen=True)
class PlannerConfig:
    """``[planner]``: the backend, robust or nominal constraints, backend options."""

    backend: str = option("tree-exact", "planner backend (covert-nmpc options lists each backend's [planner.<backend>] table)")
    constraints: ConstraintMode = option(
        ConstraintMode.ROBUST, "robust: the error-bound-tightened (17)-(20); nominal: (2), (7), (8), (12) on the estimates"
    )
    options: Any = internal(None)  #: the backend's options dataclass (from ``[planner.<backend>]``)
    other_options: dict[str, Any] = internal(factory=dict)  #: raw option tables of every backend named
    fallback: ViolationWeights = option(
        help="weight of one unit of this violation against the others of its layer in the fallback rule (docs/model.md section 7)", factory=ViolationWeights
    )
    first_step_safe: bool = option(
        False,
        "also require each UAV's own first command to keep (8) and (7) whatever grid command each other UAV takes in that slot "
        "(true: the mode grid for every backend; [planner.<backend>] first_step_safe chooses off, grid or reachable per backend)",
    )
    avg_constraint: AvgConstraint = option(
        AvgConstraint.HORIZON,
        "average distance (12)/(20): horizon (the paper's: the mean over each plan's horizon) or rolling "
        "(every window of [model] avg_window slots ending in the horizon, flown slots from the UAV's memory)",
    )
    formulation: Formulation = option(
        Formulation.PAPER,
        "paper: (17)-(20) tightened for every UAV; consistent: the other UAVs' own-safety and average-distance rows loosened by the error bounds (docs/model.md section 14)",
    )
    terminal: TerminalSet = option(
        TerminalSet.NONE, "none: no terminal condition (the paper); level-off: each plan ends where one slot levels off inside the altitude band (docs/model.md section 14)"
    )
    keep_in_sensing_range: bool = option(
        False, "every UAV keeps at least one node within [estimation] sensing_range at every instant of its plan, robustly (docs/model.md section 5)"
    )


@dataclass(frozen=True)
class Scenario:
    """A whole scenario file."""

    run: RunConfig
    model: ModelParams
    uavs: tuple[UavConfig, ...]
    roads: tuple[RoadConfig, ...]
    nodes: tuple[NodeConfig, ...]
    estimation: EstimationConfig
    planner: PlannerConfig
    faults: tuple[FaultConfig, ...] = ()
    no_fly: tuple[NoFlyZone, ...] = ()
    energy: EnergyParams = EnergyParams()
    keep_in: tuple[KeepInArea, ...] = ()

    @property
    def keep_in_sensing_range(self) -> float | None:
        """The range of the sensing constraint of the planning instances: ``[estimation]
        sensing_range`` with ``[planner] keep_in_sensing_range``, else None (not kept)."""
        return self.estimation.sensing_range if self.planner.keep_in_sensing_range else None

    @property
    def fault_schedule(self) -> FaultSchedule:
        return FaultSchedule(self.faults)

    @property
    def n_uavs(self) -> int:
        return len(self.uavs)

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def uav_names(self) -> list[str]:
        """Each UAV's name as logs and summaries give it: its ``name``, else ``UAV<h+1>``."""
        return [u.name or f"UAV{h + 1}" for h, u in enumerate(self.uavs)]

    @property
    def node_names(self) -> list[str]:
        """Each node's name as logs give it: its ``name``, else ``node<j+1>``."""
        return [nd.name or f"node{j + 1}" for j, nd in enumerate(self.nodes)]

    def uav_bounds(self) -> np.ndarray:
        """Delta^u as an (N, N) array with a zero diagonal."""
        D = np.array(self.estimation.uav_bounds, dtype=float).reshape(self.n_uavs, self.n_uavs)
        np.fill_diagonal(D, 0.0)
        return D

    def node_bounds(self) -> np.ndarray:
        """Delta^n as an (N, M) array."""
        return np.array(self.estimation.node_bounds, dtype=float).reshape(self.n_uavs, self.n_nodes)

    def with_backend(self, backend: str, constraints: ConstraintMode | None = None) -> "Scenario":
        """The same scenario flown by another backend (options from its table, if any)."""
        options = backend_options(backend, self.planner.other_options.get(backend, {}), f"planner.{backend}")
        planner = replace(
            self.planner,
            backend=backend,
            options=options,
            other_options={**self.planner.other_options, backend: table_of(options)},
            constraints=constraints or self.planner.constraints,
        )
        return replace(self, planner=planner)

    @property
    def horizon(self) -> int:
        """The horizon the flown backend plans over: its ``[planner.<backend>] horizon``,
        else ``[model] L`` (:mod:`covert_nmpc.planners.horizon`)."""
        return horizon_of(self.planner.options, self.model)

    @property
    def formulation(self) -> Formulation:
        """The flown backend's formulation: its ``[planner.<backend>] formulation``, else ``[planner] formulation``."""
        own = getattr(self.planner.options, "formulation", None)
        return self.planner.formulation if own is None else own

    @property
    def terminal(self) -> TerminalSet:
        """The flown backend's terminal set: its ``[planner.<backend>] terminal``, else ``[planner] terminal``."""
        own = getattr(self.planner.options, "terminal", None)
        return self.planner.terminal if own is None else own

    @property
    def first_step_mode(self) -> FirstStepMode:
        """The flown backend's first-step safety: its ``[planner.<backend>] first_step_safe``,
        else ``[planner] first_step_safe`` (true: grid, false: off)."""
        return first_step_of(self.planner.options, self.planner.first_step_safe)

    @property
    def avg_rule(self) -> AvgConstraint:
        """The windows of (12)/(20) the flown backend's plans keep: ``[planner]
        avg_constraint``, except that a backend planning beyond W slots keeps the rolling
        windows even under the horizon rule (W stays the scenario's at every horizon, and
        the mean over a longer horizon is no window of W: docs/model.md section 5)."""
        if self.planner.avg_constraint is AvgConstraint.HORIZON and self.horizon > self.model.W:
            return AvgConstraint.ROLLING
        return self.planner.avg_constraint

    @property
    def planning_params(self) -> ModelParams:
        """The model parameters of the flown backend's planning instances: ``[model]``
        with L = :attr:`horizon`."""
        return planning_params(self.model, self.planner.options)

    def with_horizon(self, horizon: int | None, field: str = "--horizon") -> "Scenario":
        """The same scenario with the flown backend planning over ``horizon`` slots
        (None: unchanged); a bad value is an InputError naming ``field``."""
        if horizon is None:
            return self
        options = with_horizon(self.planner.options, horizon, field)
        others = {**self.planner.other_options, self.planner.backend: table_of(options)}
        return replace(self, planner=replace(self.planner, options=options, other_options=others))
    def with_formulation(self, formulation: Formulation | None = None, terminal: TerminalSet | None = None) -> "Scenario":
        """The same scenario solved in another formulation or terminal set (docs/model.md section 14)."""
        planner = replace(self.planner, formulation=formulation or self.planner.formulation, terminal=terminal or self.planner.terminal)
        options = planner.options
        if isinstance(options, PlannerOptions):  # what is asked for here wins over the backend's own
            options = replace(options, formulation=None if formulation else options.formulation, terminal=None if terminal else options.terminal)
            planner = replace(planner, options=options, other_options={**planner.other_options, planner.backend: table_of(options)})
        return replace(self, planner=planner)

    def with_run(self, **changes: Any) -> "Scenario":
        return replace(self, run=replace(self.run, **changes))


PRESET_PACKAGE = "covert_nmpc.config.presets"


def preset_names() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files(PRESET_PACKAGE).iterdir() if p.name.endswith(".toml"))


def preset_text(name: str) -> str:
    if name not in preset_names():
        raise InputError("scenario", f"unknown preset {name!r} (known: {', '.join(preset_names())})")
    return resources.files(PRESET_PACKAGE).joinpath(f"{name}.toml").read_text()


def source_text(name_or_path: str | Path) -> str:
    """The TOML text of a preset (by name) or of a file (by path)."""
    path = Path(name_or_path)
    if str(name_or_path) in preset_names():
        return preset_text(str(name_or_path))
    if path.suffix == ".toml" or path.exists():
        try:
            return path.read_text()
        except OSError as err:
            raise InputError(str(path), f"cannot read scenario file: {err.strerror}") from None
    raise InputError("scenario", f"{name_or_path!r} is neither a preset ({', '.join(preset_names())}) nor a file")


def load_scenario(name_or_path: str | Path, overrides: Sequence[Override] = ()) -> Scenario:
    """Load a preset by name or a scenario TOML file by path, with ``overrides``
    (``--set KEY=VALUE``) applied to its TOML before it is built and checked; a file
    without any table or key (empty, or only comments) is refused as empty, naming it."""
    data = parse_toml(source_text(name_or_path))
    if not data:
        raise InputError(str(name_or_path), "the scenario file is empty (no table, no key): start from 'covert-nmpc scenarios paper-case1'")
    return scenario_from_dict(apply_overrides(data, overrides) if overrides else data)


def parse_toml(text: str) -> dict[str, Any]:
    """TOML text as a dict; bad TOML is an :class:`InputError`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError("scenario", f"not valid TOML: {err}") from None


def parse_scenario(text: str) -> Scenario:
    """Parse and validate scenario TOML text."""
    return scenario_from_dict(parse_toml(text))


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Validate the parsed TOML of a scenario (:func:`parse_toml`) and build it."""
    known = {"scenario", "model", "uavs", "roads", "nodes", "estimation", "planner", "faults", "no_fly", "energy", "keep_in"}
    for key in data:
        if key not in known:
            raise unknown_key(key, key, known, "table")
    run = load_table(RunConfig, data.get("scenario", {}), "scenario")
    model = ModelParams.from_dict(data.get("model", {}), "model")
    uavs = _array_of_tables(UavConfig, data, "uavs")
    roads = _array_of_tables(RoadConfig, data, "roads")
    nodes = _array_of_tables(NodeConfig, data, "nodes")
    estimation = load_table(EstimationConfig, data.get("estimation", {}), "estimation")
    planner = planner_table(data.get("planner", {}))
    faults = _array_of_tables(FaultConfig, data, "faults") if "faults" in data else ()
    no_fly = _array_of_tables(NoFlyZone, data, "no_fly") if "no_fly" in data else ()
    energy = load_table(EnergyParams, data.get("energy", {}), "energy")
    keep_in = _array_of_tables(KeepInArea, data, "keep_in") if "keep_in" in data else ()
    scenario = Scenario(run, model, uavs, roads, nodes, estimation, planner, faults, no_fly, energy=energy, keep_in=keep_in)
    _cross_check(scenario)
    return scenario


def _array_of_tables(cls: type, data: dict, key: str) -> tuple:
    items = data.get(key)
    if not isinstance(items, list) or not items:
        raise InputError(key, f"need at least one [[{key}]] table")
    return tuple(load_table(cls, item, f"{key}[{k}]") for k, item in enumerate(items))


def backend_options(backend: str, table: Any, path: str) -> Any:
    """The options of ``backend`` from its table; ``path`` names the table in errors."""
    return load_table(get_backend(backend, path).options_type, table, path)


def check_backend_name(name: str, field: str) -> None:
    """Reject an unknown backend name, naming ``field``, the known ones and the nearest."""
    known = backend_names()
    if name in known:
        return
    close = difflib.get_close_matches(name, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise InputError(field, f"{name!r} is not a known backend (known: {', '.join(known)}){hint}")


#: The keys of ``[planner]`` itself (beside its ``[planner.<backend>]`` tables).
PLANNER_KEYS = ("backend", "constraints", "first_step_safe", "avg_constraint", "formulation", "terminal", "keep_in_sensing_range", "fallback")


def planner_table(table: Any) -> PlannerConfig:
    """The ``[planner]`` table with its ``[planner.<backend>]`` tables, validated."""
    if not isinstance(table, dict):
        raise InputError("planner", f"must be a table, got {table!r}")
    backend = convert(table.get("backend", PlannerConfig.backend), str, "planner.backend")
    check_backend_name(backend, "planner.backend")
    constraints = convert(table.get("constraints", "robust"), ConstraintMode, "planner.constraints")
    first_step_safe = convert(table.get("first_step_safe", False), bool, "planner.first_step_safe")
    avg_constraint = convert(table.get("avg_constraint", AvgConstraint.HORIZON.value), AvgConstraint, "planner.avg_constraint")
    formulation = convert(table.get("formulation", Formulation.PAPER.value), Formulation, "planner.formulation")
    terminal = convert(table.get("terminal", TerminalSet.NONE.value), TerminalSet, "planner.terminal")
    keep_in_sensing_range = convert(table.get("keep_in_sensing_range", False), bool, "planner.keep_in_sensing_range")
    fallback = load_table(ViolationWeights, table.get("fallback", {}), "planner.fallback")
    others = {}
    for key, value in table.items():
        if key in PLANNER_KEYS:
            continue
        if not isinstance(value, dict):
            err = unknown_key(f"planner.{key}", key, PLANNER_KEYS)
            raise InputError(err.field, err.message.replace(")", ", or a [planner.<backend>] table)", 1))
        check_backend_name(key, f"planner.{key}")
        backend_options(key, value, f"planner.{key}")  # validate even if not flown
        others[key] = value
    options = backend_options(backend, others.get(backend, {}), f"planner.{backend}")
    others[backend] = table_of(options)  # invariant: the flown backend's full table is kept
    return PlannerConfig(backend, constraints, options, others, fallback, first_step_safe, avg_constraint, formulation, terminal, keep_in_sensing_range)


def _cross_check(s: Scenario) -> None:
    n, m = s.n_uavs, s.n_nodes
    road_names = [r.name for r in s.roads]
    if len(set(road_names)) != len(road_names):
        raise InputError("roads", f"road names must be unique, got {road_names}")
    for k, node in enumerate(s.nodes):
        if node.road not in road_names:
            raise InputError(f"nodes[{k}].road", f"unknown road {node.road!r} (roads: {', '.join(road_names)})")
    _check_starts(s)
    for table, names in (("uavs", s.uav_names), ("nodes", s.node_names)):
        _check_unique_names(table, names)
    for k, fault in enumerate(s.faults):
        if fault.uav >= n:
            raise InputError(f"faults[{k}].uav", f"must be in 0..{n - 1} (N = {n} UAVs), got {fault.uav}")
        if fault.index is not None:
            limit = n if fault.target is TargetKind.UAV else m
            if fault.index >= limit:
                raise InputError(f"faults[{k}].index", f"must be in 0..{limit - 1}, got {fault.index}")
    est = s.estimation
    if s.planner.keep_in_sensing_range and est.sensing_range is None:
        raise InputError("planner.keep_in_sensing_range", "is true but [estimation] sensing_range is unset: give the range the UAVs keep a node within")
    _check_matrix(est.uav_bounds, "estimation.uav_bounds", n, n, f"N = {n} [[uavs]] tables")
    _check_matrix(est.node_bounds, "estimation.node_bounds", n, m, f"N = {n} [[uavs]], M = {m} [[nodes]] tables")
    if est.angle_bounds is not None:
        _check_matrix(est.angle_bounds, "estimation.angle_bounds", n, n, f"N = {n} [[uavs]] tables")
    for k, u in enumerate(s.uavs):
        if max(abs(v) for v in u.state[:3]) > MAX_DISTANCE:
            raise InputError(f"uavs[{k}].state", f"positions beyond {MAX_DISTANCE:g} m are not supported, got {list(u.state)}")
    for name, matrix in (("uav_bounds", est.uav_bounds), ("node_bounds", est.node_bounds), ("angle_bounds", est.angle_bounds or ())):
        values = np.array(matrix, dtype=float)
        if values.size and np.any(values < 0):
            raise InputError(f"estimation.{name}", f"error bounds must be >= 0, got {values.tolist()}")
        if values.size and np.any(values > MAX_DISTANCE):
            raise InputError(f"estimation.{name}", f"error bounds beyond {MAX_DISTANCE:g} m are not supported, got {values.tolist()}")


def _check_starts(s: Scenario) -> None:
    """A node on an open road starts on it: 0 <= start <= the road's length (its arc
    length as sampled); before, a start beyond the end was clamped to it in silence. On
    a closed road any start goes round."""
    roads = {r.name: r for r in s.roads}
    lengths: dict[str, Road] = {}
    for k, node in enumerate(s.nodes):
        config = roads[node.road]
        road = lengths.setdefault(node.road, Road(config))
        if not road.closed and not 0.0 <= node.start <= road.length:
            raise InputError(
                f"nodes[{k}].start",
                f"must be in [0, {road.length:.1f}] m, the length of the open road {node.road!r}, got {node.start:g}",
            )


def _check_unique_names(table: str, names: list[str]) -> None:
    """No two [[uavs]] (or [[nodes]]) of one name, given or default (``UAV2``)."""
    seen: dict[str, int] = {}
    for k, name in enumerate(names):
        if name in seen:
            raise InputError(f"{table}[{k}].name", f"{name!r} is the name of {table}[{seen[name]}] too: names must be unique")
        seen[name] = k


def _check_matrix(matrix: tuple, field: str, rows: int, cols: int, why: str) -> None:
    """A rows x cols matrix given as a list of lists (rejects ragged lists)."""
    if len(matrix) != rows or any(len(row) != cols for row in matrix):
        got = [len(row) for row in matrix]
        raise InputError(field, f"need a {rows} x {cols} matrix ({why}), got {len(matrix)} rows of lengths {got}")


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The scenario as a TOML-ready dict; :func:`parse_scenario` of its dump gives it back."""
    planner: dict[str, Any] = {
        "backend": s.planner.backend,
        "constraints": s.planner.constraints.value,
        "fallback": s.planner.fallback.table(),
        "first_step_safe": s.planner.first_step_safe,
        "avg_constraint": s.planner.avg_constraint.value,
    }
    if s.planner.formulation is not Formulation.PAPER:  # written when set: the paper's scenarios keep their hash
        planner["formulation"] = s.planner.formulation.value
    if s.planner.terminal is not TerminalSet.NONE:
        planner["terminal"] = s.planner.terminal.value
    if s.planner.keep_in_sensing_range:
        planner["keep_in_sensing_range"] = True
    planner.update(s.planner.other_options)
    return {
        "scenario": table_of(s.run),
        "model": {k: v for k, v in s.model.to_dict().items() if v is not None},
        "uavs": [table_of(u) for u in s.uavs],
        "roads": [table_of(r) for r in s.roads],
        "nodes": [table_of(n) for n in s.nodes],
        "estimation": table_of(s.estimation),
        "planner": planner,
        **({"faults": [table_of(f) for f in s.faults]} if s.faults else {}),
        **({"no_fly": [table_of(z) for z in s.no_fly]} if s.no_fly else {}),
        # written when set: a scenario without [energy] keeps its hash
        **({"energy": table_of(s.energy)} if s.energy != EnergyParams() else {}),
        **({"keep_in": [table_of(a) for a in s.keep_in]} if s.keep_in else {}),
    }


def scenario_to_toml(s: Scenario) -> str:
    """The exact scenario (with any overrides applied) as TOML text."""
    import tomli_w

    return tomli_w.dumps(scenario_to_dict(s))
