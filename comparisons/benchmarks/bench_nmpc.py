"""Benchmark of the NMPC backend: ``python -m comparisons.benchmarks.bench_nmpc [--quick]``.

Prints, as Markdown tables:

1. closed-loop slots (emulated without the simulator: the first command of every
   UAV's plan advances the states with the shared step, the nodes move on with a
   slowly turning velocity, and the planner warm-starts from its previous plan):
   build time, solve time median and p95 (wall clock, and CPU time of this
   process), NLP iterations, convergence over all slots and over the slots with a
   known feasible plan, success rate, mean exact J, and the exact J against
   ``tree-exact`` on the same slot instances (L = 3 only: at L >= 10 the grid has
   9^L sequences per UAV, beyond the exact search), for N in {2, 3, 5, 8}, M in
   {2, 5}, L in {3, 10, 20}, the target N = 8, M = 4, L = 10, and the fast options
   (warm multipliers, compiled functions, fatrop) at N = 3, M = 2;
2. the warm start (multipliers, barrier parameter) and the tolerance, on the same
   slot instances from the same plans and multipliers;
3. smoothed |x| against the sign-fixing iteration on the same instances;
4. IPOPT and fatrop, each with and without compiled functions (``jit``);
5. multi-start: how often extra seeds change the answer, and what they gain;
6. the hybrid variants with the exact tree search against a best-known optimum
   (L = 3), on the earlier instance set and on a held-out one.

``jit`` rows compile the NLP's C code on their first use (seconds to minutes per
shape, cached in the user's cache directory, so a second run does not compile).

Instances come from ``comparisons.experiments.paper_like.paper_like_instance`` with fixed
seeds. Times are wall-clock unless marked CPU; the machine load is printed.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, replace

import numpy as np

from comparisons.experiments.paper_like import paper_like_instance
from covert_nmpc.model import ModelParams, PlanningInstance, step
from covert_nmpc.nmpc import NmpcBuild, NmpcNlp, NmpcOptions, NmpcOrchestration, NmpcPlanner, NmpcSolverOptions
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
    warm: bool = False  #: a solve started from given multipliers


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
    return Slot(
        wall, cpu, s.get("nlp_iterations", 0.0), s.get("nlp_converged", 0.0) > 0, result.status.ok, result.objective, s.get("build_time_s", 0.0), s.get("nlp_warm_solves", 0.0) > 0
    )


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


def tree_comparison(instances: list[PlanningInstance], results: list[Slot]) -> tuple[list[float], list[bool], int]:
    """Per slot where both are feasible J_nmpc / J_tree; per slot whether tree-exact found a
    feasible plan; and the slots tree-exact proves infeasible."""
    ratios, tree_ok, proved_infeasible = [], [], 0
    for inst, rec in zip(instances, results):
        tree = solve_exact(inst, options=TREE_OPTIONS)
        if tree.status.ok and rec.ok:
            ratios.append(rec.objective / tree.objective)
        tree_ok.append(tree.status.ok)
        proved_infeasible += tree.status.value == "infeasible" and tree.stats.get("complete", 0.0) == 1.0
    return ratios, tree_ok, proved_infeasible


def closed_loop_table(cases: list[tuple[tuple[int, int, int], str, NmpcOptions]], slots: int, seeds: int) -> str:
    """One row per (shape, options label, options).

    Convergence is given over all slots and over the slots with a known feasible plan
    (the NMPC's own plan, which includes the fallback rule's plan it checks as a last
    resort, or at L = 3 tree-exact's): a solver cannot converge where no plan exists.
    """
    rows = []
    for (n, m, L), label, opts in cases:
        recs, builds, ratios, known, proved = [], [], [], [], 0
        for seed in range(seeds):
            planner = NmpcPlanner(PlannerContext(), opts)
            run, instances, _ = closed_loop(planner, start_instance(n, m, L, seed), slots, np.random.default_rng(seed))
            builds.append(run[0].build_s)
            recs += run[1:]  # the first slot also builds the NLP and runs the fallback rule
            if L == 3:
                r, tree_ok, p = tree_comparison(instances[1:], run[1:])
                ratios += r
                known += [rec.ok or ok for rec, ok in zip(run[1:], tree_ok)]
                proved += p
            else:
                known += [rec.ok for rec in run[1:]]
        wall = np.array([r.wall_s for r in recs])
        cpu = np.array([r.cpu_s for r in recs])
        conv = np.array([r.converged for r in recs])
        known = np.array(known)
        ok = np.mean([r.ok for r in recs])
        vs_tree = f"{np.median(ratios):.4f} / {np.min(ratios):.4f}" if ratios else "n/a (9^L sequences)"
        mean_J = np.mean([r.objective for r in recs if r.ok]) if ok > 0 else float("nan")
        rows.append(
            [f"{n}", f"{m}", f"{L}", label, f"{np.median(builds):.2f}", ms(np.median(wall)), ms(np.percentile(wall, 95)), ms(np.median(cpu)),
             f"{np.median([r.iterations for r in recs]):.0f}", f"{100 * conv.mean():.1f}", f"{100 * conv[known].mean():.1f} ({np.sum(~known)})" if known.any() else "-",
             f"{100 * ok:.1f}", str(proved) if L == 3 else "-", f"{mean_J:.4f}", vs_tree]
        )
    header = ["N", "M", "L", "options", "build s", "median ms", "p95 ms", "CPU median ms", "iters", "converged % (all slots)",
              "converged % of slots with a known feasible plan (slots without)", "feasible %", "tree: infeasible slots", "mean exact J", "J / J_tree median / min"]
    return table(header, rows)


# -- 2.-4. variants on fixed slot instances --------------------------------------------
def fixed_set(shape: tuple[int, int, int], slots: int, seeds: int) -> list[tuple[PlanningInstance, np.ndarray, object]]:
    """Slot instances of reference closed loops (default options, no time budget), each
    with the reference's previous plan and the multipliers of the solve that found it:
    every variant starts every slot from the same plan (shifted by the planner) and,
    with ``warm_multipliers``, the same multipliers."""
    triples = []
    for seed in range(seeds):
        reference = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(time_budget_s=None)))  # no budget: reproducible under load
        instance, rng, previous = start_instance(*shape, seed), np.random.default_rng(seed), None
        for _ in range(slots):
            result = reference.plan(instance)
            if previous is not None:
                triples.append((instance, *previous))
            previous = (result.controls, reference.last_duals)
            instance = advance(instance, result, rng)
    return triples


def _solver(options: NmpcOptions, **changes: object) -> NmpcOptions:
    """``options`` with the [solver] settings ``changes``."""
    return replace(options, solver=replace(options.solver, **changes))


def _formulation(options: NmpcOptions, **changes: object) -> NmpcOptions:
    """``options`` with the [formulation] settings ``changes``."""
    return replace(options, nlp=replace(options.nlp, **changes))


def run_variant(options: NmpcOptions, triples, seeded: bool = True) -> tuple[list[Slot], float]:
    """Plan every slot from its previous plan (and multipliers) if ``seeded``, else cold
    (the fallback rule's plan); returns the records and the build time."""
    planner = NmpcPlanner(PlannerContext(), replace(options, orchestration=replace(options.orchestration, warm_start=seeded)))
    build = 0.0
    out = []
    for k, (inst, previous, duals) in enumerate(triples):
        planner.reset()
        if seeded:
            planner.remember(previous, duals)
        if k == 0:  # build (and compile) outside the timed plans
            build = planner.plan(inst).stats.get("build_time_s", 0.0)
            planner.reset()
            if seeded:
                planner.remember(previous, duals)
        result, wall, cpu = timed_plan(planner, inst)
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
            warm = np.mean([r.warm for r in recs])
            J = np.array([r.objective if r.ok else np.nan for r in recs])
            cpu = np.median([r.cpu_s for r in recs])
            if base is None:
                base, base_cpu, cmp = J, cpu, "reference"
            else:
                both = np.isfinite(J) & np.isfinite(base)
                rel = (J[both] - base[both]) / np.abs(base[both])
                cmp = f"{np.sum(np.abs(rel) <= 1e-6)} / {np.sum(rel > 1e-6)} / {np.sum(rel < -1e-6)}, mean {100 * np.mean(rel):+.2f} %, worst {100 * np.min(rel, initial=0):+.2f} %"
            rows.append(
                [set_name, name, str(len(pairs)), f"{build:.2f}", f"{np.median([r.iterations for r in recs]):.0f}", ms(cpu), f"{base_cpu / cpu:.2f}",
                 f"{100 * np.mean([r.converged for r in recs]):.1f}", f"{100 * warm:.0f}", f"{np.nanmean(J):.4f}", cmp]
            )
    header = ["instances", "variant", "n", "build s", "iters (all solves)", "CPU median ms", "speed vs first", "converged %", "warm-started %", "mean exact J",
              "same / better / worse than first (rel. 1e-6), worst"]
    return table(header, rows)


# -- 5. hybrid and the best-known optimum (L = 3) -------------------------------------
def best_known(instance: PlanningInstance, tree: PlanResult, others: list[PlanResult]) -> float:
    """The best exact J found by a heavy multi-start: 10 starts (the fallback rule's plan
    or the tree-exact plan, and the 9 constant grid plans), both |x| treatments, and
    the results ``others`` of the backends compared."""
    found = [r.objective for r in [tree, *others] if r.status.ok]
    for mode in ("smooth", "sign-fix"):
        heavy = NmpcPlanner(PlannerContext(), NmpcOptions(nlp=NmpcNlp(abs_mode=mode), orchestration=NmpcOrchestration(n_starts=10, time_budget_s=None, warm_start=False)))
        for seed in (None, tree.controls if tree.status.ok else None):
            r = heavy.plan(instance, seed)
            if r.status.ok:
                found.append(r.objective)
    return max(found) if found else float("nan")


#: hybrid variants of section 6: label -> options (no NMPC time budget: algorithms, not load)
def hybrid_variants() -> dict[str, object]:
    from covert_nmpc.nmpc.hybrid import HybridMode, HybridOptions

    def starts(k: int) -> NmpcOptions:
        return NmpcOptions(orchestration=NmpcOrchestration(time_budget_s=None, n_starts=k))

    free = HybridOptions(nmpc=starts(1))
    return {
        "hybrid (default: tree-then-nmpc)": free,
        "hybrid nmpc-then-tree": replace(free, mode=HybridMode.NMPC_THEN_TREE),
        "hybrid + sign-fix": replace(free, sign_fix=True),
        "hybrid, nmpc n_starts=6": replace(free, nmpc=starts(6)),
        "hybrid, nmpc n_starts=6 + sign-fix": replace(free, nmpc=starts(6), sign_fix=True),
        "hybrid, nmpc n_starts=10 + sign-fix": replace(free, nmpc=starts(10), sign_fix=True),
    }


def hybrid_table(pairs: list[tuple[int, int]], n_instances: int, first_seed: int) -> str:
    """Gaps to the best-known J per backend over every instance of every N x M (L = 3), the
    worst gap per N x M, and the plan time; then tree-exact with and without the NMPC
    plan as its first incumbent."""
    from covert_nmpc.nmpc.hybrid import HybridPlanner

    variants = hybrid_variants()
    labels = ["tree-exact", "nmpc (cold, one start)", *variants]
    gaps = {k: [] for k in labels}
    worst = {k: {} for k in labels}
    cpu = {k: [] for k in labels}
    never_below, nodes_plain, nodes_inc, t_plain, t_inc = True, 0.0, 0.0, [], []
    for n, m in pairs:
        # one planner per backend and N x M, reset between instances (the first instance builds the NLPs)
        planners = {"nmpc (cold, one start)": NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(warm_start=False, time_budget_s=None)))}
        planners.update({label: HybridPlanner(PlannerContext(), options) for label, options in variants.items()})
        for seed in range(n_instances):
            inst = start_instance(n, m, 3, first_seed + seed)
            results = {}
            for label in labels:
                planner = planners.get(label)
                if planner is not None:
                    planner.reset()
                c = time.process_time()
                results[label] = solve_exact(inst, options=TREE_OPTIONS) if planner is None else planner.plan(inst)
                cpu[label].append(time.process_time() - c)
            tree, nmpc = results["tree-exact"], results["nmpc (cold, one start)"]
            inc = solve_exact(inst, nmpc.controls if nmpc.status.ok else None, TREE_OPTIONS)
            nodes_plain += tree.stats.get("nodes", 0.0) + tree.stats.get("leaves", 0.0)
            nodes_inc += inc.stats.get("nodes", 0.0) + inc.stats.get("leaves", 0.0)
            t_plain.append(tree.solve_time_s)
            t_inc.append(inc.solve_time_s)
            best = best_known(inst, tree, [r for k, r in results.items() if k != "tree-exact"])
            for label, r in results.items():
                if label.startswith("hybrid") and tree.status.ok:
                    never_below &= r.objective >= tree.objective - 1e-12
                g = 100 * (best - r.objective) / best if r.status.ok else np.nan
                gaps[label].append(g)
                worst[label][f"{n}x{m}"] = np.nanmax([worst[label].get(f"{n}x{m}", np.nan), g])
    rows = []
    for label in labels:
        g = np.array(gaps[label])
        not_ok = f" ({np.sum(np.isnan(g))} not ok)" if np.any(np.isnan(g)) else ""
        per_shape = ", ".join(f"{k} {v:.2f}" for k, v in worst[label].items())
        rows.append([label, str(len(g)), f"{np.nanmedian(g):.2f} / {np.nanmax(g):.2f}{not_ok}", str(int(np.sum(g > 1.0))), per_shape, ms(np.median(cpu[label]))])
    header = ["backend", "instances", "gap % median / max", "instances > 1 %", "worst gap % per N x M", "CPU ms median"]
    out = table(header, rows)
    out += f"\n\nEvery hybrid >= tree-exact on every instance: {'yes' if never_below else 'NO'}. "
    out += f"Tree-exact nodes plain / with the NMPC plan as first incumbent: {nodes_plain:.0f} / {nodes_inc:.0f}; "
    out += f"median ms {ms(np.median(t_plain))} / {ms(np.median(t_inc))}."
    return out


def parse_shapes(text: str) -> tuple[tuple[int, int, int], ...]:
    """``NxMxL,...`` as shapes (argparse reports a bad one in one line, exit 2)."""
    out = []
    for item in text.split(","):
        parts = item.strip().split("x")
        if len(parts) != 3 or not all(p.isdigit() and int(p) >= 1 for p in parts):
            raise argparse.ArgumentTypeError(f"a shape is NxMxL with positive integers, got {item!r}")
        out.append(tuple(int(p) for p in parts))
    return tuple(out)


def main(argv: list[str] | None = None) -> None:
    from covert_nmpc.nmpc import AbsMode, NlpSolver

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer shapes, slots and instances")
    parser.add_argument("--real-time", action="store_true",
                        help="only section 1 (the closed loop, default options) on --shapes: the plan times against the 1 s slot")
    parser.add_argument("--shapes", type=parse_shapes, default=((3, 2, 10), (8, 4, 10)), help="NxMxL,... of --real-time (default 3x2x10,8x4x10)")
    parser.add_argument("--seeds", type=int, default=3, help="runs per shape of --real-time (default 3)")
    args = parser.parse_args(argv)
    quick = args.quick
    shapes = QUICK_SHAPES if quick else FULL_SHAPES
    slots, seeds = (12, 1) if quick else (30, 2)
    if args.real_time:
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        print(f"# NMPC plan times in the closed loop (load average at start {load:.2f}, {os.cpu_count()} CPUs; {slots} slots x {args.seeds} runs per shape)\n")
        print(closed_loop_table([(shape, "default", NmpcOptions()) for shape in args.shapes], slots, args.seeds))
        return
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# NMPC benchmark (load average at start {load:.2f}, {os.cpu_count()} CPUs; times wall-clock unless CPU)\n")
    print(f"## 1. Closed loop, {slots} slots x {seeds} runs per shape, warm-started (first slot excluded)\n")
    fast = {"warm multipliers": NmpcOptions(solver=NmpcSolverOptions(warm_multipliers=True)), "ipopt + jit": NmpcOptions(build=NmpcBuild(jit=True)),
            "fatrop + jit": NmpcOptions(solver=NmpcSolverOptions(name=NlpSolver.FATROP), build=NmpcBuild(jit=True))}
    cases = [(shape, "default", NmpcOptions()) for shape in shapes]
    cases += [(shape, label, opts) for shape in ((3, 2, 3), (3, 2, 10)) for label, opts in fast.items()]
    cases += [((8, 4, 10), "no time budget", NmpcOptions(orchestration=NmpcOrchestration(time_budget_s=None)))]
    print(closed_loop_table(cases, slots, seeds) + "\n")
    free = NmpcOptions(orchestration=NmpcOrchestration(time_budget_s=None))  # sections 2-5 compare algorithms, not the load of the machine
    set_shapes = [(3, 2, 3), (3, 2, 10)] + ([] if quick else [(8, 4, 10)])
    sets = {f"{n}x{m} L={L}": fixed_set((n, m, L), 8 if quick else 20, 1 if quick else 2) for n, m, L in set_shapes}
    print("## 2. Warm start and tolerance (same slot instances, same starts and multipliers)\n")
    print(variants_table({"default (shifted plan, mu_init 0.1, tol 1e-4)": free, "tol 1e-6 (previous default)": _solver(free, tol=1e-6),
                          "warm multipliers (warm_mu_init 1e-5)": _solver(free, warm_multipliers=True),
                          "warm multipliers, warm_mu_init 1e-3": _solver(free, warm_multipliers=True, warm_mu_init=1e-3),
                          "warm multipliers, warm_bound_push 1e-2": _solver(free, warm_multipliers=True, warm_bound_push=1e-2)}, sets) + "\n")
    print("## 3. Smoothed |x| against the sign-fixing iteration (same slot instances, same starts)\n")
    print(variants_table({"smooth (default)": free, "sign-fix, 3 rounds": _formulation(free, abs_mode=AbsMode.SIGN_FIX),
                          "sign-fix, 6 rounds": _formulation(free, abs_mode=AbsMode.SIGN_FIX, sign_rounds=6),
                          "smooth, eps_angle 0.003": _formulation(free, eps_angle=0.003), "smooth, eps_angle 0.03": _formulation(free, eps_angle=0.03),
                          "smooth, eps 0.1 m": _formulation(free, eps=0.1)}, sets) + "\n")
    print("## 4. Solvers and compiled functions (same NLP; fatrop in stage-wise form; jit compiles once per NLP, cached)\n")
    print(variants_table({"ipopt": free, "ipopt + jit": replace(free, build=NmpcBuild(jit=True)), "fatrop": _solver(free, name=NlpSolver.FATROP),
                          "fatrop + jit": _solver(replace(free, build=NmpcBuild(jit=True)), name=NlpSolver.FATROP)}, sets) + "\n")
    print("## 5. Multi-start: cold starts (fallback rule's plan, then constant grid plans)\n")
    print(variants_table({f"n_starts={k}": replace(free, orchestration=replace(free.orchestration, n_starts=k)) for k in (1, 3, 9)}, sets, seeded=False) + "\n")
    print("## 6. Hybrid and NMPC against a best-known optimum (L = 3; gaps in % of the best-known J)\n")
    pairs, count = ([(2, 2), (3, 2), (3, 5)], 4) if quick else ([(2, 2), (3, 2), (2, 5), (3, 5), (5, 2)], 10)
    print("### Instances 1000+ (the set of the earlier measurements)\n")
    print(hybrid_table(pairs, count, 1000) + "\n")
    print("### Held-out instances 2000+\n")
    print(hybrid_table(pairs, count, 2000) + "\n")

if __name__ == "__main__":
    main()
