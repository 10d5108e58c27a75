"""Benchmark of the NMPC backend (issue 4): ``python -m comparisons.bench_nmpc [--quick]``.

Prints, as Markdown tables:

1. closed-loop slots (emulated without the simulator: the first command of every
   UAV's plan advances the states with the shared step, the nodes move on with a
   slowly turning velocity, and the planner warm-starts from its previous plan):
   build time, solve time median and p95 (wall clock, and CPU time of this
   process), NLP iterations, convergence and success rates, and the exact J
   against ``tree-exact`` on the same slot instances (L = 3 only: at L >= 10 the
   grid has 9^L sequences per UAV, beyond the exact search), for N in {2, 3, 5, 8},
   M in {2, 5}, L in {3, 10, 20} and the target N = 8, M = 4, L = 10;
2. smoothed |x| against the sign-fixing iteration on the same instances;
3. fatrop against IPOPT on the same instances (same answers? speed ratio);
4. multi-start: how often extra seeds change the answer, and what they gain;
5. the hybrid with the exact tree search against a best-known optimum (L = 3).

Instances come from ``comparisons.bench_tree.paper_like_instance`` with fixed
seeds. Times are wall-clock unless marked CPU; the machine load is printed.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, replace

import numpy as np

from comparisons.bench_tree import paper_like_instance
from covert_nmpc.model import ModelParams, PlanningInstance, step
from covert_nmpc.nmpc import NmpcOptions, NmpcPlanner
from covert_nmpc.planners import PlannerContext, PlanResult
from tree_search.backends import solve_exact
from tree_search.options import TreeExactOptions

#: tree-exact budget per slot instance in the comparison (nodes of branch and bound)
TREE_OPTIONS = TreeExactOptions(max_nodes=2_000_000, time_limit_s=20.0)


@dataclass(frozen=True)
class Slot:
    """What one closed-loop slot measured."""

    wall_s: float
    cpu_s: float
    iterations: float
    converged: bool
    ok: bool
    objective: float
    build_s: float


def advance(instance: PlanningInstance, result: PlanResult, rng: np.random.Generator) -> PlanningInstance:
    """The next slot's instance: every UAV applies its first command (shared step), every
    node moves one slot on its prediction and turns its velocity by up to 0.1 rad."""
    p = instance.params
    states = step(instance.uav_states, result.controls[:, 0], p.tau, p.g)
    traj = instance.node_trajectories
    vel = traj[:, 1, :2] - traj[:, 0, :2]
    turn = rng.uniform(-0.1, 0.1, size=len(vel))
    c, s = np.cos(turn), np.sin(turn)
    vel = np.stack([c * vel[:, 0] - s * vel[:, 1], s * vel[:, 0] + c * vel[:, 1]], axis=-1)
    new = np.zeros_like(traj)
    new[..., :2] = traj[:, 1, None, :2] + vel[:, None, :] * np.arange(p.L + 1)[None, :, None]
    return instance.replace(uav_states=states, node_trajectories=new)


def timed_plan(planner, instance: PlanningInstance, seed: np.ndarray | None = None) -> tuple[PlanResult, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    result = planner.plan(instance, seed)
    return result, time.perf_counter() - wall, time.process_time() - cpu


def record(result: PlanResult, wall: float, cpu: float) -> Slot:
    s = result.stats
    return Slot(wall, cpu, s.get("nlp_iterations", 0.0), s.get("nlp_converged", 0.0) > 0, result.status.ok, result.objective, s.get("build_time_s", 0.0))


def closed_loop(planner: NmpcPlanner, instance: PlanningInstance, slots: int, rng: np.random.Generator) -> tuple[list[Slot], list[PlanningInstance], list[np.ndarray]]:
    """Run ``slots`` warm-started slots; returns the records, the slot instances and the plans."""
    records, instances, plans = [], [], []
    for _ in range(slots):
        result, wall, cpu = timed_plan(planner, instance)
        records.append(record(result, wall, cpu))
        instances.append(instance)
        plans.append(result.controls)
        instance = advance(instance, result, rng)
    return records, instances, plans


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def ms(x: float) -> str:
    return f"{x * 1e3:.1f}"


# -- 1. closed loop -------------------------------------------------------------------
FULL_SHAPES = [(n, m, L) for n in (2, 3, 5, 8) for m in (2, 5) for L in (3, 10, 20)] + [(8, 4, 10)]
QUICK_SHAPES = [(2, 2, 3), (3, 2, 3), (3, 5, 3), (3, 2, 10), (8, 4, 10)]


def start_instance(n: int, m: int, L: int, seed: int) -> PlanningInstance:
    return paper_like_instance(np.random.default_rng([n, m, L, seed]), n, m, ModelParams(L=L))


def tree_comparison(instances: list[PlanningInstance], results: list[Slot]) -> tuple[list[float], int]:
    """J_nmpc / J_tree per slot where both are feasible, and the slots tree-exact proves infeasible."""
    ratios, proved_infeasible = [], 0
    for inst, rec in zip(instances, results):
        tree = solve_exact(inst, options=TREE_OPTIONS)
        if tree.status.ok and rec.ok:
            ratios.append(rec.objective / tree.objective)
        proved_infeasible += tree.status.value == "infeasible" and tree.stats.get("complete", 0.0) == 1.0
    return ratios, proved_infeasible


def closed_loop_table(cases: list[tuple[tuple[int, int, int], str, NmpcOptions]], slots: int, seeds: int) -> str:
    """One row per (shape, options label, options)."""
    rows = []
    for (n, m, L), label, opts in cases:
        recs, builds, ratios, proved = [], [], [], 0
        for seed in range(seeds):
            planner = NmpcPlanner(PlannerContext(), opts)
            run, instances, _ = closed_loop(planner, start_instance(n, m, L, seed), slots, np.random.default_rng(seed))
            builds.append(run[0].build_s)
            recs += run[1:]  # the first slot also builds the NLP and runs the fallback rule
            if L == 3:
                r, p = tree_comparison(instances[1:], run[1:])
                ratios += r
                proved += p
        wall = np.array([r.wall_s for r in recs])
        cpu = np.array([r.cpu_s for r in recs])
        conv = np.mean([r.converged for r in recs])
        ok = np.mean([r.ok for r in recs])
        vs_tree = f"{np.median(ratios):.4f} / {np.min(ratios):.4f}" if ratios else "n/a (9^L sequences)"
        rows.append(
            [f"{n}", f"{m}", f"{L}", label, f"{np.median(builds):.2f}", ms(np.median(wall)), ms(np.percentile(wall, 95)), ms(np.median(cpu)),
             f"{np.median([r.iterations for r in recs]):.0f}", f"{100 * conv:.1f}", f"{100 * ok:.1f}", str(proved) if L == 3 else "-", vs_tree]
        )
    header = ["N", "M", "L", "options", "build s", "median ms", "p95 ms", "CPU median ms", "iters", "converged %", "feasible %", "tree: infeasible slots", "J / J_tree median / min"]
    return table(header, rows)


# -- 2.-4. variants on fixed slot instances --------------------------------------------
def fixed_set(shape: tuple[int, int, int], slots: int, seeds: int) -> list[tuple[PlanningInstance, np.ndarray]]:
    """Slot instances of reference closed loops (default options), each with the shifted
    previous plan as its start: the same inputs for every variant."""
    from covert_nmpc.nmpc.warm_start import into_box, shifted

    pairs = []
    for seed in range(seeds):
        reference = NmpcPlanner(PlannerContext(), NmpcOptions(time_budget_s=None))  # no budget: reproducible under load
        _, instances, plans = closed_loop(reference, start_instance(*shape, seed), slots, np.random.default_rng(seed))
        pairs += [(inst, into_box(inst, shifted(prev))) for inst, prev in zip(instances[1:], plans[:-1])]
    return pairs


def run_variant(options: NmpcOptions, pairs, seeded: bool = True) -> tuple[list[Slot], float]:
    """Plan every pair (from its start if ``seeded``, else cold); returns records and build time."""
    planner = NmpcPlanner(PlannerContext(), replace(options, warm_start=False))
    build = planner.plan(*pairs[0]).stats.get("build_time_s", 0.0)
    out = []
    for inst, start in pairs:
        result, wall, cpu = timed_plan(planner, inst, start if seeded else None)
        out.append(record(result, wall, cpu))
    return out, build


def variants_table(variants: dict[str, NmpcOptions], sets: dict[str, list], seeded: bool = True) -> str:
    """Per set and variant: iterations, CPU time, convergence, mean exact J, and the answers
    against the first variant (same within 1e-6 relative / better / worse)."""
    rows = []
    for set_name, pairs in sets.items():
        base = None
        for name, options in variants.items():
            recs, build = run_variant(options, pairs, seeded)
            J = np.array([r.objective if r.ok else np.nan for r in recs])
            cpu = np.median([r.cpu_s for r in recs])
            if base is None:
                base, base_cpu, cmp = J, cpu, "reference"
            else:
                both = np.isfinite(J) & np.isfinite(base)
                rel = (J[both] - base[both]) / np.abs(base[both])
                cmp = f"{np.sum(np.abs(rel) <= 1e-6)} / {np.sum(rel > 1e-6)} / {np.sum(rel < -1e-6)} (max {100 * np.max(np.abs(rel), initial=0):.2f} %)"
            rows.append(
                [set_name, name, str(len(pairs)), f"{build:.2f}", f"{np.median([r.iterations for r in recs]):.0f}", ms(cpu), f"{base_cpu / cpu:.2f}",
                 f"{100 * np.mean([r.converged for r in recs]):.1f}", f"{np.nanmean(J):.4f}", cmp]
            )
    header = ["instances", "variant", "n", "build s", "iters (all solves)", "CPU median ms", "speed vs first", "converged %", "mean exact J", "same / better / worse than first"]
    return table(header, rows)


# -- 5. hybrid and the best-known optimum (L = 3) -------------------------------------
def best_known(instance: PlanningInstance, tree: PlanResult, others: list[PlanResult]) -> float:
    """The best exact J found by a heavy multi-start: 10 starts (the fallback rule's plan
    or the tree-exact plan, and the 9 constant grid plans), both |x| treatments, and
    the results ``others`` of the backends compared."""
    found = [r.objective for r in [tree, *others] if r.status.ok]
    for mode in ("smooth", "sign-fix"):
        heavy = NmpcPlanner(PlannerContext(), NmpcOptions(abs_mode=mode, n_starts=10, time_budget_s=None, warm_start=False))
        for seed in (None, tree.controls if tree.status.ok else None):
            r = heavy.plan(instance, seed)
            if r.status.ok:
                found.append(r.objective)
    return max(found) if found else float("nan")


def hybrid_table(pairs: list[tuple[int, int]], n_instances: int) -> str:
    from covert_nmpc.nmpc.hybrid import HybridMode, HybridOptions, HybridPlanner

    rows = []
    for n, m in pairs:
        gaps: dict[str, list[float]] = {"tree": [], "nmpc": [], "hybrid": [], "reverse": [], "hybrid10": []}
        never_below, nodes_plain, nodes_inc, t_plain, t_inc = True, 0.0, 0.0, [], []
        for seed in range(n_instances):
            inst = start_instance(n, m, 3, 1000 + seed)
            tree = solve_exact(inst, options=TREE_OPTIONS)
            nmpc = NmpcPlanner(PlannerContext(), NmpcOptions(warm_start=False)).plan(inst)
            hybrid = HybridPlanner(PlannerContext(), HybridOptions(mode=HybridMode.TREE_THEN_NMPC)).plan(inst)
            reverse = HybridPlanner(PlannerContext(), HybridOptions(mode=HybridMode.NMPC_THEN_TREE)).plan(inst)
            hybrid10 = HybridPlanner(PlannerContext(), HybridOptions(nmpc_n_starts=10, nmpc_time_budget_s=None)).plan(inst)
            inc = solve_exact(inst, nmpc.controls if nmpc.status.ok else None, TREE_OPTIONS)
            nodes_plain += tree.stats.get("nodes", 0.0) + tree.stats.get("leaves", 0.0)
            nodes_inc += inc.stats.get("nodes", 0.0) + inc.stats.get("leaves", 0.0)
            t_plain.append(tree.solve_time_s)
            t_inc.append(inc.solve_time_s)
            best = best_known(inst, tree, [nmpc, hybrid, reverse, hybrid10])
            if tree.status.ok:
                never_below &= hybrid.objective >= tree.objective - 1e-12
            for key, r in (("tree", tree), ("nmpc", nmpc), ("hybrid", hybrid), ("reverse", reverse), ("hybrid10", hybrid10)):
                gaps[key].append(100 * (best - r.objective) / best if r.status.ok else np.nan)
        def stat(key: str) -> str:
            g = np.array(gaps[key])
            return f"{np.nanmedian(g):.2f} / {np.nanmax(g):.2f}" + (f" ({np.sum(np.isnan(g))} not ok)" if np.any(np.isnan(g)) else "")
        rows.append(
            [f"{n}x{m}", str(n_instances), stat("tree"), stat("nmpc"), stat("hybrid"), stat("reverse"), stat("hybrid10"), "yes" if never_below else "NO",
             f"{nodes_plain:.0f} / {nodes_inc:.0f}", f"{ms(np.median(t_plain))} / {ms(np.median(t_inc))}"]
        )
    header = ["N x M", "instances", "tree-exact gap % median / max", "nmpc (cold) gap %", "hybrid (tree-then-nmpc) gap %", "hybrid (nmpc-then-tree) gap %",
              "hybrid, nmpc_n_starts=10 gap %",
              "hybrid >= tree-exact always", "tree nodes: plain / with NMPC incumbent", "tree ms: plain / with incumbent"]
    return table(header, rows)


def main(argv: list[str] | None = None) -> None:
    from covert_nmpc.nmpc import AbsMode, NlpSolver

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer shapes, slots and instances")
    args = parser.parse_args(argv)
    quick = args.quick
    shapes = QUICK_SHAPES if quick else FULL_SHAPES
    slots, seeds = (12, 1) if quick else (30, 2)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# NMPC benchmark (load average at start {load:.2f}, {os.cpu_count()} CPUs; times wall-clock unless CPU)\n")
    print(f"## 1. Closed loop, {slots} slots x {seeds} runs per shape, warm-started (first slot excluded)\n")
    cases = [(shape, "default", NmpcOptions()) for shape in shapes] + [((8, 4, 10), "no time budget", NmpcOptions(time_budget_s=None))]
    print(closed_loop_table(cases, slots, seeds) + "\n")
    free = NmpcOptions(time_budget_s=None)  # sections 2-4 compare algorithms, not the load of the machine
    set_shapes = [(3, 2, 3), (3, 2, 10)] + ([] if quick else [(8, 4, 10)])
    sets = {f"{n}x{m} L={L}": fixed_set((n, m, L), 8 if quick else 20, 1 if quick else 2) for n, m, L in set_shapes}
    print("## 2. Smoothed |x| against the sign-fixing iteration (same slot instances, same starts)\n")
    print(variants_table({"smooth (default)": free, "sign-fix, 3 rounds": replace(free, abs_mode=AbsMode.SIGN_FIX),
                          "sign-fix, 6 rounds": replace(free, abs_mode=AbsMode.SIGN_FIX, sign_rounds=6),
                          "smooth, eps_angle 0.003": replace(free, eps_angle=0.003), "smooth, eps_angle 0.03": replace(free, eps_angle=0.03),
                          "smooth, eps 0.1 m": replace(free, eps=0.1)}, sets) + "\n")
    print("## 3. fatrop against IPOPT (same NLP in stage-wise form)\n")
    print(variants_table({"ipopt": free, "fatrop": replace(free, solver=NlpSolver.FATROP)}, sets) + "\n")
    print("## 4. Multi-start: cold starts (fallback rule's plan, then constant grid plans)\n")
    print(variants_table({f"n_starts={k}": replace(free, n_starts=k) for k in (1, 3, 9)}, sets, seeded=False) + "\n")
    print("## 5. Hybrid and NMPC against a best-known optimum (L = 3; gaps in % of the best-known J)\n")
    print(hybrid_table([(2, 2), (3, 2), (3, 5)] if quick else [(2, 2), (3, 2), (2, 5), (3, 5), (5, 2)], 4 if quick else 10) + "\n")


if __name__ == "__main__":
    main()
