"""What the energy term buys in closed loop (issue 21):
``python -m comparisons.benchmarks.bench_energy_weight [--slots 20] [--weights 0 1e-4 ...]``.

Flies a preset (default fixed-wing-case1, 20 slots, its seed) with ``tree-exact`` and
``nmpc`` at each ``[energy] weight`` (1/J) and prints, as a Markdown table, per run the
flown propulsion energy per UAV and in all (metrics ``energy_J``, judged on the truth),
the mean power, the disguise (cumulative over UAVs and nodes, the paper's measure) and
the truth violations. Weight 0 is the paper's objective.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from comparisons.benchmarks.bench_nmpc import table
from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation


def fly(preset: str, backend: str, weight: float, slots: int, credit: float = 1.0):
    """The metrics of one closed loop of ``preset`` with ``backend`` at ``weight``."""
    s = load_scenario(preset).with_backend(backend)
    s = replace(s, run=replace(s.run, slots=slots), energy=replace(s.energy, weight=weight, terminal_credit=credit))
    return compute_metrics(Simulation(s).run())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="fixed-wing-case1")
    parser.add_argument("--slots", type=int, default=20)
    parser.add_argument("--backends", nargs="+", default=["tree-exact", "nmpc"])
    parser.add_argument("--weights", nargs="+", type=float, default=[0.0, 1e-4, 3e-4, 1e-3])
    parser.add_argument("--credit", type=float, default=1.0)
    args = parser.parse_args(argv)
    rows = []
    for backend in args.backends:
        for weight in args.weights:
            m = fly(args.preset, backend, weight, args.slots, args.credit)
            joules = [u.energy.joules for u in m.per_uav]
            rows.append([
                backend, f"{weight:g}", " / ".join(f"{j / 1e3:.1f}" for j in joules), f"{sum(joules) / 1e3:.1f}",
                " / ".join(f"{u.energy.mean_power_w:.0f}" for u in m.per_uav), f"{m.disguise_cumulative_total:.1f}", str(m.truth_violations),
            ])
    print(f"{args.preset}, {args.slots} slots, terminal_credit = {args.credit:g}\n")
    print(table(["backend", "weight (1/J)", "energy per UAV (kJ)", "energy (kJ)", "mean power (W)", "disguise", "truth violations"], rows))


if __name__ == "__main__":
    main()
