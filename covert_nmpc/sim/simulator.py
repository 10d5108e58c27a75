"""The decentralised closed-loop simulator (S1-S4 of section III-A, every UAV alone).

Each slot, each UAV i builds its own planning instance from its own estimates (S1),
calls its own planner (S2-S3) and applies only its own first command (S4). The truth
advances with the shared step; constraints are judged on the true positions
(:mod:`covert_nmpc.sim.metrics`). Nothing is shared between the UAVs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

import covert_nmpc
from covert_nmpc.config.faults import TargetKind
from covert_nmpc.config.scenario import Scenario, scenario_to_toml
from covert_nmpc.interrupts import surfacing_interrupts
from covert_nmpc.model import ControlGrid, PlanningInstance, step
from covert_nmpc.planners import PlannerContext, PlanStatus, make_planner
from covert_nmpc.planners.base import PlanResult, SearchOutcome, finish_plan
from covert_nmpc.planners.random_planner import draw_in_band
from covert_nmpc.model.history import AvgConstraint
from covert_nmpc.sim.estimation import make_estimator
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.memory import WindowMemory
from covert_nmpc.world.nodes import GroundNodes
from covert_nmpc.world.roads import Road


@dataclass(frozen=True)
class SlotRecord:
    """Passed to the per-slot callback (progress bars, shadow comparisons)."""

    slot: int
    instances: list[PlanningInstance]
    results: list[PlanResult]
    planners: list[int] = field(default_factory=list)  #: team index of the UAV behind each entry
    #: each entry's instance predicted :attr:`Simulation.predict_horizon` slots ahead (its
    #: first slots are ``instances``; :meth:`~covert_nmpc.model.PlanningInstance.cut`)
    predicted: list[PlanningInstance] = field(default_factory=list)


def build_world(scenario: Scenario) -> GroundNodes:
    roads = {r.name: Road(r) for r in scenario.roads}
    return GroundNodes(scenario.nodes, roads, scenario.model.tau)


class Simulation:
    """One closed-loop run of a scenario with the backend its planner table names."""

    def __init__(self, scenario: Scenario, dump_dir: Path | None = None, predict_horizon: int | None = None) -> None:
        self.scenario = scenario
        self.dump_dir = dump_dir
        #: the model parameters of the planning instances: L is the flown backend's horizon
        self.params = scenario.planning_params
        #: every UAV's predictions reach this many slots ahead (a shadow lane may plan
        #: further than the flown backend: :attr:`SlotRecord.predicted`)
        self.predict_horizon = max(self.params.L, predict_horizon or 0)
        self.world = build_world(scenario)
        seed = scenario.run.seed
        n = scenario.n_uavs
        self.estimators = [make_estimator(scenario, i, np.random.default_rng([seed, 1, i])) for i in range(n)]
        self.planners = [
            make_planner(
                scenario.planner.backend,
                PlannerContext(uav=i, seed=seed, fallback_weights=scenario.planner.fallback),
                scenario.planner.options,
            )
            for i in range(n)
        ]
        self._previous: dict[int, tuple[list[int], np.ndarray]] = {}
        #: the rogue fault's commands, one stream per UAV (drawn only while it is rogue,
        #: so that no other stream changes when the fault is turned on)
        self.rogue_rngs = [np.random.default_rng([seed, 4, i]) for i in range(n)]
        rolling = scenario.avg_rule is AvgConstraint.ROLLING
        #: per UAV, the flown instants its rolling windows reach back to (None: horizon rule)
        self.memories = [WindowMemory(scenario.model.W - 1, scenario.n_nodes) for _ in range(n)] if rolling else None
        #: the log of the run under way (:meth:`run`), None before
        self.log: SimLog | None = None

    def _meta(self) -> dict:
        s = self.scenario
        rogue = s.fault_schedule.rogue_spans()
        return ({"rogue": rogue} if rogue else {}) | {
            "scenario": s.run.name,
            "backend": s.planner.backend,
            "constraints": s.planner.constraints.value,
            "estimation": s.estimation.mode.value,
            "seed": s.run.seed,
            "slots": s.run.slots,
            "n_uavs": s.n_uavs,
            "n_nodes": s.n_nodes,
            "horizon": self.params.L,
            "L": self.params.L,
            "uav_names": s.uav_names,
            "node_names": s.node_names,
            "status_names": [st.value for st in PlanStatus],
            "params": s.model.to_dict(),
            "uav_S": [u.S for u in s.uavs],
            "no_fly": [z.to_dict() for z in s.no_fly],
            "energy": s.energy.to_dict(),
            "keep_in": [a.to_dict() for a in s.keep_in],
            "sensing_range": s.estimation.sensing_range,
            "keep_in_sensing_range": s.keep_in_sensing_range,
            "scenario_toml": scenario_to_toml(s),
            "version": covert_nmpc.__version__,
            "partial": True,
            "slots_done": 0,
        }

    def instance_for(self, uav: int, slot: int, estimate, schedule: np.ndarray | None) -> PlanningInstance:
        """UAV ``uav``'s planning instance: the UAVs it knows, in team order
        (``meta["uav_ids"]`` maps instance indices back to the team), over
        :attr:`predict_horizon` slots (the flown backend plans its first
        ``params.L``: :meth:`~covert_nmpc.model.PlanningInstance.cut`)."""
        s = self.scenario
        ids = np.flatnonzero(estimate.uav_known)
        history = None if self.memories is None else self.memories[uav].history(slot, ids)
        weights = None
        if any(u.weight is not None for u in s.uavs):
            weights = np.array([u.weight if u.weight is not None else 1.0 / u.S for u in s.uavs])[ids]
        return PlanningInstance(
            params=replace(self.params, L=self.predict_horizon),
            planner=int(np.flatnonzero(ids == uav)[0]),
            uav_states=estimate.uav_states[ids],
            uav_S=np.array([u.S for u in s.uavs])[ids],
            uav_margins=estimate.uav_margins[ids],
            node_trajectories=estimate.node_trajectories,
            node_margins=estimate.node_margins,
            schedule=schedule,
            weights=weights,
            meta={
                "scenario": s.run.name,
                "slot": slot,
                "seed": s.run.seed,
                "backend": s.planner.backend,
                "uav_ids": [int(h) for h in ids],
            },
            first_step_safe=s.first_step_mode,
            no_fly=s.no_fly,
            keep_in=s.keep_in,
            keep_in_sensing_range=s.keep_in_sensing_range,
            avg_constraint=s.avg_rule,
            history=history,
            formulation=s.formulation,
            terminal=s.terminal,
            node_prediction_growth=estimate.node_prediction_growth,
            **self._energy_fields(uav, slot, ids),
        )

    def _energy_fields(self, uav: int, slot: int, ids: np.ndarray) -> dict:
        """With the energy term on (``[energy] weight`` > 0): the constants and each known
        UAV's previous command speed, the planner's own exactly (what it flew last slot),
        the others' as its own last plan predicted their first command (NaN where it has
        none); off: nothing, so the instance is the paper's."""
        energy = self.scenario.energy
        if not energy.in_objective:
            return {}
        speeds = np.full(ids.size, np.nan)
        previous = self._previous.get(uav)
        if previous is not None:
            planned = dict(zip(previous[0], previous[1][:, 0, 0]))
            speeds = np.array([planned.get(int(h), np.nan) for h in ids])
        if slot > 0 and self.log is not None and np.isfinite(self.log.commands[slot - 1, uav, 0]):
            speeds[int(np.flatnonzero(ids == uav)[0])] = self.log.commands[slot - 1, uav, 0]
        return {"energy": energy, "prev_speeds": speeds}

    def new_log(self) -> SimLog:
        """An empty log of this run, for :meth:`run` to fill."""
        s = self.scenario
        return SimLog.empty(self._meta(), s.run.slots, s.n_uavs, s.n_nodes, self.params.L)

    def run(self, on_slot: Callable[[SlotRecord], None] | None = None, log: SimLog | None = None) -> SimLog:
        """Fly the whole scenario. ``on_slot`` is called after every slot.

        The log (``log``, else a :meth:`new_log`) is filled in place as the run goes
        (``meta["slots_done"]``), so a caller that catches an interruption
        (KeyboardInterrupt, raised from inside any backend) can still save the slots
        already flown.
        """
        s = self.scenario
        p = s.model
        faults = s.fault_schedule
        n, m, L, slots = s.n_uavs, s.n_nodes, self.predict_horizon, s.run.slots
        log = log if log is not None else self.new_log()
        self.log = log
        true = np.array([u.state for u in s.uavs], dtype=float)
        alive = np.ones(n, dtype=bool)
        log.t[:] = np.arange(slots + 1) * p.tau
        log.uav_states[0] = true
        log.node_positions[:] = self.world.positions(log.t).transpose(1, 0, 2)
        log.transmitting[:] = self.world.schedule(np.arange(slots + 1)).T
        if self.dump_dir is not None:
            self.dump_dir.mkdir(parents=True, exist_ok=True)
        for k in range(slots):
            alive &= np.array([not faults.dropped(h, k) for h in range(n)])
            log.alive[k] = alive
            t_future = (k + np.arange(L + 1)) * p.tau
            node_future = self.world.positions(t_future)  # (M, L+1, 3)
            schedule = self.world.schedule(k + np.arange(L + 1)) if self.world.has_schedule else None
            commands = np.full((n, 3), np.nan)
            instances, predictions, results, planners = [], [], [], []
            for i in np.flatnonzero(alive).tolist():
                uav_visible = alive & np.array([faults.sees(i, TargetKind.UAV, h, k) for h in range(n)])
                node_visible = np.array([faults.sees(i, TargetKind.NODE, j, k) for j in range(m)])
                estimate = self.estimators[i].estimate(k, true, node_future, uav_visible, node_visible)
                if self.memories is not None:
                    self.memories[i].record(k, estimate)
                predicted = self.instance_for(i, k, estimate, schedule)
                instance = predicted.cut(self.params.L)
                started = time.perf_counter()
                result = self._plan_safely(i, k, instance, started)
                elapsed = time.perf_counter() - started + faults.extra_seconds(i, k)
                result = self._enforce_budget(i, instance, result, elapsed)
                commands[i] = result.controls[instance.planner, 0]
                if faults.rogue(i, k):  # flies the random rule instead of its plan; the others are not told
                    commands[i] = self._rogue_command(i, true[i])
                self._record(log, k, i, instance, result, elapsed)
                self._previous[i] = (instance.meta["uav_ids"], result.controls)
                if self.dump_dir is not None:
                    instance.save(self.dump_dir / f"slot{k:04d}_uav{i}.json")  # both from 0, like the log
                instances.append(instance)
                predictions.append(predicted)
                results.append(result)
                planners.append(int(i))
            log.commands[k] = commands
            moved = step(true, np.where(alive[:, None], commands, [p.V_max, 0.0, 0.0]), p.tau, p.g)
            true = np.where(alive[:, None], moved, true)  # a UAV that left stays where it was (and is not judged)
            log.uav_states[k + 1] = true
            log.alive[k + 1] = alive & np.array([not faults.dropped(h, k + 1) for h in range(n)])
            log.meta["slots_done"] = k + 1
            if on_slot is not None:
                on_slot(SlotRecord(k, instances, results, planners, predictions))
        log.meta["partial"] = False
        return log

    def _rogue_command(self, i: int, state: np.ndarray) -> np.ndarray:
        """UAV i's command as a rogue: the random baseline's rule kept in the band, from its true state."""
        grid = ControlGrid(self.scenario.model)
        chosen, _ = draw_in_band(state[None, :], self.scenario.model, grid, self.rogue_rngs[i])
        return grid.commands[chosen[0]]

    def _shifted_previous(self, i: int, instance: PlanningInstance) -> np.ndarray | None:
        """UAV i's previous plan moved on by one slot (last command held), if it planned
        for the same UAVs: the natural fallback when there is no time to plan."""
        previous = self._previous.get(i)
        if previous is None or previous[0] != instance.meta["uav_ids"]:
            return None
        controls = previous[1]
        return np.concatenate([controls[:, 1:], controls[:, -1:]], axis=1)

    def _enforce_budget(self, i: int, instance: PlanningInstance, result: PlanResult, elapsed: float) -> PlanResult:
        budget = self.scenario.run.plan_time_budget
        if budget is None or elapsed <= budget:
            return result
        over = SearchOutcome.failed(f"planning took {elapsed:.3g} s, over the budget of {budget:g} s", self._shifted_previous(i, instance))
        return finish_plan(instance, over, time.perf_counter(), self.scenario.planner.fallback)

    def _plan_safely(self, i: int, k: int, instance: PlanningInstance, started: float) -> PlanResult:
        """Call UAV i's backend; an exception inside it is caught here, at the backend
        boundary, and the UAV flies the shared fallback (status ``failed``). Ctrl-C is
        not an exception of the backend: it ends the run as KeyboardInterrupt, even if
        the backend (or a solver library in it) caught it."""
        try:
            if self.scenario.fault_schedule.solver_error(i, k):
                raise RuntimeError("injected solver error (fault solver_error)")
            with surfacing_interrupts():
                return self.planners[i].plan(instance)
        except Exception as err:  # a backend bug must not end the mission
            raised = SearchOutcome.failed(f"backend raised {type(err).__name__}: {err}", self._shifted_previous(i, instance))
            return finish_plan(instance, raised, started, self.scenario.planner.fallback)

    @staticmethod
    def _record(log: SimLog, k: int, i: int, instance: PlanningInstance, result: PlanResult, elapsed: float) -> None:
        ids = instance.meta["uav_ids"]
        log.est_uav_states[k, i, ids] = instance.uav_states
        log.est_node_trajectories[k, i] = instance.node_trajectories
        log.uav_margins[k, i, ids] = instance.uav_margins
        log.node_margins[k, i] = instance.node_margins
        log.plans[k, i, ids] = result.controls
        if result.sequences is not None:
            log.sequences[k, i, ids] = result.sequences
        log.status[k, i] = result.status.code
        log.objective[k, i] = result.objective
        log.solve_time[k, i] = elapsed
        log.fallback[k, i] = result.fallback
        log.total_violation[k, i] = result.total_violation
        log.given_up[k, i] = 0 if result.given_up is None else result.given_up.code
        log.message[k, i] = result.message
