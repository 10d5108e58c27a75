"""The reliability study: faults in flight, the decentralised guarantee, fuzzed bad
input, reproducibility and output safety, each measured. Each ``*_rows`` function
returns the rows of one table of the report (docs/reliability.md), which
:mod:`comparisons.reporting.reliability_report` assembles:

    python -m comparisons.reporting.reliability_report --out docs/reliability.md   # the full report
    python -m comparisons.reporting.reliability_report --quick --out /tmp/rel.md   # what the tests run
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from comparisons.experiments.fuzz import KINDS, fuzz_instance, fuzz_scenario
from covert_nmpc.config.scenario import ConstraintMode, load_scenario, parse_scenario, preset_text, scenario_to_toml
from covert_nmpc.model.specs import COLLISION, SNR
from covert_nmpc.planners.registry import capabilities_of, default_comparison
from covert_nmpc.runs import run_scenario
from covert_nmpc.sim.disagreement import analyse_disagreement
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation

FAULTS = {
    "none (reference)": "",
    "UAV 1 loses node 2 for 5 slots": '[[faults]]\nkind = "lost_measurements"\nuav = 0\ntarget = "node"\nindex = 1\nstart = 10\nduration = 5\n',
    "UAV 1 loses UAV 3 for 5 slots": '[[faults]]\nkind = "lost_measurements"\nuav = 0\ntarget = "uav"\nindex = 2\nstart = 10\nduration = 5\n',
    "UAV 3 drops out at slot 10": '[[faults]]\nkind = "dropout"\nuav = 2\nstart = 10\n',
    "UAV 2 overruns its 1 s budget for 3 slots": '[[faults]]\nkind = "planner_overrun"\nuav = 1\nstart = 10\nduration = 3\nextra_seconds = 5.0\n',
    "UAV 1's solver raises for 3 slots": '[[faults]]\nkind = "solver_error"\nuav = 0\nstart = 10\nduration = 3\n',
}


@dataclass(frozen=True)
class Settings:
    seeds: int
    slots: int
    fuzz_cases: int
    backends: tuple[str, ...]


#: The quick form studies the exact grid search and the baseline only (a few minutes).
QUICK_BACKENDS = ("tree-exact", "random")


def settings_for(quick: bool) -> Settings:
    """The backends of the default comparison (their registry entries say which); the
    quick form keeps those of :data:`QUICK_BACKENDS`."""
    backends = default_comparison()
    if quick:
        return Settings(seeds=1, slots=20, fuzz_cases=3, backends=tuple(b for b in backends if b in QUICK_BACKENDS))
    return Settings(seeds=3, slots=60, fuzz_cases=40, backends=backends)


def _enforcing(backends: tuple[str, ...]) -> list[str]:
    """The backends that enforce the constraints (not a baseline such as random)."""
    return [b for b in backends if capabilities_of(b).enforces_constraints]


def _faulty(fault: str, backend: str, mode: ConstraintMode, seed: int, slots: int):
    text = preset_text("paper-case3").replace("seed = 3", "seed = 3\nplan_time_budget = 1.0")
    s = parse_scenario(text + "\n" + fault)
    return s.with_backend(backend, mode).with_run(seed=seed, slots=slots)


def fault_rows(cfg: Settings, workdir: Path) -> list[list[str]]:
    rows = []
    backends = _enforcing(cfg.backends)[:2] or list(cfg.backends[:1])
    for label, fault in FAULTS.items():
        for backend in backends:
            below, below_s0, lost, fallbacks, min_sep, cases = 0, 0, 0, 0, np.inf, 0
            for seed in range(cfg.seeds):
                s = _faulty(fault, backend, ConstraintMode.ROBUST, seed, cfg.slots)
                out = workdir / f"fault-{abs(hash((label, backend, seed)))}"
                outcome = run_scenario(s, out, force=True)
                back = SimLog.load(out / "log.npz")  # what a reader gets back
                intact = back.complete and back.slots_done == cfg.slots and back.content_hash() == outcome.log.content_hash()
                lost += 0 if intact else 1
                m = compute_metrics(back)
                below += m.violations(SNR)
                below_s0 += m.violations(COLLISION)
                fallbacks += m.plans.fallback
                if m.min_separation_m is not None:
                    min_sep = min(min_sep, m.min_separation_m)
                cases += 1
            rows.append([label, f"{backend} (robust)", str(cases), str(below), f"{min_sep:.1f}", str(below_s0), str(fallbacks), str(lost)])
    return rows


def disagreement_rows(cfg: Settings, workdir: Path) -> list[list[str]]:
    rows = []
    for backend in cfg.backends:
        modes = (ConstraintMode.ROBUST, ConstraintMode.NOMINAL) if capabilities_of(backend).enforces_constraints else (ConstraintMode.ROBUST,)
        for mode in modes:
            total: dict[str, float] = {}
            for name in ("paper-case1", "paper-case2", "paper-case3"):
                for seed in range(cfg.seeds):
                    s = load_scenario(name).with_backend(backend, mode).with_run(seed=seed, slots=cfg.slots)
                    result = analyse_disagreement(Simulation(s).run())
                    for key, value in result.items():
                        total[key] = total.get(key, 0) + value
            rate = total["first_commands_differing"] / max(total["first_commands_compared"], 1)
            rows.append(
                [
                    backend,
                    mode.value,
                    str(3 * cfg.seeds),
                    f"{int(total['snr_violated'])} / {int(total['snr_with_estimation_error'])} / {int(total['snr_disagreement_only'])}",
                    f"{int(total['separation_violated'])} / {int(total['separation_with_estimation_error'])} / {int(total['separation_disagreement_only'])}",
                    f"{100 * rate:.1f}",
                ]
            )
    return rows


def first_step_rows(cfg: Settings) -> list[list[str]]:
    """The cost of first-step safety: the same runs with and without it (tree-exact, robust)."""
    backend = "tree-exact" if "tree-exact" in cfg.backends else cfg.backends[0]
    rows = []
    for name in ("paper-case1", "paper-case2", "paper-case3"):
        for safe in (False, True):
            disguise, infeasible, uav_slots, breaks, differing = [], 0, 0, 0, 0.0
            for seed in range(cfg.seeds):
                s = load_scenario(name).with_backend(backend, ConstraintMode.ROBUST).with_run(seed=seed, slots=cfg.slots)
                s = replace(s, planner=replace(s.planner, first_step_safe=safe))
                log = Simulation(s).run()
                m = compute_metrics(log)
                d = analyse_disagreement(log)
                disguise.append(m.disguise_mean_per_uav_per_node_per_slot)
                infeasible += m.plans.infeasible
                uav_slots += m.uav_slots
                breaks += m.violations(SNR) + m.violations(COLLISION)
                differing += d["disagreement_rate"]
            rows.append(
                [
                    name,
                    "on" if safe else "off",
                    str(cfg.seeds),
                    f"{np.mean(disguise):.2f}",
                    f"{100 * infeasible / uav_slots:.1f}",
                    str(breaks),
                    f"{100 * differing / cfg.seeds:.1f}",
                ]
            )
    return rows


def fuzz_rows(cfg: Settings, workdir: Path) -> list[list[str]]:
    scenario = tomllib.loads(preset_text("paper-case3"))
    s = load_scenario("paper-case3").with_backend("random").with_run(slots=2)
    dump = workdir / "fuzzbase"
    run_scenario(s, dump, force=True, dump_instances=True)
    instance = json.loads((dump / "instances" / "slot0001_uav2.json").read_text())
    rows = []
    rng = np.random.default_rng(2026)
    for target, base, fuzz in (("scenario file (run)", scenario, fuzz_scenario), ("instance file (solve)", instance, fuzz_instance)):
        for kind in KINDS:
            outcomes = [fuzz(base, rng, workdir / "fuzz", kind) for _ in range(cfg.fuzz_cases)]
            rejected = sum(o.rejected for o in outcomes)
            unnamed = sum(o.rejected and not o.names_field for o in outcomes)
            accepted = sum(o.accepted for o in outcomes)
            crashed = sum(o.crashed for o in outcomes)
            rows.append([target, kind, str(len(outcomes)), str(rejected), str(accepted), str(crashed), str(unnamed)])
    return rows


def _hash_of_run(args: tuple[str, str, int, int]) -> str:
    name, backend, seed, slots = args
    s = load_scenario(name).with_backend(backend).with_run(seed=seed, slots=slots)
    return Simulation(s).run().content_hash()


def reproducibility_rows(cfg: Settings) -> list[list[str]]:
    rows = []
    for backend in cfg.backends[:2]:
        job = ("paper-case1", backend, 7, cfg.slots)
        first, second = _hash_of_run(job), _hash_of_run(job)
        with ProcessPoolExecutor(max_workers=1) as pool:
            other = pool.submit(_hash_of_run, job).result()
        rows.append([backend, first[:16], "yes" if first == second else "NO", "yes" if first == other else "NO"])
    return rows


def safety_rows(workdir: Path) -> list[list[str]]:
    rows = []
    s = load_scenario("paper-case2").with_backend("random").with_run(slots=10)

    def interrupt(record):
        if record.slot == 4:
            raise KeyboardInterrupt

    out = workdir / "interrupted"
    outcome = run_scenario(s, out, force=True, on_slot=interrupt)
    back = SimLog.load(out / "log.npz")
    ok = (not back.complete) and back.slots_done == 5 and isinstance(outcome.error, KeyboardInterrupt)
    rows.append(["interrupted at slot 5 of 10 (Ctrl-C)", "complete directory, log marked partial with 5 slots" if ok else "NOT AS EXPECTED"])
    leftovers = [p.name for p in workdir.iterdir() if p.name.startswith(".")]
    rows.append(["temporary directories left behind", str(len(leftovers))])
    scen_path = workdir / "s.toml"
    scen_path.write_text(scenario_to_toml(s))
    before = (out / "log.npz").read_bytes()
    proc = _cli(["run", str(scen_path), "--out", str(out), "--quiet"])
    one_line = len(proc.stderr.strip().splitlines()) == 1
    same = (out / "log.npz").read_bytes() == before
    rows.append(
        [
            "run into an existing directory without --force",
            f"exit {proc.returncode}, {'one-line message' if one_line else 'UNEXPECTED OUTPUT'}, existing log {'untouched' if same else 'CHANGED'}",
        ]
    )
    return rows


def _cli(argv: list[str]) -> subprocess.CompletedProcess:
    """``covert-nmpc ARGV`` in a process of its own (the command line is the top layer:
    the library never imports it), with this project first on the path."""
    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    return subprocess.run([sys.executable, "-m", "covert_nmpc.cli", *argv], env=env, capture_output=True, text=True)
