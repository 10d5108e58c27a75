"""Cost of first-step safety in the NMPC NLP: ``python -m comparisons.benchmarks.bench_nmpc_first_step``.

The same instances (``comparisons.benchmarks.bench_nmpc.start_instance``: paper-like, robust
margins, UAV 0 planning; with ``--arc`` the UAVs are spread over that arc instead of
the full circle, so that they are close enough for the new rows to matter) are planned with ``first_step_safe`` off and on, by one
planner per setting (so each NLP is built once; the build is reported apart). Every
plan starts from the same seed, the shared fallback rule's plan of the flag-off
instance, so the runs differ only by the NLP. Runs of the two settings alternate,
``--repeats`` times per instance, and the medians are printed as a Markdown table:
NLP solve time (``stats["nlp_time_s"]``), plan() wall and CPU time, iterations, the
status and exact J, whether the flag-off plan's own first command is unsafe, and the
flag-on plan's smallest own first-step margins (how close the new rows are to active).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from comparisons.benchmarks.bench_nmpc import ms, start_instance, table
from comparisons.experiments.paper_like import paper_like_instance
from covert_nmpc.model import ModelParams, PlanningInstance
from covert_nmpc.model.first_step import first_step_margins
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.nmpc import NmpcOptions, NmpcOrchestration, NmpcPlanner
from covert_nmpc.planners import PlannerContext, PlanResult
from covert_nmpc.planners.fallback import fallback_plan

#: no time budget, no warm start: every run solves the same NLP from the same seed
OPTIONS = NmpcOptions(orchestration=NmpcOrchestration(time_budget_s=None, warm_start=False))


def own_first_margins(instance: PlanningInstance, controls: np.ndarray) -> tuple[float, float]:
    """Smallest first-step collision (m) and SNR (dB) margins of the planner's own first
    command of ``controls`` (first-step safety applied whatever the instance's flag)."""
    strict = instance.replace(first_step_safe=True)
    collision, snr_db = first_step_margins(strict, plan_tracks(strict, controls)[strict.planner, 1, :3])
    return float(collision.min(initial=np.inf)), float(snr_db.min())


def run(planner: NmpcPlanner, instance: PlanningInstance, seed: np.ndarray) -> tuple[PlanResult, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    result = planner.plan(instance, seed)
    return result, time.perf_counter() - wall, time.process_time() - cpu


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--shape", type=int, nargs=3, default=(3, 2, 3), metavar=("N", "M", "L"))
    parser.add_argument("--arc", type=float, default=None, help="spread the UAVs over this arc (rad) instead of the full circle: closer UAVs")
    args = parser.parse_args(argv)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# NMPC with and without first-step safety (load average at start {load:.2f}, {os.cpu_count()} CPUs)\n")
    planners = {False: NmpcPlanner(PlannerContext(), OPTIONS), True: NmpcPlanner(PlannerContext(), OPTIONS)}
    n, m, L = args.shape
    if args.arc is None:
        instances = [start_instance(n, m, L, seed) for seed in range(args.instances)]
    else:
        instances = [paper_like_instance(np.random.default_rng([n, m, L, seed]), n, m, ModelParams(L=L), arc=args.arc) for seed in range(args.instances)]
    builds = {flag: pl.plan(instances[0].replace(first_step_safe=flag)).stats["build_time_s"] for flag, pl in planners.items()}
    rows, summary = [], {flag: {"nlp": [], "wall": [], "cpu": []} for flag in planners}
    for k, base in enumerate(instances):
        seed, _, _ = fallback_plan(base)
        times = {flag: {"nlp": [], "wall": [], "cpu": []} for flag in planners}
        results = {}
        for _ in range(args.repeats):
            for flag, pl in planners.items():
                result, wall, cpu = run(pl, base.replace(first_step_safe=flag), seed)
                times[flag]["nlp"].append(result.stats["nlp_time_s"])
                times[flag]["wall"].append(wall)
                times[flag]["cpu"].append(cpu)
                results[flag] = result
        med = {flag: {key: float(np.median(v)) for key, v in t.items()} for flag, t in times.items()}
        for flag in planners:
            for key in ("nlp", "wall", "cpu"):
                summary[flag][key].append(med[flag][key])
        off, on = results[False], results[True]
        rows.append(
            [
                str(k),
                "yes" if off.status.ok and min(own_first_margins(base, off.controls)) < -1e-9 else "no",
                f"{ms(med[False]['nlp'])} / {ms(med[True]['nlp'])}",
                f"{med[True]['nlp'] / med[False]['nlp']:.2f}",
                f"{ms(med[False]['wall'])} / {ms(med[True]['wall'])}",
                f"{ms(med[False]['cpu'])} / {ms(med[True]['cpu'])}",
                f"{off.stats['nlp_iterations']:.0f} / {on.stats['nlp_iterations']:.0f}",
                f"{off.status.value} / {on.status.value}",
                f"{off.objective:.4f} / {on.objective:.4f}",
                "{:.1f} / {:.2f}".format(*own_first_margins(base, on.controls)),
            ]
        )
    med = {flag: {key: float(np.median(v)) for key, v in s.items()} for flag, s in summary.items()}
    rows.append(
        [
            "median",
            "",
            f"{ms(med[False]['nlp'])} / {ms(med[True]['nlp'])}",
            f"{med[True]['nlp'] / med[False]['nlp']:.2f}",
            f"{ms(med[False]['wall'])} / {ms(med[True]['wall'])}",
            f"{ms(med[False]['cpu'])} / {ms(med[True]['cpu'])}",
            "",
            "",
            "",
            "",
        ]
    )
    header = [
        "instance",
        "off plan's first step unsafe",
        "NLP ms off / on",
        "NLP on / off",
        "plan() wall ms off / on",
        "plan() CPU ms off / on",
        "iterations off / on",
        "status off / on",
        "exact J off / on",
        "on: own first-step margin m / dB",
    ]
    where = "UAVs around the full circle" if args.arc is None else f"UAVs over an arc of {args.arc:g} rad"
    print(f"N = {n}, M = {m}, L = {L}, {where}; {args.repeats} runs per instance and setting, medians; build {builds[False]:.2f} s off, {builds[True]:.2f} s on\n")
    print(table(header, rows))


if __name__ == "__main__":
    main()
