"""Benchmark of the tree-search backends: ``python -m comparisons.benchmarks.bench_tree [--quick]``.

Prints, as Markdown tables:

1. plan time (median over instances and repeats) and search nodes of ``tree-exact`` for
   N = 1..4 UAVs and M = 1..8 nodes, L = 3, the paper's grid (K = 9), the shape of the
   paper's Fig. 8;
2. ``tree-exact`` against ``tree-brute`` at N = 2, M = 3 on the same instances in the
   same process (ratio of medians; the answers are checked equal);
3. the candidates surviving each per-UAV pruning stage (and the paper's collision rule);
4. the tight set kept under ``comparisons/data/tight/`` (coverage near the link limit,
   UAVs close together): median and worst time and the statuses.

Instances are generated from fixed seeds (:mod:`comparisons.experiments.paper_like`); the
tight set is read from its JSON files (``--regenerate`` writes them again). Times are
wall-clock medians over repeated runs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Callable

import numpy as np

from comparisons.experiments.paper_like import REFERENCE, REFERENCE_NAMES, TIGHT_DIR, paper_like_instance, tight_set
from covert_nmpc.model import PlanningInstance
from covert_nmpc.planners import PlanResult
from tree_search import TreeExactOptions, solve_brute, solve_exact, solve_paper


def write_reference(names: tuple[str, ...] = REFERENCE_NAMES) -> None:
    """Enumerate the named tight instances fully and keep the answers (JSON)."""
    import json

    from covert_nmpc.io_utils import atomic_write_text
    from tree_search.brute import enumerate_all

    out = {}
    for name in names:
        inst = PlanningInstance.load(TIGHT_DIR / f"{name}.json")
        t0 = time.perf_counter()
        ref = enumerate_all(inst, max_combinations=10**9, chunk_size=1 << 18)
        out[name] = {
            "codes": None if ref.codes is None else [int(c) for c in ref.codes],
            "objective": ref.objective if ref.codes is not None else None,
            "enumeration_s": round(time.perf_counter() - t0, 1),
        }
        print(name, out[name], flush=True)
    atomic_write_text(REFERENCE, json.dumps(out, indent=1))


def timed(solve: Callable[[], PlanResult], repeats: int, cpu: list[float] | None = None) -> tuple[float, PlanResult]:
    """Median wall time of ``repeats`` runs, and the last result; the median CPU time of
    the process is appended to ``cpu`` if given (less sensitive to other load)."""
    times, cpu_times, result = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        result = solve()
        times.append(time.perf_counter() - t0)
        cpu_times.append(time.process_time() - c0)
    if cpu is not None:
        cpu.append(statistics.median(cpu_times))
    return statistics.median(times), result


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _nodes(r: PlanResult) -> float:
    return r.stats.get("nodes", 0.0) + r.stats.get("leaves", 0.0)


def scaling_table(n_range, m_range, n_instances: int, repeats: int) -> str:
    """Median plan time (ms) and median nodes of tree-exact, N x M (paper grid, L = 3)."""
    rows = []
    for n in n_range:
        row = [str(n)]
        for m in m_range:
            times, nodes, infeasible = [], [], 0
            for seed in range(n_instances):
                inst = paper_like_instance(np.random.default_rng([n, m, seed]), n, m)
                t, r = timed(lambda: solve_exact(inst), repeats)
                times.append(t)
                nodes.append(_nodes(r))
                infeasible += not r.status.ok
            cell = f"{statistics.median(times) * 1e3:.1f} ms / {statistics.median(nodes):.0f}"
            row.append(cell + (f" ({infeasible} inf.)" if infeasible else ""))
        rows.append(row)
    return _table(["N \\ M"] + [str(m) for m in m_range], rows)


def paper_setting(n_instances: int, repeats: int) -> str:
    """The two targets of tree-exact: N = 3, M = 2 and N = 4, M = 2 (L = 3, K = 9)."""
    rows = []
    for n, target in ((3, 5.0), (4, 100.0)):
        times, cpu, worst, statuses = [], [], 0.0, {}
        for seed in range(n_instances):
            inst = paper_like_instance(np.random.default_rng([n, 2, seed]), n, 2)
            t, r = timed(lambda: solve_exact(inst), repeats, cpu)
            times.append(t)
            worst = max(worst, t)
            statuses[r.status.value] = statuses.get(r.status.value, 0) + 1
        med = statistics.median(times) * 1e3
        row = [f"N={n}, M=2", f"{med:.2f}", f"{statistics.median(cpu) * 1e3:.2f}", f"{worst * 1e3:.2f}", f"<= {target:g}"]
        rows.append(row + ["met" if med <= target else "missed", str(statuses)])
    return _table(["setting", "median ms", "median CPU ms", "worst ms", "target ms", "", "statuses"], rows)


def exact_vs_brute(n_instances: int, repeats: int) -> str:
    """tree-exact against tree-brute at N = 2, M = 3, L = 3, same instances, same process.

    Besides the whole plans (the target), the joint search alone (S3: tree-exact's
    branch and bound against tree-brute's enumeration, each after its per-UAV tables).
    """
    t_exact, t_brute, c_exact, c_brute, s_exact, s_brute, rows = [], [], [], [], [], [], []
    for seed in range(n_instances):
        inst = paper_like_instance(np.random.default_rng([2, 3, seed]), 2, 3)
        te, re = timed(lambda: solve_exact(inst), repeats, c_exact)
        tb, rb = timed(lambda: solve_brute(inst), max(1, repeats // 3), c_brute)
        same = re.status == rb.status and re.objective == rb.objective and np.array_equal(re.sequences, rb.sequences)
        if not same:
            raise AssertionError(f"seed {seed}: tree-exact {re.status.value} J={re.objective} != tree-brute {rb.status.value} J={rb.objective}")
        t_exact.append(te)
        t_brute.append(tb)
        s_exact.append(re.stats["search_s"])
        s_brute.append(rb.stats["enumeration_s"])
    me, mb = statistics.median(t_exact), statistics.median(t_brute)
    ce, cb = statistics.median(c_exact), statistics.median(c_brute)
    se, sb = statistics.median(s_exact), statistics.median(s_brute)
    rows.append([str(n_instances), f"{me * 1e3:.2f}", f"{mb * 1e3:.1f}", f"{mb / me:.0f}x", f"{cb / ce:.0f}x", f"{se * 1e3:.2f} vs {sb * 1e3:.1f} ms: {sb / se:.0f}x", "yes"])
    header = ["instances", "tree-exact median ms", "tree-brute median ms", "ratio (wall)", "ratio (CPU)", "joint search alone (S3)", "same answers"]
    return _table(header, rows)


def pruning_table(n_instances: int) -> str:
    """Mean candidates per UAV after each stage, paper setting (N = 3, M = 2) and tight set."""
    sets = {
        "paper-like N=3, M=2": [paper_like_instance(np.random.default_rng([3, 2, s]), 3, 2) for s in range(n_instances)],
        "tight set": [inst for _, inst in tight_set()],
    }
    rows = []
    for label, instances in sets.items():
        acc: dict[str, list[float]] = {}
        for inst in instances:
            for result in (solve_exact(inst), solve_paper(inst)):  # paper: no SNR prefilter
                for key, value in result.stats.items():
                    if key.startswith("uav"):
                        acc.setdefault(key.split(".", 1)[1], []).append(value)
        keys = ["after_altitude", "after_avg_distance", "after_snr", "after_collision", "vertices_outside", "collision_vertices_removed"]
        rows.append([label] + [f"{np.mean(acc[k]):.0f}" if k in acc else "-" for k in keys])
    return _table(
        ["instances", "after (17)", "after (20)", "after SNR prefilter (exact)", "after collision rule (paper)", "vertices outside (17)", "vertices removed by the rule"],
        rows,
    )


def tight_table(repeats: int, options: TreeExactOptions) -> str:
    """tree-exact on the tight set: median and worst time, nodes, statuses; tree-paper beside it."""
    rows = []
    times, worst = [], (0.0, "")
    statuses: dict[str, int] = {}
    paper_statuses: dict[str, int] = {}
    paper_worse = 0
    for name, inst in tight_set():
        t, r = timed(lambda: solve_exact(inst, options=options), repeats)
        p = solve_paper(inst)
        times.append(t)
        worst = max(worst, (t, name))
        statuses[r.status.value] = statuses.get(r.status.value, 0) + 1
        paper_statuses[p.status.value] = paper_statuses.get(p.status.value, 0) + 1
        if r.status.ok and (not p.status.ok or p.objective < r.objective):
            paper_worse += 1
        rows.append([name, r.status.value, f"{t * 1e3:.1f}", f"{_nodes(r):.0f}", p.status.value, f"{r.objective:.4f}", f"{p.objective:.4f}"])
    summary = _table(
        ["instances", "median ms", "worst ms (instance)", "tree-exact statuses", "tree-paper statuses", "paper worse or infeasible"],
        [[str(len(times)), f"{statistics.median(times) * 1e3:.1f}", f"{worst[0] * 1e3:.1f} ({worst[1]})", str(statuses), str(paper_statuses), str(paper_worse)]],
    )
    detail = _table(["instance", "exact status", "exact ms", "nodes", "paper status", "exact J", "paper J"], rows)
    return summary + "\n\n" + detail


def ablation_table(repeats: int) -> str:
    """What each exact bound buys on the tight set: nodes, time, unproved instances."""
    variants = {
        "all bounds (default)": TreeExactOptions(),
        "without SNR-aware share bounds": TreeExactOptions(share_bounds=False),
        "with aggregated SNR rows": TreeExactOptions(aggregate_bounds=True),
        "without SNR prefilter": TreeExactOptions(snr_prefilter=False),
    }
    instances = tight_set()
    rows = []
    reference = None
    for label, options in variants.items():
        times, nodes, unproved, answers = [], [], 0, []
        for _, inst in instances:
            t, r = timed(lambda: solve_exact(inst, options=options), repeats)
            times.append(t)
            nodes.append(_nodes(r))
            unproved += r.stats.get("complete", 1.0) == 0.0
            answers.append((r.status.value, r.objective) if r.stats.get("complete", 1.0) else None)
        if reference is None:
            reference = answers
        same = all(a is None or b is None or a == b for a, b in zip(answers, reference))
        rows.append([label, f"{statistics.median(times) * 1e3:.1f}", f"{max(times) * 1e3:.0f}", f"{statistics.median(nodes):.0f}", f"{max(nodes):.0f}", str(unproved), "yes" if same else "NO"])
    return _table(["tree-exact variant", "median ms", "worst ms", "median nodes", "max nodes", "budget hit", "same answers"], rows)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer instances and repeats, N <= 3, M in 1, 2, 4, 8")
    parser.add_argument("--regenerate", action="store_true", help="write the tight instance set again")
    parser.add_argument("--reference", action="store_true", help="recompute the enumeration reference (minutes) and stop")
    args = parser.parse_args(argv)
    if args.regenerate:
        tight_set(regenerate=True)
    if args.reference:
        write_reference()
        return
    n_inst, reps = (3, 3) if args.quick else (8, 7)
    n_range = range(1, 4) if args.quick else range(1, 5)
    m_range = (1, 2, 4, 8) if args.quick else range(1, 9)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# tree-search benchmark (load average at start {load:.2f}, {os.cpu_count()} CPUs)\n")
    print("## Paper setting targets (tree-exact, L = 3, K = 9)\n")
    print(paper_setting(n_inst * 2, reps) + "\n")
    print("## Plan time / nodes of tree-exact (median; L = 3, K = 9)\n")
    print(scaling_table(n_range, m_range, n_inst, reps) + "\n")
    print("## tree-exact vs tree-brute, N = 2, M = 3, L = 3 (same process)\n")
    print(exact_vs_brute(n_inst, reps) + "\n")
    print("## Candidates per UAV after each pruning stage (mean)\n")
    print(pruning_table(n_inst) + "\n")
    print("## Tight set (tree-exact with default options)\n")
    print(tight_table(reps, TreeExactOptions()) + "\n")
    print("## Bounds on the tight set (ablation)\n")
    print(ablation_table(max(1, reps // 3)) + "\n")


if __name__ == "__main__":
    main()
