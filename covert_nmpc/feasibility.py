"""The closed-form feasibility check of a scenario before flight (docs/model.md section 9).

Refusals are certain infeasibilities (no plan can exist); warnings flag conditions
that make infeasible steps likely but do not prove them.

* SNR reachability. UAV h can be no closer to a ground node than its lowest allowed
  altitude, Z_min + D_ih under (17). So the best any team can do for node j, as
  planned by UAV i, is sum_h f(Z_min + 2 D_ih + E_ij) (the robust distance (18) adds
  D_ih + E_ij once more). Below C there is no feasible plan at all.
* The altitude band Z_min + D_ih <= Z_max - D_ih must be non-empty.
* The initial true state must satisfy (2) and (8).
* Warning: the average-distance thresholds (12)/(20) against the range at which N
  UAVs at equal distance reach C.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from covert_nmpc.config.scenario import MAX_DISTANCE, ConstraintMode, Scenario
from covert_nmpc.errors import InfeasibleScenarioError
from covert_nmpc.model import range_for_threshold, snr
from covert_nmpc.model.params import linear_to_db


@dataclass(frozen=True)
class FeasibilityReport:
    refusals: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    facts: list[str] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return not self.refusals

    def text(self) -> str:
        lines = [f"  {f}" for f in self.facts]
        lines += [f"  REFUSED: {r}" for r in self.refusals]
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    def raise_if_refused(self, name: str) -> None:
        if self.refusals:
            raise InfeasibleScenarioError(name, "cannot be feasible: " + "; ".join(self.refusals))


def check_scenario(s: Scenario) -> FeasibilityReport:
    p = s.model
    n, m = s.n_uavs, s.n_nodes
    robust = s.planner.constraints is ConstraintMode.ROBUST
    D = s.uav_bounds() if robust else np.zeros((n, n))
    E = s.node_bounds() if robust else np.zeros((n, m))
    refusals: list[str] = []
    warnings: list[str] = []
    d1 = range_for_threshold(1, p)
    dn = range_for_threshold(n, p)
    facts = [
        f"link budget P*P0/sigma0^2 = {linear_to_db(p.link_gain):.1f} dB (a = {p.a:g})",
        f"C = {p.C_db:g} dB is reached within {d1:.1f} m by one UAV, {dn:.1f} m by {n} UAVs at equal range",
        f"constraints: {s.planner.constraints.value}",
    ]
    if dn < p.Z_min:
        refusals.append(f"C = {p.C_db:g} dB needs d <= {dn:.1f} m with {n} UAVs, but Z_min = {p.Z_min:g} m (model.C_db, model.Z_min, model.P0_db)")
    else:
        for i in range(n):
            for j in range(m):
                with np.errstate(over="ignore"):
                    best = float(np.sum(snr(p.Z_min + 2 * D[i] + E[i, j], p)))
                if best < p.C:
                    refusals.append(
                        f"UAV {i + 1} cannot plan node {j + 1}: even with every UAV at its lowest robust altitude the "
                        f"robust combined SNR is {linear_to_db(best):.1f} dB < C = {p.C_db:g} dB (model.C_db, estimation.uav_bounds, estimation.node_bounds)"
                    )
    for i in range(n):
        worst = float(np.max(D[i]))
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
    for h, u in enumerate(s.uavs):
        z = u.state[2]
        if not p.Z_min <= z <= p.Z_max:
            refusals.append(f"UAV {h + 1} starts at z = {z:g} m (uavs[{h}].state), outside [{p.Z_min:g}, {p.Z_max:g}] m")
    for h in range(n):
        for g in range(h + 1, n):
            sep = float(np.linalg.norm(states[h, :3] - states[g, :3]))
            if sep < p.S0:
                refusals.append(f"UAVs {h + 1} and {g + 1} start {sep:.1f} m apart (uavs[].state), closer than S_0 = {p.S0:g} m (model.S0)")
    for h, u in enumerate(s.uavs):
        for i in range(n):
            need = u.S + float(np.max(D[i, h] + E[i]))
            if need > dn:
                warnings.append(
                    f"UAV {h + 1} must average >= {need:.1f} m from the nodes (as planned by UAV {i + 1}), beyond the "
                    f"{dn:.1f} m at which {n} UAVs at equal range reach C"
                )
    return FeasibilityReport(refusals, warnings, facts)
