"""Peers benchmark: ``python -m comparisons.benchmarks.bench_peers [--quick]``.

The NMPC's per-slot NLP solved by our backend's solver and by the same NLP written in
do-mpc and in rockit (:mod:`comparisons.experiments.peers`; optional extra ``peers``), all with IPOPT
and MUMPS and the NMPC's IPOPT options, on the same instances, from the same start (the
NMPC's cold start: the shared fallback rule's grid plan), one process. Prints a Markdown
table per instance family: median wall time per solve, iterations, where the time goes
(CasADi's function evaluations against IPOPT's and MUMPS's own work), the exact J of
every plan re-scored by the shared model (:func:`covert_nmpc.model.score_plan`) against
ours, and how many plans pass the shared checker.

Solvers (rows):

- ``ours``: the NMPC's ``BuiltSolver`` with the default options (the CasADi virtual
  machine), one call of its nlpsol Function;
- ``ours + jit``: the fastest IPOPT configuration of docs/nmpc.md, compiled NLP functions
  (compiled once per shape and cached; the compile is not in the times);
- ``do-mpc``: ``make_step`` of a discrete-time do-mpc MPC;
- ``rockit``: ``ocp.solve()`` (rockit's default, through Opti; MX graph);
- ``rockit + expand + simple bounds, to_function``: rockit's fastest documented way for
  repeated solves, the MX graph expanded to SX, and the bounds handed to IPOPT as
  variable bounds (``detect_simple_bounds``; without it they are constraint rows, see
  :mod:`comparisons.experiments.peers.rockit_peer`);
- ``rockit + expand + simple bounds, RK4 on (1)``: not our NLP: the dynamics as rockit
  users usually write them (``set_der`` with the right-hand side of (1), one RK4 step per
  slot) instead of the exact slot map; the exact J and the checker measure what the
  approximation costs.

Each instance is solved ``--repeats`` times by every solver, the solvers taking turns
(so the machine's load falls on all alike); a solver's time on an instance is the median
of its repeats, the table shows the median over the instances and the median of the
per-instance ratios to ``ours``. Saved instances (docs/instances.md) may replace the
generated ones: ``--instances DIR`` (every ``*.json``, grouped by shape).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from comparisons.benchmarks.bench_nmpc import parse_shapes, start_instance, table
from comparisons.experiments.peers import dompc_peer, rockit_peer
from comparisons.experiments.peers.dompc_peer import DoMpcPeer
from comparisons.experiments.peers.ours import OursSolver
from comparisons.experiments.peers.record import PEERS_FORMAT, j_tally, relative_j
from comparisons.experiments.peers.result import PeerResult
from comparisons.experiments.peers.rockit_peer import Dynamics, RockitPeer
from covert_nmpc.io_utils import atomic_write_text
from covert_nmpc.model import PlanningInstance, score_plan
from covert_nmpc.nmpc import NmpcOptions
from covert_nmpc.nmpc.options import NlpSolver, NmpcBuild
from covert_nmpc.nmpc.warm_start import fallback_start

FULL_FAMILIES = ((3, 2, 3), (3, 2, 10), (8, 4, 10))
QUICK_FAMILIES = ((3, 2, 3), (3, 2, 10))


@dataclass
class Tally:
    """Everything one solver measured on one family."""

    build_s: float = 0.0
    size: list[str] = field(default_factory=list)  #: variables, rows, instructions of the NLP's functions
    times: dict[int, list[float]] = field(default_factory=dict)  #: instance -> wall per repeat
    cpu: dict[int, list[float]] = field(default_factory=dict)  #: instance -> CPU time of the process per repeat
    solver_s: dict[int, list[float]] = field(default_factory=dict)
    eval_s: dict[int, list[float]] = field(default_factory=dict)
    iterations: dict[int, int] = field(default_factory=dict)
    objective: dict[int, float] = field(default_factory=dict)
    feasible: dict[int, bool] = field(default_factory=dict)
    converged: dict[int, bool] = field(default_factory=dict)


def solvers(instance: PlanningInstance, options: NmpcOptions, fatrop: bool) -> dict[str, Callable[[], object]]:
    """Constructors of every solver of the table for the shape of ``instance``; all get
    ``options`` (IPOPT's settings, ``backoff``, the surrogate's smoothing)."""
    out = {
        "ours": lambda: OursSolver(instance, options),
        "ours + jit": lambda: OursSolver(instance, replace(options, build=replace(options.build, jit=True))),
        "do-mpc": lambda: DoMpcPeer(instance, options),
        "rockit": lambda: RockitPeer(instance, options),
        "rockit + expand + simple bounds, to_function": lambda: _RockitFunction(RockitPeer(instance, options, expand=True, simple_bounds=True), instance),
        "rockit + expand + simple bounds, RK4 on (1) (approximate dynamics)": lambda: RockitPeer(instance, options, expand=True, simple_bounds=True, dynamics=Dynamics.RK4),
    }
    if fatrop:
        out["ours, fatrop + jit (not IPOPT)"] = lambda: OursSolver(instance, replace(options, build=replace(options.build, jit=True), solver=replace(options.solver, name=NlpSolver.FATROP)))
    return out


class _RockitFunction:
    """rockit's ``to_function`` path. The Function hides its solver's statistics, so each
    solve also runs ``ocp.solve()`` of the same Ocp (same NLP, same start) untimed, for
    the iterations and the split of IPOPT's time; the time is the Function call's."""

    def __init__(self, peer, instance: PlanningInstance) -> None:
        started = time.perf_counter()
        self.peer = peer
        peer.function(instance)
        self.build_time_s = peer.build_time_s + time.perf_counter() - started

    def nlpsol(self):
        return self.peer.nlpsol()

    def solve(self, instance: PlanningInstance, start_controls: np.ndarray) -> PeerResult:
        d = self.peer.solve(instance, start_controls)
        cpu = time.process_time()
        controls, wall = self.peer.solve_function(instance, start_controls)
        cpu = time.process_time() - cpu
        return PeerResult(controls, d.status, d.converged, d.iterations, d.solver_s, d.eval_s, wall, cpu_s=cpu)


def run_family(instances: list[PlanningInstance], repeats: int, options: NmpcOptions, fatrop: bool) -> dict[str, Tally]:
    """Every solver on every instance ``repeats`` times, from the same starts. Each solver
    solves the first instance once before the clock runs (rockit transcribes its Ocp on
    its first solve, a compiled library is loaded on its first call)."""
    makers = solvers(instances[0], options, fatrop)
    starts = [fallback_start(inst).controls for inst in instances]
    built, tallies = {}, {}
    for name, make in makers.items():
        built[name] = make()
        tallies[name] = Tally(build_s=built[name].build_time_s)
        built[name].solve(instances[0], starts[0])
        tallies[name].size = nlp_size(built[name].nlpsol())
    names = list(built)
    for r in range(repeats):
        for i, (inst, start) in enumerate(zip(instances, starts)):
            order = names[r % len(names):] + names[: r % len(names)]  # take turns
            for name in order:
                cpu = time.process_time()
                res = built[name].solve(inst, start)
                cpu = time.process_time() - cpu
                if res.cpu_s is not None:  # the solver timed its own call
                    cpu = res.cpu_s
                t = tallies[name]
                t.cpu.setdefault(i, []).append(cpu)
                t.times.setdefault(i, []).append(res.wall_s)
                t.solver_s.setdefault(i, []).append(res.solver_s)
                t.eval_s.setdefault(i, []).append(res.eval_s)
                if r == 0:
                    score = score_plan(inst, res.controls)
                    t.iterations[i], t.objective[i], t.feasible[i], t.converged[i] = res.iterations, score.objective, score.feasible, res.converged
    return tallies


def _med(per_instance: dict[int, list[float]]) -> dict[int, float]:
    return {i: statistics.median(v) for i, v in per_instance.items()}


def family_summary(tallies: dict[str, Tally]) -> dict[str, dict]:
    """Per solver of one family: the numbers the report and its claims read (``peers.json``):
    the median wall time per solve (ms), the median over the instances of its time over
    ours, and its exact J against ours (same within :data:`SAME_J`, better, worse)."""
    ref = tallies["ours"]
    ref_t = _med(ref.times)
    out = {}
    for name, t in tallies.items():
        times = _med(t.times)
        idx = sorted(times)
        same, better, worse = j_tally([relative_j(t.objective[i], ref.objective[i]) for i in idx])
        out[name] = {
            "instances": len(idx), "median_ms": 1e3 * statistics.median(times.values()),
            "time_vs_ours": statistics.median(times[i] / ref_t[i] for i in idx),
            "iterations": statistics.median(t.iterations[i] for i in idx),
            "j_same": same, "j_better": better, "j_worse": worse,
            "feasible": sum(t.feasible.values()), "converged": sum(t.converged.values()),
            "times_ms": {str(i): 1e3 * times[i] for i in idx},
            "objective": {str(i): t.objective[i] for i in idx},
        }
    return out


def family_rows(label: str, tallies: dict[str, Tally]) -> list[list[str]]:
    ref = tallies["ours"]
    ref_t, ref_cpu = _med(ref.times), _med(ref.cpu)
    rows = []
    for name, t in tallies.items():
        times, cpu, solver, evals = _med(t.times), _med(t.cpu), _med(t.solver_s), _med(t.eval_s)
        idx = sorted(times)
        ratio = statistics.median(times[i] / ref_t[i] for i in idx)
        cpu_ratio = statistics.median(cpu[i] / ref_cpu[i] for i in idx)
        rel = [relative_j(t.objective[i], ref.objective[i]) for i in idx]
        same, better, worse = j_tally(rel)
        own = [solver[i] - evals[i] for i in idx]
        layer = [times[i] - solver[i] for i in idx]
        rows.append([
            label, name, str(len(idx)), f"{t.build_s:.2f}",
            f"{statistics.median(t.iterations[i] for i in idx):g}",
            f"{statistics.median(times.values()) * 1e3:.1f}",
            f"{statistics.median(cpu.values()) * 1e3:.1f}",
            f"{statistics.median(evals.values()) * 1e3:.1f}",
            f"{statistics.median(own) * 1e3:.1f}",
            f"{statistics.median(layer) * 1e3:.1f}",
            f"{ratio:.2f} / {cpu_ratio:.2f}",
            f"{np.mean([t.objective[i] for i in idx]):.4f}",
            f"{same} / {better} / {worse}, worst {min(rel) * 100:+.3f} %",
            f"{sum(t.feasible.values())} / {len(idx)}",
            f"{sum(t.converged.values())} / {len(idx)}",
        ])
    return rows


SIZE_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


def nlp_size(solver) -> list[str]:
    """Variables, rows and the instructions of the functions IPOPT calls (CasADi's
    ``n_instructions``: SX operations; for an MX graph, MX nodes, marked; a compiled
    library has none to count)."""
    out = [str(solver.size1_in("x0")), str(solver.size1_out("g"))]
    for name in SIZE_FUNCTIONS:
        try:
            fn = solver.get_function(name)
        except RuntimeError:
            out.append("-")
            continue
        if fn.class_name() not in ("SXFunction", "MXFunction"):
            out.append("compiled")
            continue
        mark = "" if fn.class_name() == "SXFunction" else " (MX)"
        out.append(f"{fn.n_instructions()}{mark}")
    return out


SIZE_HEADER = ["instances", "solver", "variables", "rows", *(f"{name} instructions" for name in SIZE_FUNCTIONS)]


HEADER = [
    "instances", "solver", "n", "build s", "iterations (median)", "wall ms per solve (median)", "CPU ms",
    "function evaluations ms", "IPOPT + MUMPS own ms", "modelling layer ms", "wall / CPU time vs ours (median)", "mean exact J",
    "exact J same / better / worse than ours (rel. 1e-6)", "passes our checker", "IPOPT converged",
]


def generated(families, n_instances: int) -> dict[str, list[PlanningInstance]]:
    return {f"{n}x{m} L={L}": [start_instance(n, m, L, seed) for seed in range(n_instances)] for n, m, L in families}


def saved(directory: Path) -> dict[str, list[PlanningInstance]]:
    groups: dict[str, list[PlanningInstance]] = {}
    for path in sorted(directory.glob("*.json")):
        inst = PlanningInstance.load(path)
        groups.setdefault(f"{inst.n_uavs}x{inst.n_nodes} L={inst.L}", []).append(inst)
    return groups


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N = 3, M = 2 at L = 3 and 10 only, fewer instances and repeats")
    parser.add_argument("--families", type=parse_shapes, help="generated families as NxMxL, comma-separated (default 3x2x3,3x2x10,8x4x10; quick: the first two)")
    parser.add_argument("--instances", type=Path, help="a directory of saved instances (*.json) instead of the generated ones")
    parser.add_argument("--n", type=int, help="instances per family (default 10, quick 5)")
    parser.add_argument("--repeats", type=int, help="solves per instance and solver (default 5, quick 3)")
    parser.add_argument("--jit-cache", default="", help="directory of the compiled NLPs (default: the NMPC's)")
    parser.add_argument("--tol", type=float, help="IPOPT tol of every solver (default: the NMPC's, 1e-4)")
    parser.add_argument("--fatrop", action="store_true", help="also ours with fatrop + jit (compiles for minutes at 8x4 L=10)")
    parser.add_argument("--out", type=Path, help="also write peers.json and peers.md there (a comparison report's peers/ directory: the report shows them)")
    args = parser.parse_args(argv)
    missing = [name for name, module in (("do-mpc", dompc_peer.do_mpc), ("rockit-meco", rockit_peer.rockit)) if module is None]
    if missing:
        parser.exit(2, f"bench_peers: {', '.join(missing)} not installed: pip install '.[peers]'\n")
    n = args.n or (5 if args.quick else 10)
    repeats = args.repeats or (3 if args.quick else 5)
    options = NmpcOptions(build=NmpcBuild(jit_cache_dir=args.jit_cache))
    if args.tol is not None:
        options = replace(options, solver=replace(options.solver, tol=args.tol))
    shapes = QUICK_FAMILIES if args.quick else FULL_FAMILIES
    if args.families:
        shapes = args.families
    families = saved(args.instances) if args.instances else generated(shapes, n)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# Peers: the NMPC's NLP in do-mpc and rockit (load average {load:.2f}; {repeats} repeats; IPOPT tol {options.solver.tol:g})\n")
    rows, sizes, summary = [], [], {}
    for label, instances in families.items():
        tallies = run_family(instances, repeats, options, args.fatrop)
        rows += family_rows(label, tallies)
        sizes += [[label, name, *t.size] for name, t in tallies.items()]
        summary[label] = family_summary(tallies)
        print(f"{label}: done", flush=True)
    text = table(HEADER, rows) + "\n\n" + table(SIZE_HEADER, sizes)
    print()
    print(text)
    if args.out is not None:
        record = {"format": PEERS_FORMAT, "load_average": load, "repeats": repeats, "tol": options.solver.tol,
                  "command": "python -m comparisons.benchmarks.bench_peers " + " ".join(argv if argv is not None else sys.argv[1:]),
                  "families": summary}
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out / "peers.json", json.dumps(record, indent=1) + "\n")
        atomic_write_text(args.out / "peers.md", text + "\n")
        print(f"\nwritten: {args.out / 'peers.json'}, {args.out / 'peers.md'}")


if __name__ == "__main__":
    main()
