"""Benchmark of the global search (issue 19): ``python -m comparisons.benchmarks.bench_global [--quick]``.

Compares, per planning step, ``nmpc`` with its one start (a cold start: the shared
fallback rule's plan), ``nmpc`` with the global search's starts
(``[planner.nmpc.global_search]``, defaults) and the ``sampling`` backend alone, on

- the kept tight instances (``comparisons/data/tight``, L = 3; every sixth with ``--quick``),
- paper-like steps at L = 10 (``comparisons.experiments.paper_like``, fixed seeds), and
- the instance files of ``--instances DIR`` (for example a run's ``--dump-instances``).

Every step is planned from cold (``reset()`` before it; the NLP of a shape is built once
and its build time left out) ``--repeats`` times. J is the shared model's exact J; the
plans are deterministic (no wall-clock budget), so J is the same on every repeat (the
table says whether it was) and the times are medians over the repeats. Prints Markdown
tables: per set and method, the feasible steps, the mean J over the steps every method
solved, the median and worst J relative to nmpc's one start on those steps, how often
it is higher / lower by more than 1e-6, and the median and p95 of the per-step median time.
"""

from __future__ import annotations

import argparse
import os
import statistics
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from comparisons.experiments.paper_like import TIGHT_DIR, paper_like_instance
from covert_nmpc.model import ModelParams, PlanningInstance
from covert_nmpc.nmpc import NmpcOptions, NmpcPlanner
from covert_nmpc.nmpc.options import GlobalStarts
from covert_nmpc.planners import PlannerContext
from covert_nmpc.planners.sampling import SamplingOptions, SamplingPlanner

#: The methods compared, in table order.
METHODS = ("nmpc (1 start)", "nmpc + global starts", "sampling")


@dataclass(frozen=True)
class Step:
    """One method on one instance: exact J, feasibility, the median time over the repeats
    (build left out), whether J was the same on every repeat, and the work counters."""

    objective: float
    ok: bool
    time_s: float
    stable: bool
    samples: float
    starts: float


def planners() -> dict[str, object]:
    return {
        METHODS[0]: NmpcPlanner(PlannerContext(), NmpcOptions()),
        METHODS[1]: NmpcPlanner(PlannerContext(), NmpcOptions(global_search=GlobalStarts())),
        METHODS[2]: SamplingPlanner(PlannerContext(), SamplingOptions()),
    }


def measure(planner, instance: PlanningInstance, repeats: int) -> Step:
    objectives, times = [], []
    for _ in range(repeats):
        planner.reset()
        result = planner.plan(instance)
        objectives.append(result.objective if result.status.ok else float("nan"))
        times.append(result.solve_time_s - result.stats.get("build_time_s", 0.0))
    stats = result.stats
    samples = stats.get("search_samples", stats.get("samples", 0.0))
    starts = stats.get("search_starts", stats.get("nlp_solves", 0.0))
    stable = all(np.array_equal(objectives[0], o, equal_nan=True) for o in objectives)
    return Step(objectives[0], result.status.ok, statistics.median(times), stable, samples, starts)


def instance_sets(quick: bool, extra: Path | None) -> dict[str, list[PlanningInstance]]:
    tight = [PlanningInstance.load(f) for f in sorted(TIGHT_DIR.glob("tight_*.json"))]
    long = [paper_like_instance(np.random.default_rng([19, 3, 2, k]), 3, 2, ModelParams(L=10)) for k in range(4 if quick else 12)]
    sets = {"tight, L = 3": tight[::6] if quick else tight, "paper-like N = 3, M = 2, L = 10": long}
    if extra is not None:
        files = sorted(extra.glob("*.json")) + sorted(extra.glob("*.npz"))
        sets[f"{extra.name} (files)"] = [PlanningInstance.load(f) for f in files]
    return sets


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def set_table(name: str, instances: list[PlanningInstance], repeats: int) -> str:
    methods = planners()
    steps = {m: [measure(p, inst, repeats) for inst in instances] for m, p in methods.items()}
    solved = [k for k in range(len(instances)) if all(steps[m][k].ok for m in METHODS)]
    base = [steps[METHODS[0]][k].objective for k in solved]
    rows = []
    for m in METHODS:
        mine = steps[m]
        J = [mine[k].objective for k in solved]
        rel = [j / b - 1 for j, b in zip(J, base)]
        higher = sum(r > 1e-6 for r in rel)
        lower = sum(r < -1e-6 for r in rel)
        times = [s.time_s for s in mine]
        rows.append(
            [
                m,
                f"{sum(s.ok for s in mine)}/{len(mine)}",
                f"{np.mean(J):.4f}" if J else "-",
                f"{100 * statistics.median(rel):+.2f} %" if rel else "-",
                f"{100 * min(rel):+.2f} %" if rel else "-",
                f"{higher} / {lower}",
                f"{1e3 * statistics.median(times):.0f}",
                f"{1e3 * percentile(times, 95):.0f}",
                f"{statistics.median(s.samples for s in mine):.0f}",
                f"{statistics.median(s.starts for s in mine):.0f}",
                "yes" if all(s.stable for s in mine) else "no",
            ]
        )
    header = ["method", "feasible", "mean J (all solved)", "median rel. J", "worst rel. J", "higher / lower", "median ms", "p95 ms", "samples", "NLP solves / starts", "same J every repeat"]
    lines = [f"### {name}: {len(instances)} steps, {len(solved)} solved by every method, {repeats} repeats", ""]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer instances")
    parser.add_argument("--repeats", type=int, default=3, help="plans of every step per method (times are their median)")
    parser.add_argument("--instances", type=Path, default=None, help="a directory of instance files to add as a set")
    args = parser.parse_args(argv)
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; relative J against nmpc (1 start) on the steps every method solved\n")
    for name, instances in instance_sets(args.quick, args.instances).items():
        print(set_table(name, instances, args.repeats), flush=True)
        print()
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
