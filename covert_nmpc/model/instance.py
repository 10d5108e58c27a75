"""The planning instance: everything one UAV knows when it plans once (docs/instances.md).

A :class:`PlanningInstance` is the single input of every planner backend. It is
written in the versioned JSON format ``covert-instance/2`` and read from it and from
``covert-instance/1`` (the same format without the rolling average-distance windows).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from collections.abc import Set as AbstractSet
from typing import Any

import numpy as np

from covert_nmpc.config.tables import load_table
from covert_nmpc.errors import InputError, enum_value
from covert_nmpc.model.energy import EnergyParams
from covert_nmpc.model.history import HISTORY_KEYS, AvgConstraint, AvgHistory
from covert_nmpc.model.formulation import FirstStepMode, Formulation, TerminalSet
from covert_nmpc.model.params import INSTANCE_OPTIONAL, ModelParams
from covert_nmpc.model.zones import KeepInArea, NoFlyZone, areas_from_list, zones_from_list

FORMAT = "covert-instance/2"
#: Formats read: version 1 lacks ``avg_constraint``, ``history``, ``formulation``,
#: ``terminal``, ``node_prediction_growth`` and ``params.avg_window`` (all optional in
#: version 2), so a version-1 file reads as it always did.
READ_FORMATS = ("covert-instance/1", FORMAT)
#: Largest coordinate, threshold or margin accepted (m): a sanity bound on input.
MAX_DISTANCE = 1e7


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class PlanningInstance:
    """One planning step of UAV ``planner``, from its own estimates.

    Attributes
    ----------
    params: the model parameters.
    planner: index i of the UAV that plans (its own margin is 0).
    uav_states: ``(N, 5)`` estimated [x, y, z, theta, psi] of every UAV.
    uav_S: ``(N,)`` average-distance thresholds S_h (m).
    uav_margins: ``(N,)`` Delta^u_ih (m), 0 for the planner itself.
    node_trajectories: ``(M, L+1, 3)`` predicted node positions at l = 0..L.
    node_margins: ``(M,)`` Delta^n_ij (m).
    schedule: ``(M, L+1)`` transmission indicator s_j at l = 0..L, or None (always).
    weights: ``(N,)`` objective weights, or None for 1/S_h.
    meta: free-form provenance (scenario, slot, seed), kept on round trips.
    first_step_safe: what the planner's own first command is made safe against
        (:class:`~covert_nmpc.model.formulation.FirstStepMode`: off, the others' grid
        commands, or their one-slot reachable sets; a bool is read as off / grid).
    no_fly: no-fly zones (:mod:`covert_nmpc.model.specs.no_fly`), none by default.
    avg_constraint: which windows of the average distance (12)/(20) the plan keeps
        (:class:`~covert_nmpc.model.history.AvgConstraint`; the paper's ``horizon`` by default).
    history: with ``rolling`` windows, the flown instants they reach back to
        (:class:`~covert_nmpc.model.history.AvgHistory`); None: none flown yet.
    formulation: the paper's robust constraints or the consistent tube
        (:mod:`covert_nmpc.model.formulation`, docs/model.md section 14).
    terminal: the terminal set on the planner's state at l = L (none: the paper's).
    keep_in: operating areas (:mod:`covert_nmpc.model.specs.keep_in`), none by default:
        every UAV stays inside one of them.
    keep_in_sensing_range: the slant range (m) within which every UAV keeps at least one
        node (:mod:`covert_nmpc.model.specs.sensing`); None: not kept (the paper).
    node_prediction_growth: m per slot ahead added to every node margin: the margin of
        node j at instant l is E_j + g l (:meth:`node_margins_ahead`); 0: E_j throughout.
    prev_speeds: ``(N,)`` speed of each UAV's previous command (the planner's own exactly,
        the others' as it estimates them), NaN where unknown; None: none known. It is the
        v_prev of slot 1's speed step in the energy (docs/model.md section 15).
    energy: the airframe's power constants and the objective weight of the energy term
        (:mod:`covert_nmpc.model.specs.energy_term`); None or weight 0: the paper's
        objective, no energy term.
    """

    params: ModelParams
    planner: int
    uav_states: np.ndarray
    uav_S: np.ndarray
    uav_margins: np.ndarray
    node_trajectories: np.ndarray
    node_margins: np.ndarray
    schedule: np.ndarray | None = None
    weights: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    first_step_safe: FirstStepMode = FirstStepMode.OFF
    no_fly: tuple[NoFlyZone, ...] = ()
    avg_constraint: AvgConstraint = AvgConstraint.HORIZON
    history: AvgHistory | None = None
    formulation: Formulation = Formulation.PAPER
    terminal: TerminalSet = TerminalSet.NONE
    keep_in: tuple[KeepInArea, ...] = ()
    keep_in_sensing_range: float | None = None
    node_prediction_growth: float = 0.0
    prev_speeds: np.ndarray | None = None
    energy: EnergyParams | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "no_fly", zones_from_list(self.no_fly))
        object.__setattr__(self, "first_step_safe", FirstStepMode.of(self.first_step_safe))
        object.__setattr__(self, "keep_in", areas_from_list(self.keep_in))
        for name, enum_type in (("avg_constraint", AvgConstraint), ("formulation", Formulation), ("terminal", TerminalSet)):
            object.__setattr__(self, name, enum_value(getattr(self, name), enum_type, name))
        for name in ("uav_states", "uav_S", "uav_margins", "node_trajectories", "node_margins"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        if self.schedule is not None:
            object.__setattr__(self, "schedule", _frozen(self.schedule))
        if self.weights is not None:
            object.__setattr__(self, "weights", _frozen(self.weights))
        if self.prev_speeds is not None:
            object.__setattr__(self, "prev_speeds", _frozen(self.prev_speeds))
        if self.energy is not None and not isinstance(self.energy, EnergyParams):
            raise InputError("energy", f"must be the [energy] constants, got {type(self.energy).__name__}")
        self._validate()

    # -- shape ----------------------------------------------------------------
    @property
    def n_uavs(self) -> int:
        return self.uav_states.shape[0]

    @property
    def n_nodes(self) -> int:
        return self.node_trajectories.shape[0]

    @property
    def L(self) -> int:
        return self.params.L

    @property
    def avg_history(self) -> AvgHistory:
        """The flown instants of the rolling windows (empty without a history)."""
        return self.history if self.history is not None else AvgHistory.empty(self.n_uavs, self.n_nodes)

    @property
    def objective_weights(self) -> np.ndarray:
        """w_h of (13): the given weights, or 1/S_h."""
        return self.weights if self.weights is not None else 1.0 / self.uav_S

    @property
    def transmitting(self) -> np.ndarray:
        """``(M, L+1)`` schedule s_j(l) as floats (all ones without a schedule)."""
        if self.schedule is None:
            return np.ones((self.n_nodes, self.L + 1))
        return self.schedule

    def node_margins_ahead(self) -> np.ndarray:
        """``(M, L+1)``: node j's margin at instant l = 0..L, E_j + g l (g the
        :attr:`node_prediction_growth`); the one place of the margins per instant."""
        ahead = self.node_prediction_growth * np.arange(self.L + 1)
        return self.node_margins[:, None] + ahead[None, :]

    def node_margins_mean(self) -> np.ndarray:
        """``(M,)``: the mean of node j's margins over l = 1..L, E_j + g (L + 1) / 2 (the
        robust average distance (20) over the horizon)."""
        return self.node_margins + self.node_prediction_growth * (self.L + 1) / 2.0

    def replace(self, **changes: Any) -> "PlanningInstance":
        """A copy with some fields changed (validated again)."""
        data = {name: getattr(self, name) for name in self.__dataclass_fields__}
        data.update(changes)
        return PlanningInstance(**data)

    def cut(self, horizon: int) -> "PlanningInstance":
        """The same step planned over the first ``horizon`` slots only (the node tracks
        and the schedule cut to l = 0..horizon); ``self`` when it is that long already."""
        if horizon == self.L:
            return self
        if not 1 <= horizon < self.L:
            raise InputError("horizon", f"an instance of L = {self.L} slots can only be cut to 1..{self.L} slots, got {horizon!r}")
        return self.replace(
            params=replace(self.params, L=horizon),
            node_trajectories=self.node_trajectories[:, : horizon + 1],
            schedule=None if self.schedule is None else self.schedule[:, : horizon + 1],
        )

    def nominal(self) -> "PlanningInstance":
        """The same instance with all margins 0 (the nominal problem), the history's too."""
        history = self.history
        if history is not None:
            history = AvgHistory(history.uav_positions, np.zeros_like(history.uav_margins), history.node_positions, np.zeros_like(history.node_margins))
        return self.replace(uav_margins=np.zeros(self.n_uavs), node_margins=np.zeros(self.n_nodes), history=history, node_prediction_growth=0.0)

    def _validate(self) -> None:
        n, m, L = self.uav_states.shape[0] if self.uav_states.ndim == 2 else -1, None, self.params.L
        if self.uav_states.ndim != 2 or self.uav_states.shape[1] != 5 or n < 1:
            raise InputError("uavs[].state", f"need N >= 1 states of 5 numbers, got shape {self.uav_states.shape}")
        if isinstance(self.planner, bool) or not isinstance(self.planner, (int, np.integer)):
            raise InputError("planner", f"must be an integer, got {self.planner!r}")
        if not 0 <= self.planner < n:
            raise InputError("planner", f"must be in 0..{n - 1}, got {self.planner}")
        for name, arr in (("uavs[].S", self.uav_S), ("uavs[].margin", self.uav_margins)):
            if arr.shape != (n,):
                raise InputError(name, f"need {n} values, got shape {arr.shape}")
        traj = self.node_trajectories
        if traj.ndim != 3 or traj.shape[0] < 1 or traj.shape[2] != 3:
            raise InputError("nodes[].trajectory", f"need M >= 1 trajectories of [x, y, z] points, got shape {traj.shape}")
        m = traj.shape[0]
        if traj.shape[1] != L + 1:
            raise InputError("nodes[].trajectory", f"need L+1 = {L + 1} points (params.L = {L}), got {traj.shape[1]}")
        if self.node_margins.shape != (m,):
            raise InputError("nodes[].margin", f"need {m} values, got shape {self.node_margins.shape}")
        for name, arr in (
            ("uavs[].state", self.uav_states),
            ("uavs[].S", self.uav_S),
            ("uavs[].margin", self.uav_margins),
            ("nodes[].trajectory", traj),
            ("nodes[].margin", self.node_margins),
        ):
            if not np.all(np.isfinite(arr)):
                raise InputError(name, "must be finite (found NaN or infinity)")
            values = arr[..., :3] if name == "uavs[].state" else arr
            if values.size and np.max(np.abs(values)) > MAX_DISTANCE:
                raise InputError(name, f"distances beyond {MAX_DISTANCE:g} m are not supported, got {np.max(np.abs(values)):g}")
        if np.any(self.uav_S < 0):
            raise InputError("uavs[].S", f"must be >= 0, got {self.uav_S.tolist()}")
        for name, arr in (("uavs", self.uav_margins), ("nodes", self.node_margins)):
            if np.any(arr < 0):
                k = int(np.argmax(arr < 0))
                raise InputError(f"{name}[{k}].margin", f"error bounds must be >= 0, got {arr[k]:g}")
        growth = self.node_prediction_growth
        if isinstance(growth, bool) or not isinstance(growth, (int, float)) or not math.isfinite(growth) or not 0 <= growth <= MAX_DISTANCE:
            raise InputError("node_prediction_growth", f"must be a number in 0..{MAX_DISTANCE:g} m per slot, got {growth!r}")
        if self.uav_margins[self.planner] != 0:
            raise InputError(
                f"uavs[{self.planner}].margin", f"the planner knows its own state: must be 0, got {self.uav_margins[self.planner]}"
            )
        if self.schedule is not None:
            if self.schedule.shape != (m, L + 1) or not np.all(np.isin(self.schedule, (0.0, 1.0))):
                raise InputError("nodes[].schedule", f"need {L + 1} values of 0 or 1 per node, got shape {self.schedule.shape}")
        if self.weights is not None:
            if self.weights.shape != (n,) or not np.all(np.isfinite(self.weights)) or np.any(self.weights < 0):
                raise InputError("uavs[].weight", f"need {n} finite values >= 0")
        elif np.any(self.uav_S <= 0):
            raise InputError("uavs[].S", "must be > 0 when the objective weights default to 1/S")
        if self.keep_in_sensing_range is not None:
            R = self.keep_in_sensing_range
            if isinstance(R, bool) or not isinstance(R, (int, float, np.integer, np.floating)) or not (math.isfinite(R) and 0 < R <= MAX_DISTANCE):
                raise InputError("keep_in_sensing_range", f"must be a slant range in (0, {MAX_DISTANCE:g}] m or null, got {R!r}")
            object.__setattr__(self, "keep_in_sensing_range", float(R))
        if self.prev_speeds is not None:
            v = self.prev_speeds
            if v.shape != (n,) or np.any(np.isinf(v)) or np.any(v[~np.isnan(v)] <= 0):
                raise InputError("uavs[].prev_speed", f"need {n} speeds > 0 (NaN: unknown), got {v.tolist()}")
        if self.history is not None:
            if self.avg_constraint is not AvgConstraint.ROLLING:
                raise InputError("history", "the flown instants are kept by rolling windows only: give avg_constraint = \"rolling\" or no history")
            self.history.validate(n, m, self.planner, self.params.W - 1, MAX_DISTANCE)

    # -- JSON -----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        uavs = []
        for h in range(self.n_uavs):
            entry: dict[str, Any] = {
                "state": self.uav_states[h].tolist(),
                "S": float(self.uav_S[h]),
                "margin": float(self.uav_margins[h]),
            }
            if self.weights is not None:
                entry["weight"] = float(self.weights[h])
            if self.prev_speeds is not None and np.isfinite(self.prev_speeds[h]):
                entry["prev_speed"] = float(self.prev_speeds[h])
            uavs.append(entry)
        nodes = []
        for j in range(self.n_nodes):
            entry = {"trajectory": self.node_trajectories[j].tolist(), "margin": float(self.node_margins[j])}
            if self.schedule is not None:
                entry["schedule"] = [int(s) for s in self.schedule[j]]
            nodes.append(entry)
        out: dict[str, Any] = {
            "format": FORMAT,
            # avg_window is written when set (unset: W = L, as in version 1)
            "params": {k: v for k, v in self.params.to_dict().items() if k not in INSTANCE_OPTIONAL or v is not None},
            "planner": int(self.planner),
            "uavs": uavs,
            "nodes": nodes,
        }
        if self.first_step_safe:
            out["first_step_safe"] = True if self.first_step_safe is FirstStepMode.GRID else self.first_step_safe.value
        if self.no_fly:
            out["no_fly"] = [z.to_dict() for z in self.no_fly]
        if self.avg_constraint is not AvgConstraint.HORIZON:
            out["avg_constraint"] = self.avg_constraint.value
        if self.history is not None:
            out["history"] = self.history.to_list()
        if self.formulation is not Formulation.PAPER:
            out["formulation"] = self.formulation.value
        if self.terminal is not TerminalSet.NONE:
            out["terminal"] = self.terminal.value
        if self.keep_in:
            out["keep_in"] = [a.to_dict() for a in self.keep_in]
        if self.keep_in_sensing_range is not None:
            out["keep_in_sensing_range"] = self.keep_in_sensing_range
        if self.node_prediction_growth:
            out["node_prediction_growth"] = float(self.node_prediction_growth)
        if self.energy is not None:
            out["energy"] = self.energy.to_dict()
        if self.meta:
            out["meta"] = self.meta
        return out

    @classmethod
    def from_dict(cls, data: Any) -> "PlanningInstance":
        if not isinstance(data, dict):
            raise InputError("", f"an instance must be a JSON object, got {type(data).__name__}")
        allowed = {
            "format", "params", "planner", "uavs", "nodes", "meta", "first_step_safe", "no_fly", "avg_constraint", "history", "formulation", "terminal",
            "keep_in", "keep_in_sensing_range", "node_prediction_growth", "energy",
        }
        for key in data:
            if key not in allowed:
                raise InputError(key, f"unknown key (known: {', '.join(sorted(allowed))})")
        for key in ("format", "params", "planner", "uavs", "nodes"):
            if key not in data:
                raise InputError(key, "missing")
        if data["format"] not in READ_FORMATS:
            raise InputError("format", f"must be {' or '.join(map(repr, READ_FORMATS))}, got {data['format']!r}")
        if data["format"] != FORMAT:
            for key in ("avg_constraint", "history", "formulation", "terminal", "keep_in", "keep_in_sensing_range", "node_prediction_growth", "energy"):
                if key in data:
                    raise InputError(key, f"not part of {data['format']!r} (it came with {FORMAT!r})")
        # An instance is one UAV's whole knowledge of one step: every field of the format
        # is required (docs/instances.md, "Required fields"); only additions are optional.
        uavs = _list_of_objects(data["uavs"], "uavs", {"state", "S", "margin", "weight", "prev_speed"}, {"state", "S", "margin"})
        nodes = _list_of_objects(data["nodes"], "nodes", {"trajectory", "margin", "schedule"}, {"trajectory", "margin"})
        params = ModelParams.from_dict(data["params"], complete=True)
        states = [_numbers(u["state"], f"uavs[{h}].state", (5,)) for h, u in enumerate(uavs)]
        S = [_number(u["S"], f"uavs[{h}].S") for h, u in enumerate(uavs)]
        umargin = [_number(u["margin"], f"uavs[{h}].margin") for h, u in enumerate(uavs)]
        weights = None
        if any("weight" in u for u in uavs):
            if not all("weight" in u for u in uavs):
                raise InputError("uavs[].weight", "give a weight for every UAV or for none")
            weights = [_number(u["weight"], f"uavs[{h}].weight") for h, u in enumerate(uavs)]
        prev_speeds = None
        if any("prev_speed" in u for u in uavs):  # optional per UAV: a UAV without one is unknown
            prev_speeds = [_number(u["prev_speed"], f"uavs[{h}].prev_speed") if "prev_speed" in u else math.nan for h, u in enumerate(uavs)]
        energy = None
        if "energy" in data:
            if not isinstance(data["energy"], dict):
                raise InputError("energy", f"must be an object, got {type(data['energy']).__name__}")
            energy = load_table(EnergyParams, data["energy"], "energy")
        traj = [_numbers(nd["trajectory"], f"nodes[{j}].trajectory", (params.L + 1, 3)) for j, nd in enumerate(nodes)]
        nmargin = [_number(nd["margin"], f"nodes[{j}].margin") for j, nd in enumerate(nodes)]
        schedule = None
        if any("schedule" in nd for nd in nodes):
            schedule = [
                _numbers(nd.get("schedule", [1] * (params.L + 1)), f"nodes[{j}].schedule", (params.L + 1,))
                for j, nd in enumerate(nodes)
            ]
        first_step_safe = data.get("first_step_safe", False)
        if not isinstance(first_step_safe, (bool, str)):
            raise InputError("first_step_safe", f"must be true, false, \"grid\" or \"reachable\", got {first_step_safe!r}")
        first_step_safe = FirstStepMode.of(first_step_safe)
        meta = data.get("meta", {})
        if not isinstance(meta, dict):
            raise InputError("meta", f"must be an object, got {type(meta).__name__}")
        history = None
        if "history" in data:
            entries = data["history"]
            if not isinstance(entries, list):
                raise InputError("history", f"must be a list of flown instants, got {type(entries).__name__}")
            if entries:
                _list_of_objects(entries, "history", HISTORY_KEYS, HISTORY_KEYS)
            history = AvgHistory.from_list(entries, len(uavs), len(nodes), _numbers)
        return cls(
            params=params,
            planner=data["planner"],
            uav_states=np.array(states),
            uav_S=np.array(S),
            uav_margins=np.array(umargin),
            node_trajectories=np.array(traj),
            node_margins=np.array(nmargin),
            schedule=None if schedule is None else np.array(schedule),
            weights=None if weights is None else np.array(weights),
            meta=meta,
            first_step_safe=first_step_safe,
            no_fly=zones_from_list(data.get("no_fly", [])),
            # the choices as written; __post_init__ converts them, naming a bad one
            avg_constraint=data.get("avg_constraint", AvgConstraint.HORIZON.value),
            history=history,
            formulation=data.get("formulation", Formulation.PAPER.value),
            terminal=data.get("terminal", TerminalSet.NONE.value),
            keep_in=areas_from_list(data.get("keep_in", [])),
            keep_in_sensing_range=data.get("keep_in_sensing_range"),
            node_prediction_growth=_number(data.get("node_prediction_growth", 0.0), "node_prediction_growth"),
            prev_speeds=None if prev_speeds is None else np.array(prev_speeds),
            energy=energy,
        )

    def save(self, path: str | Path) -> None:
        """Write the instance as JSON (atomically: temporary file, then rename)."""
        from covert_nmpc.io_utils import atomic_write_text

        atomic_write_text(Path(path), json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> "PlanningInstance":
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as err:
            raise InputError(str(path), f"cannot read instance file: {err.strerror}") from None
        except UnicodeDecodeError as err:
            raise InputError(str(path), f"damaged instance file (not UTF-8 text: {err.reason} at byte {err.start})") from None
        if not text.strip():
            raise InputError(str(path), "the instance file is empty")
        try:
            # NaN and +-Infinity (not JSON, but Python writes them) are read as floats so
            # that the field checks below reject them with the name of the field.
            data = json.loads(text, parse_constant=float)
        except json.JSONDecodeError as err:
            raise InputError(str(path), f"damaged instance file (not valid JSON: {err})") from None
        return cls.from_dict(data)


def _list_of_objects(value: Any, name: str, allowed: AbstractSet[str], required: AbstractSet[str]) -> list[dict]:
    if not isinstance(value, list) or not value:
        raise InputError(name, "must be a non-empty list")
    for k, item in enumerate(value):
        if not isinstance(item, dict):
            raise InputError(f"{name}[{k}]", f"must be an object, got {type(item).__name__}")
        for key in item:
            if key not in allowed:
                raise InputError(f"{name}[{k}].{key}", f"unknown key (known: {', '.join(sorted(allowed))})")
        for key in required:
            if key not in item:
                raise InputError(f"{name}[{k}].{key}", "missing")
    return value


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(name, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise InputError(name, f"must be finite, got {value!r}")
    return float(value)


def _numbers(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    def check(v: Any, depth: int, path: str) -> None:
        if depth == len(shape):
            _number(v, path)
            return
        if not isinstance(v, list):
            raise InputError(path, f"must be a list, got {type(v).__name__}")
        if len(v) != shape[depth]:
            raise InputError(path, f"must have {shape[depth]} entries, got {len(v)}")
        for k, item in enumerate(v):
            check(item, depth + 1, f"{path}[{k}]")

    check(value, 0, name)
    return np.array(value, dtype=float)
