"""Why steps of a closed loop were infeasible (docs/closed_loop.md, docs/model.md section 14).

Reads a run directory written with ``covert-nmpc run ... --dump-instances`` and, for
every UAV-slot whose plan was ``infeasible``, names the causes from the plan the UAV
flew (the fallback's, on its own instance): each violated constraint and whose row it is
(the planner's own, another UAV's, a pair with the planner or of two others), and
whether a UAV's estimated altitude at t_k already lay outside its band as the instance's
formulation writes it (then no plan can exist). With ``nominal=True`` it also solves each
such step with tree-exact and all margins 0: a step feasible then was infeasible only
through the error margins. :func:`shifted_snr` follows the SNR (18) from a feasible step
to the infeasible one after it: the previous plan shifted by one slot, judged with the
previous estimates and with the new ones.

    python -m comparisons.experiments.infeasible_causes RUN_DIR [RUN_DIR ...] [--nominal] [--shifted]
"""

from __future__ import annotations

import argparse
import collections
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covert_nmpc.model import PlanningInstance, constraint_margins, score_plan
from covert_nmpc.model.formulation import own_safety_margins
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.model.specs import SNR, Scope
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


@dataclass(frozen=True)
class ShiftedSnr:
    """The SNR (18) of the previous plan shifted by one slot, at the step after a feasible
    one that is infeasible: its smallest margins (dB) at the instant t_k+1."""

    slot: int
    uav: int
    planned: float  #: at l = 2 of the previous plan, with the previous estimates (>= 0: it was feasible)
    new_estimates: float  #: at l = 1 of the shifted plan, with the new estimates
    old_estimates: float  #: the same with the previous prediction of the other UAVs and the nodes
    miss_m: float  #: largest distance between the previous prediction of another UAV and its true position


def shifted_snr(run_dir: Path) -> list[ShiftedSnr]:
    """For every infeasible step k of a UAV whose step k-1 was not infeasible: the SNR of
    its plan of k-1 shifted by one slot (the last command held), with the estimates of
    k-1 and of k. Equal margins with the old estimates and a break with the new ones
    mean the step was lost to the new estimates, not to the plan."""
    log = SimLog.load(run_dir / "log.npz")
    names = np.array(log.meta["status_names"])[log.status]
    out = []
    for k in range(1, log.slots_done):
        for i in range(log.status.shape[1]):
            if names[k, i] != "infeasible" or names[k - 1, i] == "infeasible":
                continue
            before = PlanningInstance.load(run_dir / "instances" / f"slot{k - 1:04d}_uav{i}.json")
            now = PlanningInstance.load(run_dir / "instances" / f"slot{k:04d}_uav{i}.json")
            ids = list(now.meta.get("uav_ids", range(now.n_uavs)))
            if list(before.meta.get("uav_ids", ids)) != ids:
                continue
            plan = log.plans[k - 1, i, ids]
            shifted = np.concatenate([plan[:, 1:], plan[:, -1:]], axis=1)
            planned_tracks = plan_tracks(before, plan)
            predicted = planned_tracks[:, 1].copy()
            predicted[now.planner] = now.uav_states[now.planner]  # its own state it knows
            nodes = np.concatenate([before.node_trajectories[:, 1:], before.node_trajectories[:, -1:]], axis=1)
            old = now.replace(uav_states=predicted, node_trajectories=nodes)

            def first(instance: PlanningInstance, controls: np.ndarray, col: int) -> float:
                return float(np.min(constraint_margins(plan_tracks(instance, controls), instance)[SNR][:, col]))

            miss = float(np.max(np.linalg.norm(predicted[:, :3] - log.uav_states[k][ids, :3], axis=1)))
            out.append(ShiftedSnr(k, i, first(before, plan, 1), first(now, shifted, 0), first(old, shifted, 0), miss))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m comparisons.experiments.infeasible_causes", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories written with --dump-instances")
    parser.add_argument("--nominal", action="store_true", help="also solve each infeasible step with all margins 0 (tree-exact)")
    parser.add_argument("--shifted", action="store_true", help="also follow the SNR of the previous plan, shifted, into each infeasible step")
    parser.add_argument("--json", action="store_true", help="one JSON object per run instead of text")
    args = parser.parse_args(argv)
    for run in args.runs:
        causes = run_causes(run, args.nominal)
        shifted = shifted_snr(run) if args.shifted else []
        if args.json:
            print(json.dumps({**causes.__dict__, "shifted_snr": [row.__dict__ for row in shifted]}))
            continue
        print("\n".join(causes.lines()))
        if shifted:
            print("  previous plan shifted, smallest SNR margin at t_k+1 (dB): planned | new estimates | old estimates | miss of the others (m)")
            for row in shifted:
                print(f"  slot {row.slot} UAV {row.uav}: {row.planned:.2f} | {row.new_estimates:.2f} | {row.old_estimates:.2f} | {row.miss_m:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
