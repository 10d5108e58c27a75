"""Why steps of a closed loop were infeasible (docs/closed_loop.md, docs/model.md section 14).

Reads a run directory written with ``covert-nmpc run ... --dump-instances`` and, for
every UAV-slot whose plan was ``infeasible``, names the causes from the plan the UAV
flew (the fallback's, on its own instance): each violated constraint and whose row it is
(the planner's own, another UAV's, a pair with the planner or of two others), and
whether a UAV's estimated altitude at t_k already lay outside its band as the instance's
formulation writes it (then no plan can exist). With ``nominal=True`` it also solves each
such step with tree-exact and all margins 0: a step feasible then was infeasible only
through the error margins.

    python -m comparisons.experiments.infeasible_causes RUN_DIR [RUN_DIR ...] [--nominal]
"""

from __future__ import annotations

import argparse
import collections
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covert_nmpc.model import PlanningInstance, score_plan
from covert_nmpc.model.formulation import own_safety_margins
from covert_nmpc.model.specs import Scope
from covert_nmpc.sim.log import SimLog
from covert_nmpc.solve import solve_instance

#: The tag of a start outside the band (no plan can exist), per whose row it is.
START_OUTSIDE = "start outside its altitude band"
#: The tag of a step that tree-exact solves with all margins 0.
NOMINAL_FEASIBLE = "feasible with zero margins"


def whose(instance: PlanningInstance, spec, index: tuple[int, ...]) -> str:
    """``own``, ``other``, ``with planner``, ``two others`` or ``team`` for a violated row."""
    if spec.scope is Scope.PER_UAV:
        return "own" if index[0] == instance.planner else "other"
    if spec.scope is Scope.PER_PAIR:
        return "with planner" if instance.planner in index[:2] else "two others"
    if spec.scope is Scope.PLANNER:
        return "own"
    return "team"


def step_causes(instance: PlanningInstance, controls: np.ndarray) -> frozenset[str]:
    """Tags of one infeasible step: ``"<constraint>, <whose>"`` for every violated row of
    the plan flown, and ``START_OUTSIDE + ", own|other"`` for UAVs whose estimated
    altitude at t_k lies outside their band (:func:`own_safety_margins`)."""
    tags = {f"{v.constraint.name}, {whose(instance, v.constraint, v.index)}" for v in score_plan(instance, controls).violations}
    p = instance.params
    D = own_safety_margins(instance)
    for h, z in enumerate(instance.uav_states[:, 2]):
        if not p.Z_min + D[h] <= z <= p.Z_max - D[h]:
            tags.add(f"{START_OUTSIDE}, {'own' if h == instance.planner else 'other'}")
    return frozenset(tags)


@dataclass(frozen=True)
class RunCauses:
    run: str
    uav_slots: int
    infeasible: int
    counts: dict[str, int]  #: steps carrying each tag (a step may carry several)

    def lines(self) -> list[str]:
        out = [f"{self.run}: {self.infeasible} of {self.uav_slots} UAV-slots infeasible"]
        out += [f"  {tag}: {n}" for tag, n in sorted(self.counts.items())]
        return out


def run_causes(run_dir: Path, nominal: bool = False) -> RunCauses:
    """Count the causes of every infeasible step of a run directory with ``instances/``."""
    log = SimLog.load(run_dir / "log.npz")
    names = log.meta["status_names"]
    counts: collections.Counter[str] = collections.Counter()
    infeasible = 0
    for k in range(log.slots_done):
        for i in range(log.status.shape[1]):
            if names[log.status[k, i]] != "infeasible":
                continue
            infeasible += 1
            instance = PlanningInstance.load(run_dir / "instances" / f"slot{k:04d}_uav{i}.json")
            ids = list(instance.meta.get("uav_ids", range(instance.n_uavs)))
            tags = set(step_causes(instance, log.plans[k, i, ids]))
            if nominal:
                if solve_instance(instance.nominal(), "tree-exact").result.status.value != "infeasible":
                    tags.add(NOMINAL_FEASIBLE)
            counts.update(tags)
    alive = int(np.sum(log.alive[: log.slots_done]))
    return RunCauses(run_dir.name, alive, infeasible, dict(counts))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m comparisons.experiments.infeasible_causes", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories written with --dump-instances")
    parser.add_argument("--nominal", action="store_true", help="also solve each infeasible step with all margins 0 (tree-exact)")
    parser.add_argument("--json", action="store_true", help="one JSON object per run instead of text")
    args = parser.parse_args(argv)
    for run in args.runs:
        causes = run_causes(run, args.nominal)
        print(json.dumps(causes.__dict__) if args.json else "\n".join(causes.lines()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
