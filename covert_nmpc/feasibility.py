"""The closed-form feasibility check of a scenario before flight (docs/model.md section 9).

Refusals are certain infeasibilities (no plan can exist); warnings flag conditions
that make infeasible steps likely but do not prove them.

* SNR reachability. UAV h can be no closer to a ground node than its lowest allowed
  altitude, Z_min + D_ih under (17). So the best any team can do for node j, as
  planned by UAV i, is sum_h f(Z_min + 2 D_ih + E_ij) (the robust distance (18) adds
  D_ih + E_ij once more). Below C there is no feasible plan at all. In the consistent
  formulation (docs/model.md section 14) the other UAVs' lowest altitude is Z_min - D_ih,
  so their best term is f(Z_min + E_ij).
* The altitude band Z_min + D_ih <= Z_max - D_ih must be non-empty (in the consistent
  formulation only the planner's own band counts, which is never empty).
* The initial true state must satisfy every constraint that can be judged on it
  (:meth:`~covert_nmpc.model.specs.ConstraintSpec.start_refusals`: the altitude band
  (2), the separation (8), the no-fly zones).
* Warning: the average-distance thresholds (12)/(20) against the range at which N
  UAVs at equal distance reach C.
* Memory of the scenario's backend (:mod:`covert_nmpc.planners.budget`): its estimate
  for N, M, L and K is always reported; beyond the backend's ``memory_limit_gib`` the
  scenario is refused (a run would be refused before its first slot, so ``check``
  says so too); above half of it, a warning.

A reason that holds for several UAVs or nodes is reported once, naming them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from covert_nmpc.config.scenario import MAX_DISTANCE, ConstraintMode, Scenario
from covert_nmpc.config.tables import load_table
from covert_nmpc.errors import InfeasibleScenarioError, InputError
from covert_nmpc.model import PlanningInstance, range_for_threshold, snr
from covert_nmpc.model.formulation import signs
from covert_nmpc.model.specs import active_constraints
from covert_nmpc.model.params import linear_to_db
from covert_nmpc.planners.budget import ProblemSize, ResourceLimits, format_bytes, limit_field, over_limit
from covert_nmpc.model.history import AvgConstraint
from covert_nmpc.planners.horizon import first_step_of, planning_params
from covert_nmpc.planners.registry import backend_names, get_backend
from covert_nmpc.sim.sensing import Camera, node_error_bound
from covert_nmpc.sim.truth import truth


@dataclass(frozen=True)
class FeasibilityReport:
    """``refusals``: certain infeasibilities; ``over_budget``: the backend refuses the
    problem, its memory estimate beyond its limit or a rule its solver cannot hold
    (:func:`solver_refusal`): the option's field and the one-line reason."""

    refusals: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    facts: list[str] = field(default_factory=list)
    over_budget: tuple[str, str] | None = None

    @property
    def feasible(self) -> bool:
        return not self.refusals and self.over_budget is None

    def text(self) -> str:
        lines = [f"  {f}" for f in self.facts]
        lines += [f"  REFUSED: {r}" for r in self.refusals]
        if self.over_budget is not None:
            lines.append(f"  REFUSED: {self.over_budget[1]}")
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    def raise_if_refused(self, name: str) -> None:
        if self.refusals:
            raise InfeasibleScenarioError(name, "cannot be feasible: " + "; ".join(self.refusals))
        if self.over_budget is not None:
            raise InputError(*self.over_budget)


def _numbers(items: list[int]) -> str:
    """1-based indices as "1", "1 and 2" or "1, 2 and 3"."""
    names = [str(i + 1) for i in items]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _budget(s: Scenario, facts: list[str], warnings: list[str]) -> tuple[str, str] | None:
    """The backend's memory estimate: a fact, a warning above half the limit, the
    refusal beyond it."""
    spec = get_backend(s.planner.backend)
    size = ProblemSize.of(s.planning_params, s.n_uavs, s.n_nodes, bool(s.first_step_mode))
    estimate = spec.work_estimate(size, s.planner.options)
    if estimate is None:
        return None
    limits = ResourceLimits.from_options(s.planner.options if s.planner.options is not None else spec.options_type())
    facts.append(f"memory: {estimate.describe()}; limit {format_bytes(limits.memory_bytes)}")
    reason = over_limit(estimate, limits)
    if reason is not None:
        return limit_field(estimate, limits), reason
    if estimate.bytes > limits.memory_bytes / 2:
        warnings.append(
            f"{spec.name} may need {format_bytes(estimate.bytes)} per plan ({estimate.dominant}), more than half its "
            f"memory limit of {format_bytes(limits.memory_bytes)} ({limits.where(spec.name)})"
        )
    return None


def start_instance(s: Scenario) -> PlanningInstance:
    """The true initial state as a zero-margin planning instance (the nodes' true
    positions over the first horizon), for the constraints' start checks."""
    from covert_nmpc.sim.simulator import build_world

    p = s.model
    world = build_world(s)
    nodes = world.positions(np.arange(p.L + 1) * p.tau).transpose(1, 0, 2)  # (L+1, M, 3)
    schedule = world.schedule(np.arange(p.L + 1)).T if world.has_schedule else np.ones((p.L + 1, s.n_nodes))
    states = np.repeat(np.array([u.state for u in s.uavs], dtype=float)[None], p.L + 1, axis=0)  # only l = 0 is read
    return truth(p, states, nodes, schedule, np.array([u.S for u in s.uavs]), s.no_fly, s.keep_in).instance


def check_scenario(s: Scenario) -> FeasibilityReport:
    p = s.model
    n, m = s.n_uavs, s.n_nodes
    robust = s.planner.constraints is ConstraintMode.ROBUST
    D = s.uav_bounds() if robust else np.zeros((n, n))
    E = s.node_bounds() if robust else np.zeros((n, m))
    if robust:
        # with a camera model the smallest margin is that of a fix straight above the node at
        # Z_min, and the first planned instant adds one slot of prediction growth
        camera = Camera.of(s.estimation)
        E = np.array([camera.closest_node_margins(E[i], p.Z_min) for i in range(n)]) + s.estimation.prediction_growth
    refusals: list[str] = []
    warnings: list[str] = []
    d1 = range_for_threshold(1, p)
    dn = range_for_threshold(n, p)
    facts = [
        f"link budget P*P0/sigma0^2 = {linear_to_db(p.link_gain):.1f} dB (a = {p.a:g})",
        f"C = {p.C_db:g} dB is reached within {d1:.1f} m by one UAV, {dn:.1f} m by {n} UAVs at equal range",
        f"constraints: {s.planner.constraints.value}",
    ]
    facts += camera_facts(s)
    if dn < p.Z_min:
        refusals.append(f"C = {p.C_db:g} dB needs d <= {dn:.1f} m with {n} UAVs, but Z_min = {p.Z_min:g} m (model.C_db, model.Z_min, model.P0_db)")
    else:
        short = []  # per planning UAV i: the nodes it cannot plan and the best SNR among them
        for i in range(n):
            lowest = p.Z_min + signs(s.formulation, n, i) * D[i]  # the lowest altitude (17) allows UAV h, as i plans
            with np.errstate(over="ignore"):
                best = np.array([float(np.sum(snr(lowest + D[i] + E[i, j], p))) for j in range(m)])
            nodes = [int(j) for j in np.flatnonzero(best < p.C)]
            if nodes:
                short.append(f"UAV {i + 1} for node{'s' if len(nodes) > 1 else ''} {_numbers(nodes)} (at best {linear_to_db(float(np.max(best[nodes]))):.1f} dB)")
        if short:
            refusals.append(
                f"even with every UAV at its lowest robust altitude the robust combined SNR stays below C = {p.C_db:g} dB as planned by "
                + "; ".join(short) + " (model.C_db, estimation.uav_bounds, estimation.node_bounds)"
            )
    for i in range(n):
        worst = float(np.max(signs(s.formulation, n, i) * D[i]))  # the consistent formulation loosens the others' bands
        if p.Z_min + worst > p.Z_max - worst:
            refusals.append(
                f"UAV {i + 1}: robust altitude band [{p.Z_min + worst:g}, {p.Z_max - worst:g}] m is empty "
                f"(model.Z_min = {p.Z_min:g}, model.Z_max = {p.Z_max:g}, largest estimation.uav_bounds {worst:g} m)"
            )
    states = np.array([u.state for u in s.uavs])
    reach = float(np.max(np.abs(states[:, :3]))) + p.V_max * p.tau * s.run.slots
    if reach > MAX_DISTANCE:
        refusals.append(
            f"the UAVs could fly {reach:.3g} m from the origin in {s.run.slots} slots (model.V_max = {p.V_max:g} m/s, "
            f"model.tau = {p.tau:g} s, scenario.slots), beyond the supported {MAX_DISTANCE:g} m"
        )
    start = start_instance(s)
    for spec in active_constraints(start):
        refusals += spec.start_refusals(start)
    far = []  # per UAV h: the largest average distance it must keep, as planned by any UAV
    for h, u in enumerate(s.uavs):
        needs = np.array([u.S + signs(s.formulation, n, i)[h] * float(np.max(D[i, h] + E[i])) for i in range(n)])
        if np.any(needs > dn):
            far.append(f"UAV {h + 1} >= {float(np.max(needs)):.1f} m")
    if far:
        warnings.append(
            f"average distance from the nodes (uavs[].S plus the robust margins) beyond the {dn:.1f} m at which {n} UAVs at "
            f"equal range reach C: " + ", ".join(far)
        )
    over_budget = _budget(s, facts, warnings) or solver_refusal(s)
    return FeasibilityReport(refusals, warnings, facts, over_budget)


def camera_facts(s: Scenario) -> list[str]:
    """What the camera model of ``[estimation]`` makes of the node fixes (none without one)."""
    est = s.estimation
    out = []
    if est.pointing_error is not None:
        z = 0.5 * (s.model.Z_min + s.model.Z_max)
        far = est.sensing_range or 1000.0
        at = float(np.max(node_error_bound(np.array(s.node_bounds()[0]), est.pointing_error, far, z)))
        out.append(
            f"camera: pointing error {est.pointing_error * 1e3:g} mrad; a node fix errs by up to {at:.0f} m "
            f"at {far:g} m slant range from {z:g} m up (estimation.node_bounds + rho d^2 / z, UAV 1's bounds)"
        )
    if est.sensing_range is not None or est.uav_sensing_range is not None:
        ranges = [f"{name} {getattr(est, name):g} m" for name in ("sensing_range", "uav_sensing_range") if getattr(est, name) is not None]
        out.append("sensing ranges: " + ", ".join(ranges) + "; farther objects are not measured")
    if est.prediction_growth:
        out.append(f"node margins grow by {est.prediction_growth:g} m per slot ahead (predictor: {est.predictor.value})")
    return out


def solver_refusal(s: Scenario) -> tuple[str, str] | None:
    """(field, reason) when the flown backend's NLP solver cannot hold what its plans must
    keep: fatrop's stage-wise NLP has no rows spanning stages, so no rolling window of
    (12), which a plan keeps under ``avg_constraint = "rolling"`` or when it is longer
    than W (docs/model.md section 5). Read from the options' ``solver`` (the NMPC's) or
    ``nmpc.solver`` (the hybrid's NMPC part), so any backend with such a part is judged."""
    options, key = s.planner.options, "solver.name"
    solver = getattr(options, "solver", None)
    if solver is None and getattr(options, "nmpc", None) is not None:
        solver, key = getattr(options.nmpc, "solver", None), "nmpc.solver.name"
    if getattr(getattr(solver, "name", None), "value", None) != "fatrop" or s.avg_rule is not AvgConstraint.ROLLING:
        return None
    why = ('[planner] avg_constraint = "rolling"' if s.planner.avg_constraint is AvgConstraint.ROLLING
           else f"its plans of {s.horizon} slots are longer than W = {s.model.W} and keep the rolling windows (docs/model.md section 5)")
    return (
        f"planner.{s.planner.backend}.{key}",
        f"fatrop cannot hold the rolling windows of the average distance (12), rows that span stages, and this flight keeps them: {why}; "
        "use solver ipopt, or a horizon of at most W with the horizon rule",
    )


def other_backends_memory(s: Scenario) -> str:
    """One line: the memory estimate of every other backend for the scenario's size
    (with the options the scenario gives it, else its defaults), marked where it is
    beyond the limit, so that a change of ``--backend`` holds no surprise. Each at the
    horizon it would fly (its ``horizon`` option, else ``[model] L``)."""
    parts = []
    for name in backend_names():
        if name == s.planner.backend:
            continue
        spec = get_backend(name)
        table = s.planner.other_options.get(name)
        options = load_table(spec.options_type, table, f"planner.{name}") if table else spec.options_type()
        size = ProblemSize.of(planning_params(s.model, options), s.n_uavs, s.n_nodes, bool(first_step_of(options, s.planner.first_step_safe)))
        estimate = spec.work_estimate(size, options)
        if estimate is None:
            continue
        refused = over_limit(estimate, ResourceLimits.from_options(options)) is not None
        parts.append(f"{name} {format_bytes(estimate.bytes)}{' (refused)' if refused else ''}")
    return "memory of the other backends per plan: " + ", ".join(parts)
