"""The NMPC and the tree seeding each other at long horizons (issue 12, item 3):
``python -m comparisons.benchmarks.bench_seeding [--quick]``.

Prints, as Markdown tables:

1. **NMPC -> tree.** The planning steps of a closed loop flown by ``nmpc`` at L = 10
   (the preset cases, preset seeds): each step's plan, cut to L_t = 4 and 5 slots and
   projected onto the grid (:mod:`covert_nmpc.nmpc.seeding`), as tree-exact's first
   incumbent on the same step over L_t slots. Per case and L_t: how often the projected
   seed is feasible and its J against the grid optimum (median), nodes + leaves and
   plan time with and without the seed (medians over steps and repeats, the two
   interleaved in the same process; nodes also summed), their ratios, and a check that the answer is the same (status, J and plan). Then the same on generated
   tight steps (coverage near the link limit, UAVs close together) seeded by a cold
   NMPC at L = 10, at L_t = 4.
2. **tree -> NMPC.** The preset cases flown in closed loop at L = 10 by ``nmpc`` and by
   ``hybrid`` with ``tree_horizon = 3``: mode ``tree-then-nmpc`` (the tree's L = 3
   optimum, the NMPC part's shifted previous plan as its tail, replaces the NMPC's
   warm start) and ``both`` (the NMPC from its warm start, and again from the tree's
   optimum with that NMPC plan's tail: an extra start). Disguise per UAV per node per
   slot, truth violations, infeasible UAV-slots, median and p95 plan time.
"""

from __future__ import annotations

import argparse
import statistics
from dataclasses import dataclass, replace

import numpy as np

from comparisons.benchmarks.bench_nmpc import ms, table
from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.config.tables import table_of
from comparisons.experiments.paper_like import paper_like_instance
from covert_nmpc.model import ControlGrid, ModelParams, PlanningInstance, score_plan
from covert_nmpc.nmpc.backend import NmpcPlanner
from covert_nmpc.planners import PlannerContext
from covert_nmpc.nmpc.hybrid import HybridMode, HybridOptions
from covert_nmpc.nmpc.seeding import cut_plan, short_instance
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation, SlotRecord
from tree_search import TreeExactOptions, solve_exact

CASES = ("paper-case1", "paper-case2", "paper-case3")
#: The NMPC's horizon, and the tree's horizons it seeds.
LONG = 10
TREE_HORIZONS = (4, 5)
#: The tree's memory limit here (GiB) and its longest horizon per N (see tree_rows): on
#: the preset cases N = 2 never builds a pair table (0.1 GiB at L = 5); the tight steps
#: build them all (N = 2 at L = 5 would need 28 GiB).
MEMORY_LIMIT_GIB = 100.0
CASE_MAX_HORIZON = {3: 4}
TIGHT_MAX_HORIZON = {2: 4, 3: 4}
#: The tree's horizon that seeds the NMPC.
SEED_HORIZON = 3


def nmpc_steps(case: str, slots: int) -> list[tuple[PlanningInstance, np.ndarray]]:
    """The planning steps of ``case`` flown by nmpc at L = LONG, with each step's plan
    (the steps whose plan is feasible)."""
    scenario = load_scenario(case).with_backend("nmpc").with_horizon(LONG).with_run(slots=slots)
    steps: list[tuple[PlanningInstance, np.ndarray]] = []

    def keep(record: SlotRecord) -> None:
        steps.extend((inst, r.controls) for inst, r in zip(record.instances, record.results) if r.status.ok)

    Simulation(scenario).run(on_slot=keep)
    return steps


def tight_steps(n_uavs: int, count: int) -> list[tuple[PlanningInstance, np.ndarray]]:
    """Generated tight steps at L = LONG (as :func:`~comparisons.experiments.paper_like.tight_instance`:
    coverage near the link limit, UAVs close together; M = 2, W = 3), each with the plan of
    a cold NMPC (the steps whose plan is feasible)."""
    params = ModelParams(L=LONG, avg_window=3)
    steps = []
    for k in range(count):
        inst = paper_like_instance(np.random.default_rng([20261216, n_uavs, k]), n_uavs, 2, params, radius=(270.0, 330.0), arc=0.45 * n_uavs, spread=70.0)
        result = NmpcPlanner(PlannerContext()).plan(inst)
        if result.status.ok:
            steps.append((inst, result.controls))
    return steps


@dataclass(frozen=True)
class TreeRun:
    nodes: int  #: nodes + leaves, the work the node budget counts
    time_s: float
    seeded: bool


def tree_rows(
    case: str, steps: list[tuple[PlanningInstance, np.ndarray]], horizons: tuple[int, ...], repeats: int, max_horizon: dict[int, int]
) -> list[list[str]]:
    # the memory estimate bounds pair tables of all (K^L)^2 sequence pairs; where a pair
    # can collide they are built (paper-case3, N = 3, L = 5: 3.4 GiB arrays, > 20 s a
    # step), so only the horizons of ``max_horizon`` (per N) are run
    options = TreeExactOptions(max_nodes=None, memory_limit_gib=MEMORY_LIMIT_GIB)
    rows = []
    for Lt in horizons:
        if not steps:
            rows.append([case, "-", str(Lt), "0", *["-"] * 11])
            continue
        if Lt > max_horizon.get(steps[0][0].n_uavs, Lt):
            rows.append([case, str(steps[0][0].n_uavs), str(Lt), str(len(steps)), *["-"] * 10, "left out: pair tables of several GiB"])
            continue
        cold: list[TreeRun] = []
        warm: list[TreeRun] = []
        seeded = same = failed = 0
        quality = []  # J of the seed's projection / the grid optimum, where it is feasible
        for instance, plan in steps:
            short = short_instance(instance, Lt)
            seed = cut_plan(plan, Lt)
            grid = ControlGrid(short.params)
            projected = score_plan(short, grid.controls(grid.project(seed)))
            for _ in range(repeats):  # interleaved: the same load on both
                a = solve_exact(short, None, options)
                if "nodes" not in a.stats:  # refused or out of memory: no search to compare
                    break
                b = solve_exact(short, seed, options)
                cold.append(TreeRun(int(a.stats["nodes"] + a.stats["leaves"]), a.solve_time_s, False))
                warm.append(TreeRun(int(b.stats["nodes"] + b.stats["leaves"]), b.solve_time_s, bool(b.stats.get("incumbent_seeded", 0.0))))
            if "nodes" not in a.stats:
                failed += 1
                continue
            seeded += warm[-1].seeded
            if warm[-1].seeded and a.objective > 0:
                quality.append(projected.objective / a.objective)
            same += a.status == b.status and a.objective == b.objective and np.array_equal(a.controls, b.controls)
        if not cold:
            rows.append([case, str(steps[0][0].n_uavs), str(Lt), f"0 ({failed} beyond memory)", *["-"] * 11])
            continue
        n0, n1 = statistics.median(r.nodes for r in cold), statistics.median(r.nodes for r in warm)
        t0, t1 = statistics.median(r.time_s for r in cold), statistics.median(r.time_s for r in warm)
        total = sum(r.nodes for r in warm) / sum(r.nodes for r in cold)
        seeded_nodes = [(c.nodes, w.nodes) for c, w in zip(cold, warm) if w.seeded]
        ratio_seeded = statistics.median(w / c for c, w in seeded_nodes) if seeded_nodes else float("nan")
        q = f"{statistics.median(quality):.2f}" if quality else "-"
        rows.append([
            case, str(instance.n_uavs), str(Lt), str(len(steps) - failed) + (f" ({failed} beyond memory)" if failed else ""), f"{seeded}/{len(steps) - failed}", q, f"{n0:.0f}", f"{n1:.0f}", f"{n1 / n0:.2f}", f"{total:.2f}",
            f"{ratio_seeded:.2f}", ms(t0), ms(t1), f"{t1 / t0:.2f}", f"{same}/{len(steps) - failed}",
        ])
    return rows


def fly(case: str, backend: str, options: object | None, slots: int | None) -> list[str]:
    scenario = load_scenario(case).with_backend(backend)
    if options is not None:
        others = {**scenario.planner.other_options, backend: table_of(options)}
        scenario = replace(scenario, planner=replace(scenario.planner, options=options, other_options=others))
    scenario = scenario.with_horizon(LONG)
    if slots is not None:
        scenario = scenario.with_run(slots=slots)
    m = compute_metrics(Simulation(scenario).run())
    violations = sum(c.violations or 0 for c in m.truth.values())
    return [f"{m.disguise_mean_per_uav_per_node_per_slot:.2f}", str(violations), f"{m.plans.infeasible} of {m.plans.uav_slots}", ms(m.solve_time.median_s), ms(m.solve_time.p95_s)]


def loop_rows(cases: tuple[str, ...], slots: int | None) -> list[list[str]]:
    lanes = [
        ("nmpc", "nmpc", None),
        (f"hybrid tree-then-nmpc, tree_horizon {SEED_HORIZON}", "hybrid", HybridOptions(mode=HybridMode.TREE_THEN_NMPC, tree_horizon=SEED_HORIZON)),
        (f"hybrid both, tree_horizon {SEED_HORIZON}", "hybrid", HybridOptions(mode=HybridMode.BOTH, tree_horizon=SEED_HORIZON)),
    ]
    return [[case, label, *fly(case, backend, options, slots)] for case in cases for label, backend, options in lanes]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10 slots, one case per table, 1 repeat")
    parser.add_argument("--slots", type=int, default=None, help="slots of the closed loops (default: 30 for table 1, the preset's 90 for table 2)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats of each tree search (table 1)")
    parser.add_argument("--tight", type=int, default=8, help="generated tight steps per N (table 1)")
    parser.add_argument("--only", choices=("tree", "loop"), default=None, help="print one table only")
    args = parser.parse_args(argv)
    cases = CASES[2:] if args.quick else CASES
    repeats = 1 if args.quick else args.repeats
    if args.only != "loop":
        slots = 10 if args.quick else (args.slots or 30)
        print(f"## NMPC -> tree: nmpc's L = {LONG} plan as tree-exact's incumbent at L_t = {', '.join(map(str, TREE_HORIZONS))} "
              f"({slots} slots of each case, {repeats} repeats)\n")
        rows = [row for case in cases for row in tree_rows(case, nmpc_steps(case, slots), TREE_HORIZONS, repeats, CASE_MAX_HORIZON)]
        count = 3 if args.quick else args.tight
        for n in (2, 3):  # one repeat: their time is the pair tables, built alike every time
            rows += tree_rows(f"tight N = {n}, M = 2", tight_steps(n, count), TREE_HORIZONS[:1], 1, TIGHT_MAX_HORIZON)
        print(table(["case", "N", "L_t", "steps", "seed feasible", "seed J / optimum", "nodes unseeded", "nodes seeded", "ratio", "ratio of sums", "ratio where seeded",
                     "ms unseeded", "ms seeded", "ratio", "same answer"], rows))
        print()
    if args.only != "tree":
        slots = 10 if args.quick else args.slots
        print(f"## tree -> NMPC: closed loop at L = {LONG} ({slots or 'preset'} slots, preset seeds, robust)\n")
        print(table(["case", "planner", "disguise", "truth violations", "infeasible UAV-slots", "median ms", "p95 ms"], loop_rows(cases, slots)))


if __name__ == "__main__":
    main()
