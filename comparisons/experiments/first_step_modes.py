"""First-step safety modes measured (docs/model.md sections 10 and 11).

Flies the NMPC with each ``[planner.nmpc] first_step_safe`` mode in a scenario, without
the NMPC's wall-clock budget (so that a flight does not depend on the machine's load:
the same numbers on every machine), and prints one markdown row per flight: the truth's
violations at the instants by cause, those between the instants, the smallest
separation, the disguise and the infeasible share; with ``--rogue UAV,START,DURATION``
a rogue teammate flies and its counts are shown too.

    python -m comparisons.experiments.first_step_modes fixed-wing-case3 --perfect --seeds 302
    python -m comparisons.experiments.first_step_modes paper-case2 --seeds 302
    python -m comparisons.experiments.first_step_modes fixed-wing-case1 --seeds 1 --rogue 0,10,40
"""

from __future__ import annotations

import argparse
import re
from dataclasses import replace

from covert_nmpc.config.scenario import Scenario, parse_scenario, preset_text
from covert_nmpc.model.first_step import FirstStepMode
from covert_nmpc.nmpc import NmpcOptions
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.metrics_record import CauseCounts, RunMetrics
from covert_nmpc.sim.simulator import Simulation

HEADER = (
    "| scenario | mode | seed | at instants: fault / fallback / disagreement / estimation | between instants | "
    "min separation (m) | disguise | infeasible UAV-slots (%) | rogue: planning UAV's (safe existed / none) / slots without |"
)


def perfect_information(text: str) -> str:
    """Every error bound of the scenario text set to 0 (the [estimation] matrices)."""
    return re.sub(r"^(uav_bounds|node_bounds) = (.*)$", lambda m: f"{m.group(1)} = {re.sub(r'[0-9.]+', '0.0', m.group(2))}", text, flags=re.M)


def scenario(name: str, mode: FirstStepMode, seed: int, perfect: bool, rogue: tuple[int, int, int] | None, slots: int | None = None) -> Scenario:
    text = preset_text(name)
    if perfect:
        text = perfect_information(text)
    if rogue is not None:
        text += f'\n[[faults]]\nkind = "rogue"\nuav = {rogue[0]}\nstart = {rogue[1]}\nduration = {rogue[2]}\n'
    s = parse_scenario(text).with_backend("nmpc").with_run(seed=seed, **({} if slots is None else {"slots": slots}))
    options: NmpcOptions = s.planner.options
    options = replace(options, first_step_safe=mode, orchestration=replace(options.orchestration, time_budget_s=None))
    return replace(s, planner=replace(s.planner, options=options))


def _causes(c: CauseCounts) -> str:
    return f"{c.fault} / {sum(c.fallback.values())} / {c.disagreement} / {c.estimation}"


def row(name: str, mode: FirstStepMode, seed: int, m: RunMetrics) -> str:
    c = m.causes
    r = c.rogue
    rogue = "" if r is None else f"{r.involving_planner_safe_existed} / {r.involving_planner_no_safe_command} / {r.no_safe_command_slots}"
    between = f"{c.between_instants.total}" + (f" (sampling {c.between_instants.sampling})" if c.between_instants.sampling else "")
    sep = "n/a" if m.min_separation_m is None else f"{m.min_separation_m:.2f}"
    return (
        f"| {name} | {mode.value} | {seed} | {_causes(c.at_instants)} | {between} | {sep} | "
        f"{m.disguise_mean_per_uav_per_node_per_slot:.2f} | {100 * m.plans.infeasible / m.uav_slots:.1f} | {rogue} |"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m comparisons.experiments.first_step_modes", description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", help="a preset name")
    parser.add_argument("--modes", default="off,grid,reachable", help="comma-separated first_step_safe modes")
    parser.add_argument("--seeds", default="1", help="comma-separated seeds")
    parser.add_argument("--perfect", action="store_true", help="every error bound 0 (perfect information)")
    parser.add_argument("--rogue", default=None, help="UAV,START,DURATION of a rogue teammate")
    parser.add_argument("--slots", type=int, default=None, help="slots flown (default: the scenario's)")
    args = parser.parse_args(argv)
    rogue = None if args.rogue is None else tuple(int(v) for v in args.rogue.split(","))
    name = args.scenario + (" (perfect information)" if args.perfect else "")
    print(HEADER)
    print("|" + "---|" * HEADER.count(" | ") + "---|")
    for seed in (int(v) for v in args.seeds.split(",")):
        for mode in (FirstStepMode(v) for v in args.modes.split(",")):
            m = compute_metrics(Simulation(scenario(args.scenario, mode, seed, args.perfect, rogue, args.slots)).run())
            print(row(name, mode, seed, m), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
