"""What the energy term buys in closed loop (issue 21):
``python -m comparisons.benchmarks.bench_energy_weight [--slots 20] [--weights 0 1e-4 ...]``.

Flies a preset (default fixed-wing-case1, 20 slots, its seed) with ``tree-exact`` and
``nmpc`` at each ``[energy] weight`` (1/J) and prints, as a Markdown table, per run the
flown propulsion energy per UAV and in all (metrics ``energy_J``, judged on the truth),
the mechanical energy the team stored (m g z + m v^2 / 2 at the end less at the start)
and the energy net of it, the mean power, the disguise (cumulative over UAVs and nodes,
the paper's measure) and the truth violations. Weight 0 is the paper's objective. The
NMPC flies without its wall-clock budget (numbers independent of the machine's load).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from comparisons.benchmarks.bench_nmpc import table
from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.model.energy import mechanical_gain
from covert_nmpc.nmpc import NmpcOptions
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation


def fly(preset: str, backend: str, weight: float, slots: int, credit: float = 0.5):
    """The log and metrics of one closed loop of ``preset`` with ``backend`` at ``weight``
    (the NMPC without its wall-clock budget, so that the numbers do not depend on the
    machine's load)."""
    s = load_scenario(preset).with_backend(backend)
    if isinstance(s.planner.options, NmpcOptions):
        options = replace(s.planner.options, orchestration=replace(s.planner.options.orchestration, time_budget_s=None))
        s = replace(s, planner=replace(s.planner, options=options))
    s = replace(s, run=replace(s.run, slots=slots), energy=replace(s.energy, weight=weight, terminal_credit=credit))
    log = Simulation(s).run()
    return s, log, compute_metrics(log)


def stored(s, log) -> float:
    """The mechanical energy m g z + m v^2 / 2 the team gained over the flight (J), from
    the first command's speed to the last."""
    e, K = s.energy, log.slots_done
    dz = log.uav_states[K, :, 2] - log.uav_states[0, :, 2]
    return float(np.sum(mechanical_gain(dz, log.commands[K - 1, :, 0], log.commands[0, :, 0], e.mass, s.model.g)))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="fixed-wing-case1")
    parser.add_argument("--slots", type=int, default=20)
    parser.add_argument("--backends", nargs="+", default=["tree-exact", "nmpc"])
    parser.add_argument("--weights", nargs="+", type=float, default=[0.0, 1e-4, 3e-4, 1e-3])
    parser.add_argument("--credit", type=float, default=0.5, help="[energy] terminal_credit")
    args = parser.parse_args(argv)
    rows = []
    for backend in args.backends:
        for weight in args.weights:
            s, log, m = fly(args.preset, backend, weight, args.slots, args.credit)
            joules = [u.energy.joules for u in m.per_uav]
            gained = stored(s, log)
            rows.append([
                backend, f"{weight:g}", " / ".join(f"{j / 1e3:.1f}" for j in joules), f"{sum(joules) / 1e3:.1f}",
                f"{gained / 1e3:.1f}", f"{(sum(joules) - gained) / 1e3:.1f}",
                " / ".join(f"{u.energy.mean_power_w:.0f}" for u in m.per_uav), f"{m.disguise_cumulative_total:.1f}", str(m.truth_violations),
            ])
    print(f"{args.preset}, {args.slots} slots, terminal_credit = {args.credit:g}\n")
    header = ["backend", "weight (1/J)", "energy per UAV (kJ)", "energy (kJ)", "stored (kJ)", "energy - stored (kJ)", "mean power (W)", "disguise", "truth violations"]
    print(table(header, rows))


if __name__ == "__main__":
    main()
