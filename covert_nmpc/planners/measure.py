"""Measure the peak memory of plan calls against the backends' estimates.

``python -m covert_nmpc.planners.measure`` prints the table of docs/tree_search.md and
docs/nmpc.md: for each case, the estimate (:mod:`covert_nmpc.planners.budget`) and the
measured peak of one plan call, each case in a fresh process. Python-side allocations
(numpy) are measured with tracemalloc; the NMPC, whose memory is mostly CasADi's and
IPOPT's (C++), by the growth of the resident set (``ru_maxrss``) during the call.

The cases are worst cases for the tree searches (:func:`worst_case_instance`: nothing
is pruned and every pair of UAVs can collide), and ordinary steps for the NMPC.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
import tracemalloc

import numpy as np

from covert_nmpc.model import ModelParams, PlanningInstance
from covert_nmpc.model.formulation import FirstStepMode
from covert_nmpc.planners.budget import ProblemSize, WorkEstimate, format_bytes

#: (backend, N, M, L, n_mu = n_phi, first_step_safe); "fallback" is the shared rule alone.
CASES = (
    ("tree-exact", 1, 3, 5, 1, False),
    ("tree-exact", 2, 3, 3, 1, False),
    ("tree-exact", 2, 3, 4, 1, False),
    ("tree-exact", 3, 2, 4, 1, False),
    ("tree-paper", 2, 3, 3, 1, False),
    ("tree-paper", 2, 3, 4, 1, False),
    ("tree-paper", 3, 2, 4, 1, False),
    ("tree-brute", 2, 3, 3, 1, False),
    ("tree-brute", 1, 3, 5, 1, False),
    ("fallback", 3, 3, 6, 1, False),
    ("fallback", 20, 20, 5, 1, False),
    ("fallback", 4, 4, 4, 10, True),
    ("random", 3, 3, 6, 1, False),
    ("nmpc", 2, 3, 3, 1, False),
    ("nmpc", 3, 3, 6, 1, False),
    ("nmpc", 6, 10, 10, 1, False),
    ("nmpc", 10, 10, 10, 1, False),
    ("nmpc", 4, 4, 4, 10, True),
)


def worst_case_instance(n: int, m: int, L: int, levels: int = 1, first_step_safe: bool = False) -> PlanningInstance:
    """A step where the tree searches prune nothing: a wide altitude band, gentle
    climb rates, an SNR threshold every track meets, S_h = 1 m, and the UAVs stacked
    105 m apart in altitude, so that every pair can collide (S_0 = 100 m)."""
    p = ModelParams(L=L, n_mu=levels, n_phi=levels, Z_max=1e5, U_max=0.05, C_db=-100.0)
    states = np.array([[0.0, 0.0, 5000.0 + 105.0 * h, 0.0, 0.0] for h in range(n)])
    nodes = np.zeros((m, L + 1, 3))
    nodes[:, :, 0] = np.arange(m)[:, None] * 10.0
    return PlanningInstance(p, 0, states, np.ones(n), np.zeros(n), nodes, np.zeros(m), first_step_safe=FirstStepMode.of(first_step_safe))


def ordinary_instance(n: int, m: int, L: int, levels: int = 1, first_step_safe: bool = False) -> PlanningInstance:
    """A paper-like step: UAVs on a 250 m circle around a row of nodes."""
    p = ModelParams(L=L, n_mu=levels, n_phi=levels)
    a = 2 * np.pi * np.arange(n) / n
    states = np.column_stack([250 * np.cos(a), 250 * np.sin(a), np.full(n, 150.0), np.zeros(n), a + np.pi / 2])
    nodes = np.zeros((m, L + 1, 3))
    nodes[:, :, 0] = (np.arange(m)[:, None] - m / 2) * 10.0
    return PlanningInstance(p, 0, states, np.full(n, 150.0), np.zeros(n), nodes, np.zeros(m), first_step_safe=FirstStepMode.of(first_step_safe))


def estimate_of(backend: str, instance: PlanningInstance) -> WorkEstimate:
    from covert_nmpc.planners.fallback import fallback_work
    from covert_nmpc.planners.registry import get_backend

    size = ProblemSize.of_instance(instance)
    estimate = fallback_work(size) if backend == "fallback" else get_backend(backend).work_estimate(size)
    if estimate is None:
        raise ValueError(f"backend {backend!r} has no work estimate")
    return estimate


def traced_peak(backend: str, instance: PlanningInstance) -> int:
    """Peak bytes allocated (tracemalloc) during one plan call of ``backend``."""
    from covert_nmpc.planners import PlannerContext, make_planner
    from covert_nmpc.planners.fallback import fallback_plan

    if backend == "fallback":
        def run() -> object:
            return fallback_plan(instance)
    else:
        planner = make_planner(backend, PlannerContext())

        def run() -> object:
            return planner.plan(instance)
    tracemalloc.start()
    try:
        run()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def resident_growth(backend: str, instance: PlanningInstance) -> int:
    """Growth of the peak resident set (bytes) during one plan call of ``backend``."""
    from covert_nmpc.planners import PlannerContext, make_planner

    planner = make_planner(backend, PlannerContext())
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    planner.plan(instance)
    return (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024  # kB on Linux


def measure_case(backend: str, n: int, m: int, L: int, levels: int, first_step_safe: bool) -> dict:
    make = ordinary_instance if backend == "nmpc" else worst_case_instance
    instance = make(n, m, L, levels, first_step_safe)
    estimate = estimate_of(backend, instance)
    started = time.perf_counter()
    if backend == "nmpc":
        import casadi  # noqa: F401  (its libraries are loaded before the baseline)

        peak, how = resident_growth(backend, instance), "rss"
    else:
        peak, how = traced_peak(backend, instance), "tracemalloc"
    return {
        "backend": backend, "N": n, "M": m, "L": L, "K": estimate.size.K, "first_step_safe": first_step_safe,
        "estimate": estimate.bytes, "peak": peak, "how": how, "seconds": time.perf_counter() - started,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", nargs=6, help=argparse.SUPPRESS)  # one case, in this process
    args = parser.parse_args(argv)
    if args.case:
        b, n, m, L, levels, fs = args.case
        print(json.dumps(measure_case(b, int(n), int(m), int(L), int(levels), fs == "1")))
        return
    print("| backend | N | M | L | K | first-step safe | estimate | measured peak | estimate / peak | how | s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for case in CASES:
        cmd = [sys.executable, "-m", "covert_nmpc.planners.measure", "--case", *map(str, case[:5]), "1" if case[5] else "0"]
        r = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])
        print(
            f"| {r['backend']} | {r['N']} | {r['M']} | {r['L']} | {r['K']} | {'yes' if r['first_step_safe'] else 'no'} | "
            f"{format_bytes(r['estimate'])} | {format_bytes(r['peak'])} | {r['estimate'] / max(r['peak'], 1):.2f} | {r['how']} | {r['seconds']:.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
