"""Scaling of a sweep with Dask workers: the same cells on a LocalCluster of 1 and of
2 worker processes, wall time and speed-up (needs the dask extra).

    python -m comparisons.benchmarks.bench_dask [--seeds 16] [--slots 90] [--repeats 2]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from comparisons.experiments.sweep import SweepSpec, run_sweep
from covert_nmpc.config.scenario import ConstraintMode


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=16)
    parser.add_argument("--slots", type=int, default=90)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--backend", default="tree-exact")
    args = parser.parse_args(argv)
    from distributed import LocalCluster

    spec = SweepSpec(("paper-case2",), (args.backend,), (ConstraintMode.ROBUST,), tuple(range(args.seeds)), args.slots)
    times: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(args.repeats):
        for workers in (1, 2):
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
                started = time.perf_counter()
                run_sweep(spec, Path(tempfile.mkdtemp()), dask_scheduler=cluster.scheduler_address)
                times[workers].append(time.perf_counter() - started)
    print(f"{args.seeds} runs of {args.slots} slots, paper-case2, {args.backend}, {args.repeats} repeats (median)")
    print("| workers | wall (s) | speed-up |")
    print("|---|---|---|")
    one = statistics.median(times[1])
    for workers in (1, 2):
        wall = statistics.median(times[workers])
        print(f"| {workers} | {wall:.2f} | {one / wall:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
