"""The ``covert-nmpc`` command line. Each subcommand is a thin wrapper over a library
function (:func:`covert_nmpc.runs.run_scenario`, :func:`covert_nmpc.solve.solve_instance`,
the planner registry, the feasibility check, the comparison harness); it is the top
layer, which no module of the library imports (tests/test_layers.py).

Exit codes: 0 success, 1 the run failed (solver crash, interruption), 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

from covert_nmpc.errors import InputError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse that exits with code 2 and one line on a usage error (it does already,
    but prints the usage block first; we keep that) ."""


def _constraints_choices() -> list[str]:
    from covert_nmpc.config.scenario import ConstraintMode

    return [m.value for m in ConstraintMode]


def _formulation_choices() -> list[str]:
    from covert_nmpc.model.formulation import Formulation

    return [f.value for f in Formulation]


def _terminal_choices() -> list[str]:
    from covert_nmpc.model.formulation import TerminalSet

    return [t.value for t in TerminalSet]


def build_parser() -> argparse.ArgumentParser:
    from covert_nmpc.planners.registry import backend_names

    parser = _Parser(
        prog="covert-nmpc", description="Decentralised MPC for covert UAV eavesdropping.",
        epilog="run, shadow, compare and check take --set KEY=VALUE (repeatable) to change one option of the scenario "
        "(solve: the planner.* keys), e.g. --set planner.first_step_safe=true --set uavs.0.S=150. Exit codes: 0 success, "
        "1 a run failed or was interrupted, 2 bad input (one line naming the field, or the file: a damaged log.npz, "
        "metrics.json, shadow.npz or instance file).",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="fly one scenario with one backend; write a run directory")
    run.add_argument("scenario", help="preset name (see 'scenarios') or a scenario .toml file")
    run.add_argument("--backend", choices=backend_names(), help="override [planner] backend")
    run.add_argument("--constraints", choices=_constraints_choices(), help="override [planner] constraints")
    run.add_argument("--formulation", choices=_formulation_choices(), help="override [planner] formulation")
    run.add_argument("--terminal", choices=_terminal_choices(), help="override [planner] terminal")
    run.add_argument("--slots", type=int, help="override [scenario] slots")
    run.add_argument("--seed", type=int, help="override [scenario] seed")
    run.add_argument("--horizon", help="slots per planning horizon of the backend flown (override [planner.<backend>] horizon, default [model] L)")
    run.add_argument(
        "--out", type=Path,
        help="run directory (default runs/<file stem or preset>-<backend>-<constraints>-seed<seed>-<hash>, "
        "hash: 8 hex digits of the SHA-256 of the scenario flown)",
    )
    run.add_argument("--force", action="store_true", help="replace an existing run directory")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    run.add_argument("--dump-instances", action="store_true", help="save every planning step as an instance file")
    run.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    _add_set(run)

    solve = sub.add_parser("solve", help="solve one planning-instance file")
    solve.add_argument("instance", type=Path)
    solve.add_argument("--backend", default="tree-exact", choices=backend_names())
    solve.add_argument(
        "--config",
        help="options of the backend and the fallback: its [planner.<backend>] and [planner.fallback] tables in a planner-only file, a scenario file or a preset",
    )
    solve.add_argument("--json", action="store_true", help="print the result as one JSON object")
    _add_set(solve, "one planner option, planner.<backend>.<key>=VALUE or planner.fallback.<key>=VALUE (over --config)")

    check = sub.add_parser("check", help="closed-form feasibility check of a scenario (docs/model.md section 9)")
    check.add_argument("scenario")
    check.add_argument("--constraints", choices=_constraints_choices())
    _add_set(check)

    scen = sub.add_parser("scenarios", help="list the built-in presets, or print one as TOML")
    scen.add_argument("name", nargs="?", help="a preset (with --full also a scenario .toml file)")
    scen.add_argument(
        "--full", action="store_true",
        help="print the resolved scenario with every table and every default, [planner.<backend>] of every backend included",
    )

    opts = sub.add_parser("options", help="list every option: table, key, type, default, unit and meaning")
    opts.add_argument("backend", nargs="?", help="only the [planner.<backend>] table of this backend")

    comp = sub.add_parser("compare", help="closed-loop comparison of backends; writes a report directory")
    comp.add_argument("--scenarios", default="paper-case1,paper-case2,paper-case3", help="comma-separated presets or files")
    comp.add_argument(
        "--backends", default=None,
        help="comma-separated, each a backend or a backend at a horizon, nmpc@L=10 (default: the installed backends marked in_default_comparison "
        "on their registry entry; as shipped: tree-paper, tree-exact, nmpc, hybrid, random)",
    )
    comp.add_argument("--constraints", default="robust,nominal", help="comma-separated: robust, nominal")
    comp.add_argument(
        "--horizon", default=None,
        help="comma-separated horizons (slots): every backend of --backends without its own @L=N is flown at each (default: each backend's own)",
    )
    comp.add_argument("--seeds", type=int, default=None, help="seeds per cell (default 20, --quick 2)")
    comp.add_argument("--first-seed", type=int, default=0, help="the cells fly seeds FIRST_SEED .. FIRST_SEED + SEEDS - 1 (default 0); other seeds hold out a second sample")
    comp.add_argument("--slots", type=int, default=None, help="slots per run (default the scenario's, --quick 30)")
    comp.add_argument("--quick", action="store_true", help="2 seeds of 30 slots: a few minutes on 2 cores")
    comp.add_argument("--out", type=Path, default=Path("report"), help="report directory (resumed if it exists)")
    comp.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    comp.add_argument("--dask-scheduler", default=None, help="address of an existing Dask scheduler, tcp://host:port")
    comp.add_argument(
        "--scaling", action=argparse.BooleanOptionalAction, default=True,
        help="plan-time study against N and M (Fig. 8); reduced grid with --quick (default: on)",
    )
    comp.add_argument("--scaling-backends", default=None, help="comma-separated (default: --backends and the backends marked is_reference; as shipped: tree-brute)")
    comp.add_argument("--quiet", action="store_true")
    _add_set(comp, "one option of every scenario compared")

    rep = sub.add_parser("report", help="redraw the report of a compare, shadow or run directory")
    rep.add_argument("directory", type=Path)
    rep.add_argument("--animate", action="store_true", help="also write animation.gif of a run directory")
    rep.add_argument("--every", type=int, default=1, help="animate every k-th instant (default 1)")
    rep.add_argument("--max-frames", type=int, default=120, help="at most this many frames (default 120)")
    rep.add_argument("--fps", type=float, default=6.0, help="frames per second of the GIF (default 6)")

    ceil = sub.add_parser("ceiling", help="whole-mission ceiling: one clairvoyant NLP over every slot on the true node tracks, many starts")
    ceil.add_argument("scenario", help="preset name or scenario .toml file")
    ceil.add_argument("--out", type=Path, help="JSON file to write: the ceiling, the starts tried, the solve times and the best plan")
    ceil.add_argument("--slots", type=int, help="override [scenario] slots (the mission's length)")
    ceil.add_argument("--flights", default=None, help="comma-separated backends flown in closed loop as starts, each maybe at a horizon: nmpc@L=10 (default tree-paper,tree-exact,nmpc; 'none': none)")
    ceil.add_argument("--constant-starts", type=int, default=None, help="constant grid plans as starts (default 8)")
    ceil.add_argument("--random-starts", type=int, default=None, help="random grid plans as starts (default 4)")
    ceil.add_argument("--hold-slots", type=int, default=None, help="slots a random start holds each command (default 10)")
    ceil.add_argument("--max-iter", type=int, default=None, help="IPOPT iterations per solve (default 3000)")
    ceil.add_argument("--seed", type=int, default=None, help="seed of the random starts (default 0)")
    ceil.add_argument("--quiet", action="store_true", help="no line per start")

    sh = sub.add_parser("shadow", help="fly one backend and run others on the same planning instances every slot")
    sh.add_argument("scenario", help="preset name or scenario .toml file")
    sh.add_argument("--fly", required=True, choices=backend_names(), help="the backend that flies")
    sh.add_argument("--shadow", required=True, help="comma-separated backends run beside it on every instance, each maybe at a horizon: nmpc@L=10")
    sh.add_argument("--constraints", choices=_constraints_choices(), help="override [planner] constraints")
    sh.add_argument("--out", type=Path, required=True, help="shadow directory to write")
    sh.add_argument("--slots", type=int, help="override [scenario] slots")
    sh.add_argument("--seed", type=int, help="override [scenario] seed")
    sh.add_argument("--horizon", help="slots per planning horizon of the flown backend and of every shadow lane without its own @L=N")
    sh.add_argument("--force", action="store_true", help="replace an existing directory")
    sh.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    sh.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    _add_set(sh)
    return parser


def _add_set(parser: argparse.ArgumentParser, what: str = "one option of the scenario") -> None:
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help=f"set {what}: its dotted TOML key and a TOML value (a bare word is a string), an array of tables by index "
        "(uavs.0.S=150); repeatable; checked like the file, recorded in the run's scenario.toml and its hash",
    )


def _version() -> str:
    import covert_nmpc

    return f"covert-nmpc {covert_nmpc.__version__}"


def _load(name: str, backend: str | None = None, constraints: str | None = None, horizon: str | None = None, sets: Sequence[str] = ()):
    """The scenario ``name`` with its ``--set`` overrides, then the flags (a flag wins over a --set of the same option)."""
    from covert_nmpc.config.overrides import parse_overrides
    from covert_nmpc.config.scenario import ConstraintMode, load_scenario

    scenario = load_scenario(name, parse_overrides(sets))
    if backend or constraints:
        scenario = scenario.with_backend(
            backend or scenario.planner.backend, ConstraintMode(constraints) if constraints else None
        )
    return scenario.with_horizon(_one_horizon(horizon))


def _one_horizon(text: str | None) -> int | None:
    """The value of ``--horizon`` on run and shadow (one horizon), None when not given."""
    from covert_nmpc.planners.horizon import parse_horizons

    if text is None:
        return None
    horizons = parse_horizons(text)
    if len(horizons) != 1:
        raise InputError("--horizon", f"takes one horizon here, got {text!r} (compare flies several)")
    return horizons[0]


def cmd_run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from covert_nmpc.model.formulation import Formulation, TerminalSet
    from covert_nmpc.model.history import AvgConstraint
    from covert_nmpc.runs import default_run_dir, run_scenario

    def flown(sets: Sequence[str]):
        scenario = _load(args.scenario, args.backend, args.constraints, args.horizon, sets)
        if args.formulation or args.terminal:
            scenario = scenario.with_formulation(
                Formulation(args.formulation) if args.formulation else None, TerminalSet(args.terminal) if args.terminal else None
            )
        changes = {k: v for k, v in (("slots", args.slots), ("seed", args.seed)) if v is not None}
        return scenario.with_run(**changes) if changes else scenario

    scenario = flown(args.set)
    out = args.out or default_run_dir(scenario, Path(args.scenario).stem)
    p, r = scenario.planner, scenario.run
    windows = f", rolling average-distance windows of {_count(scenario.model.W, 'slot')}" if scenario.avg_rule is AvgConstraint.ROLLING else ""
    if windows and p.avg_constraint is AvgConstraint.HORIZON:
        windows += f" (horizon {scenario.horizon} > W)"
    formulation = "" if scenario.formulation is Formulation.PAPER else f", {scenario.formulation.value} formulation"
    formulation += "" if scenario.terminal is TerminalSet.NONE else f", {scenario.terminal.value} terminal set"
    flies = f"{r.name}: backend {p.backend}, horizon {scenario.horizon}, {p.constraints.value} constraints{formulation}{windows}, {_count(r.slots, 'slot')}, seed {r.seed}"
    flies += _set_note(flown(()), scenario) if args.set else ""
    bar = tqdm(total=scenario.run.slots, unit="slot", delay=1.0, disable=args.quiet, desc=scenario.run.name, file=sys.stderr)
    try:
        outcome = run_scenario(
            scenario, out, force=args.force, figures=_figure_writer(args.no_plots), dump_instances=args.dump_instances,
            on_slot=lambda record: bar.update(1), on_start=None if args.quiet else lambda: print(flies, flush=True),
        )
    finally:
        bar.close()
    if not args.quiet:
        _print_run_summary(outcome)
    _warn_fallback(outcome.metrics.plans, scenario.planner.backend)
    if outcome.error is not None:
        print(f"covert-nmpc: {_stopped(outcome, plots=not args.no_plots)}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _set_note(before, after) -> str:
    """``; set: model.C_db = 5 (was 6.0), ...``: every option of the scenario flown that
    differs from the scenario without its --set overrides (the flags applied to both)."""
    from covert_nmpc.config.overrides import changed_options, toml_value
    from covert_nmpc.config.scenario import scenario_to_dict

    changed = changed_options(scenario_to_dict(before), scenario_to_dict(after))
    if not changed:
        return "; set: nothing differs from the scenario"
    shown = (f"{key} = {toml_value(new)} (was {'unset' if old is None else toml_value(old)})" if new is not None else f"{key} unset"
             for key, old, new in changed)
    return "; set: " + ", ".join(shown)


def _figure_writer(no_plots: bool):
    """What draws a run's plots/ (None with --no-plots: matplotlib is then not imported)."""
    if no_plots:
        return None
    from comparisons.reporting.figures import save_run_figures

    return save_run_figures


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


#: a plan's message is cut to this many characters in the run summary (whole in log.npz and metrics.json)
SUMMARY_MESSAGE_CHARS = 240


def _print_run_summary(outcome) -> None:
    from covert_nmpc.planners import PlanStatus

    m = outcome.metrics
    print(f"run directory: {outcome.out_dir}")
    print(
        f"{_count(m.slots, 'slot')}{'' if m.complete else ' (partial)'}: min F = {_fmt(m.min_snr_db)} dB "
        f"(C = {m.C_db:g} dB), min separation {_fmt(m.min_separation_m)} m (S0 = {m.S0_m:g} m), "
        f"disguise {_fmt(m.disguise_mean_per_uav_per_node_per_slot)} m per UAV per node per slot, "
        f"median plan {1e3 * m.solve_time.median_s:.2f} ms"
    )
    for line in _truth_lines(m):
        print(line)
    plans = m.plans
    share = m.fallback_share
    print(
        f"plans of {_count(m.uav_slots, 'UAV-slot')}: "
        + ", ".join(f"{plans.status[st]} {st.value}" for st in PlanStatus)
        + f"; fallback flown in {plans.fallback}"
        + (f" ({100 * share:.1f} %)" if share is not None else "")
    )
    if plans.given_up is not None:
        print("layer given up (docs/model.md section 7): " + ", ".join(f"{count} {layer.replace('_', ' ')}" for layer, count in plans.given_up.items()))
    for status, first in (m.first_messages or {}).items():
        text = first.message
        if len(text) > SUMMARY_MESSAGE_CHARS:
            text = text[: SUMMARY_MESSAGE_CHARS - 3] + "..."
        print(f"  first {status.value} (slot {first.slot}, {first.uav_name}): {text}")


def _truth_lines(m) -> list[str]:
    """Every constraint judged on the truth (its count, from the registered specs), then
    the inverted flight."""
    from covert_nmpc.model.specs import Judged
    from covert_nmpc.sim.metrics_record import count_label

    parts = []
    for spec, count in m.truth.items():
        text = f"{count_label(spec)} {'n/a' if count.violations is None else count.violations}"
        if spec.judged is Judged.WINDOW and m.window_slots is not None:
            text += f" (W = {_count(m.window_slots, 'slot')})"
        parts.append(text)
    lines = ["on the truth: " + ", ".join(parts)]
    lines += _cause_lines(m.causes)
    inv = m.inverted
    if inv is not None:
        share = "" if inv.share is None else f" ({100 * inv.share:.1f} % of flight time)"
        lines.append(f"  inverted flight (abs(theta) > pi/2): {inv.seconds:.1f} of {inv.flight_s:.1f} UAV-s{share}")
    energies = [(u.name, u.energy) for u in m.per_uav if u.energy is not None]
    if energies:
        parts = [f"{name} {e.joules / 1e3:.1f} kJ" + ("" if e.mean_power_w is None else f" ({e.mean_power_w:.0f} W)") for name, e in energies]
        lines.append("  propulsion energy (docs/model.md section 15): " + ", ".join(parts))
    return lines + _covertness_lines(m)


def _causes_text(c, between: bool = False) -> str:
    fallback = sum(c.fallback.values())
    layers = ", ".join(f"{n} {layer.replace('_', ' ')}" for layer, n in c.fallback.items())
    last = f"sampling {c.sampling}" if between else f"estimation {c.estimation}"
    return f"fault {c.fault}, fallback {fallback}" + (f" ({layers})" if layers else "") + f", disagreement {c.disagreement}, {last}"


def _cause_lines(causes) -> list[str]:
    """The violations by cause, those between the instants, and the rogue's counts (docs/model.md section 11)."""
    if causes is None:
        return []
    lines = [f"  by cause (first that applies): {_causes_text(causes.at_instants)}"]
    between = causes.between_instants
    from covert_nmpc.sim.metrics_record import count_label

    named = ", ".join(f"{n} {count_label(spec)}" for spec, n in causes.between_by_constraint.items() if n)
    lines.append(
        f"  between instants ({causes.samples_per_slot} samples per slot): {between.total}"
        + (f" ({named}): {_causes_text(between, between=True)}" if between.total else "")
    )
    r = causes.rogue
    if r is not None:
        lines.append(
            f"  rogue teammate: {_count(r.rogue_uav_slots, 'UAV-slot')}; violations involving a planning UAV: "
            f"{r.involving_planner_safe_existed} where a safe command existed, {r.involving_planner_no_safe_command} where none did; "
            f"{r.no_safe_command_slots} planning UAV-slots without a safe command"
        )
    return lines


def _covertness_lines(m) -> list[str]:
    """Each UAV's flight beyond the sensing range and the disguise split by the notice
    range, when the scenario sets them (docs/log_format.md)."""
    lines = []
    if m.sensing is not None:
        parts = [
            f"{u.name} {u.sensing.beyond_s:.0f} s ({_percent(u.sensing.share)}, farthest {_fmt(u.sensing.farthest_m)} m from the nearest node)"
            for u in m.per_uav
        ]
        lines.append(f"  beyond the sensing range ({m.sensing_range_m:g} m): " + ", ".join(parts))
    split = m.disguise_split
    if split is not None:
        lines.append(
            f"  disguise within the notice range ({m.notice_range_m:g} m) {_fmt(split.mean(split.within))}, beyond it {_fmt(split.mean(split.beyond))} "
            f"per UAV per node per slot; earned where no node could see the UAV: {_fmt(split.mean(split.unseen))}"
        )
    return lines


def _percent(share: float | None) -> str:
    return "n/a" if share is None else f"{100 * share:.1f} %"


def _warn_fallback(plans, backend: str) -> None:
    """One line on stderr when most UAV-slots (``plans``, a run's PlanCounts) flew the
    fallback (even with --quiet)."""
    from covert_nmpc.sim.metrics import FALLBACK_WARN_SHARE

    share = plans.fallback_share
    if share is not None and share > FALLBACK_WARN_SHARE:
        print(
            f"covert-nmpc: warning: {plans.fallback} of {_count(plans.uav_slots, 'UAV-slot')} "
            f"({100 * share:.0f} %, more than {100 * FALLBACK_WARN_SHARE:.0f} %) flew the fallback plan, not {backend}'s; "
            "the first message of each status is in metrics.json (first_messages)",
            file=sys.stderr,
        )


def _stopped(outcome, plots: bool) -> str:
    """Why and where a run stopped early, and what was kept."""
    from covert_nmpc.runs import RunStage

    k, where = outcome.log.slots_done, outcome.out_dir
    if not outcome.interrupted:
        return f"run stopped after {_count(k, 'slot')}: {outcome.log.meta.get('error')}; partial log kept in {where}"
    if outcome.stage is RunStage.FLIGHT:
        text = f"interrupted after {_count(k, 'slot')}; partial log kept in {where}"
    else:
        doing = "while drawing the figures" if outcome.stage is RunStage.FIGURES else "while saving"
        text = f"interrupted {doing}, after all {_count(k, 'slot')}; log kept in {where}"
    if plots and not outcome.plots and k > 0:
        text += f" (no figures: 'covert-nmpc report {where}' draws them)"
    return text


def _fmt(value) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def cmd_solve(args: argparse.Namespace) -> int:
    """``solve``, with everything caught at its boundary: bad input (an InputError, for
    example a problem beyond the backend's memory limit) exits 2 with one line, any
    other error exits 1 with one line, never a traceback."""
    try:
        return _solve(args)
    except (InputError, KeyboardInterrupt):
        raise  # main() turns them into one line
    except Exception as err:
        print(f"covert-nmpc: error: solve failed: {type(err).__name__}: {err}", file=sys.stderr)
        return EXIT_FAILED


def _solve(args: argparse.Namespace) -> int:
    from covert_nmpc.model import PlanningInstance, ViolationWeights
    from covert_nmpc.solve import solve_instance

    instance = PlanningInstance.load(args.instance)
    options, weights = None, ViolationWeights()
    if args.config or args.set:
        from covert_nmpc.config.overrides import parse_overrides
        from covert_nmpc.config.planner_file import load_fallback_weights, load_planner_options

        sets = parse_overrides(args.set)
        options = load_planner_options(args.config, args.backend, sets)
        weights = load_fallback_weights(args.config, sets)
    solved = solve_instance(instance, args.backend, options, weights)
    result, out = solved.result, solved.to_json_dict()
    if args.json:
        print(json.dumps(out))
    else:
        print(f"status {out['status']}, objective J = {out['objective']:.6g}, first control {out['first_control']}")
        gave_up = f", layer given up: {result.given_up.value}" if result.given_up is not None else ""
        print(f"solve time {1e3 * out['solve_time_s']:.2f} ms{', fallback plan' if result.fallback else ''}{gave_up}")
        if result.message:
            print(result.message)
    return EXIT_OK if result.status.value != "failed" else EXIT_FAILED


def cmd_check(args: argparse.Namespace) -> int:
    from covert_nmpc.feasibility import check_scenario, other_backends_memory

    scenario = _load(args.scenario, None, args.constraints, sets=args.set)
    report = check_scenario(scenario)
    verdict = "feasible as far as the closed-form check can tell" if report.feasible else "REFUSED"
    print(f"{scenario.run.name}: {verdict}")
    print(report.text())
    print(f"  {other_backends_memory(scenario)}")
    return EXIT_OK if report.feasible else EXIT_BAD_INPUT


def cmd_scenarios(args: argparse.Namespace) -> int:
    from covert_nmpc.config.scenario import load_scenario, preset_names, preset_text

    if args.full:
        from covert_nmpc.config.full_toml import scenario_to_full_toml

        if not args.name:
            raise InputError("--full", "needs a scenario: covert-nmpc scenarios NAME --full")
        print(scenario_to_full_toml(load_scenario(args.name), title=args.name), end="")
        return EXIT_OK
    if args.name:
        print(preset_text(args.name), end="")
        return EXIT_OK
    for name in preset_names():
        print(f"{name:16s} {load_scenario(name).run.description}")
    return EXIT_OK


def cmd_options(args: argparse.Namespace) -> int:
    from covert_nmpc.config.describe import all_rows, backend_rows, format_text

    print(format_text(backend_rows(args.backend) if args.backend else all_rows()), end="")
    return EXIT_OK


def _csv(value: str, field: str, allowed: list[str] | None = None) -> tuple[str, ...]:
    items = tuple(v.strip() for v in value.split(",") if v.strip())
    if not items:
        raise InputError(field, f"needs at least one value, got {value!r}")
    if allowed is not None:
        for item in items:
            if item not in allowed:
                raise InputError(field, f"unknown value {item!r} (known: {', '.join(allowed)})")
    return items


def _lanes(value: str, field: str, known: list[str]) -> tuple[str, ...]:
    """Comma-separated backends, each maybe at a horizon (``nmpc@L=10``), checked."""
    from covert_nmpc.planners.horizon import Lane

    items = _csv(value, field)
    for item in items:
        name = Lane.parse(item, field).backend
        if name not in known:
            raise InputError(field, f"unknown value {name!r} (known: {', '.join(known)})")
    return items


def cmd_compare(args: argparse.Namespace) -> int:
    import os

    from tqdm import tqdm

    from comparisons.experiments.sweep import SweepSpec, reported_cells, run_sweep
    from comparisons.reporting.own_claims import all_claims
    from comparisons.reporting.references_report import load_ceilings, load_peers
    from comparisons.reporting.report import write_report
    from covert_nmpc.config.overrides import parse_overrides
    from covert_nmpc.config.scenario import ConstraintMode, load_scenario
    from covert_nmpc.planners.horizon import Lane, parse_horizons
    from covert_nmpc.planners.registry import backend_names, default_comparison

    known = backend_names()
    backends = _lanes(args.backends, "--backends", known) if args.backends else default_comparison()
    horizons = parse_horizons(args.horizon) if args.horizon is not None else ()
    scenarios = _csv(args.scenarios, "--scenarios")
    overrides = parse_overrides(args.set)
    for name in scenarios:
        load_scenario(name, overrides)  # bad names and bad --set values fail before any work
    modes = tuple(ConstraintMode(c) for c in _csv(args.constraints, "--constraints", _constraints_choices()))
    n_seeds = args.seeds if args.seeds is not None else (2 if args.quick else 20)
    slots = args.slots if args.slots is not None else (30 if args.quick else None)
    if n_seeds < 1:
        raise InputError("--seeds", f"must be >= 1, got {n_seeds}")
    if args.first_seed < 0:
        raise InputError("--first-seed", f"must be >= 0, got {args.first_seed}")
    if slots is not None and slots < 1:
        raise InputError("--slots", f"must be >= 1, got {slots}")
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    spec = SweepSpec(scenarios, backends, modes, tuple(range(args.first_seed, args.first_seed + n_seeds)), slots, horizons, overrides)
    plain = tuple(dict.fromkeys(Lane.parse(b, "--backends").backend for b in backends))
    scaling = _scaling_spec(args, plain, known) if args.scaling else None  # bad names fail before any work
    cells = spec.cells()
    bar = tqdm(total=len(cells), unit="run", disable=args.quiet, desc="compare", file=sys.stderr)
    try:
        run_sweep(spec, args.out, workers=workers, dask_scheduler=args.dask_scheduler, on_done=lambda c, m: bar.update(1))
    finally:
        bar.close()
    command = "covert-nmpc compare " + " ".join(
        [f"--scenarios {','.join(scenarios)}", f"--backends {','.join(backends)}", f"--constraints {','.join(m.value for m in modes)}",
         f"--seeds {n_seeds}"] + ([f"--first-seed {args.first_seed}"] if args.first_seed else []) + ([f"--horizon {','.join(map(str, horizons))}"] if horizons else [])
        + ([f"--slots {slots}"] if slots else []) + [f"--set '{o.text}'" for o in overrides] + [f"--out {args.out}"]
    )
    if scaling is not None:
        command += f" --scaling-backends {','.join(scaling.backends)}"
        _compare_scaling(args, scaling)
    else:
        command += " --no-scaling"
    path = write_report(args.out, command=command + (" --quick" if args.quick else ""))
    if not args.quiet:
        print(f"report: {path}")
        print("the paper's claims (verdicts computed from the runs; details in the report):")
        for row in all_claims([m for _, m in reported_cells(args.out)], ceilings=load_ceilings(args.out, verify=False), peers=load_peers(args.out)):
            print(f"  {row.line()}")
    return EXIT_OK


def _scaling_spec(args: argparse.Namespace, backends: tuple[str, ...], known: list[str]):
    """The scaling grid of ``compare``: reduced with --quick; backends: --scaling-backends,
    else the compared ones and the references (``is_reference``: tree-brute, the enumeration)."""
    from comparisons.experiments.scaling import full_spec, quick_spec
    from covert_nmpc.planners.registry import backends_where

    if args.scaling_backends:
        chosen = _csv(args.scaling_backends, "--scaling-backends", known)
    else:
        chosen = backends + tuple(b for b in backends_where(lambda c: c.is_reference) if b not in backends)
    return quick_spec(chosen) if args.quick else full_spec(chosen)


def _compare_scaling(args: argparse.Namespace, spec) -> None:
    """The scaling study of ``compare`` (kept in <out>/scaling/, reused when unchanged);
    the bar reaches its total whether cells are planned, skipped or reused."""
    from tqdm import tqdm

    from comparisons.experiments.scaling import ensure_scaling, total_cells

    bar = tqdm(total=total_cells(spec), unit="cell", disable=args.quiet, desc="scaling", file=sys.stderr)
    try:
        ensure_scaling(args.out / "scaling", spec, on_progress=bar.update)
    finally:
        bar.close()


def cmd_report(args: argparse.Namespace) -> int:
    from comparisons.reporting.animation import AnimationOptions
    from comparisons.reporting.report import write_report

    directory = args.directory
    if not directory.exists():
        raise InputError("directory", f"{directory} does not exist")
    options = None
    if args.animate:
        try:
            options = AnimationOptions(every=args.every, max_frames=args.max_frames, fps=args.fps)
        except InputError as err:
            raise InputError(f"--{err.field.replace('_', '-')}", err.message) from None
    if (directory / "shadow.npz").exists():
        from comparisons.experiments.shadow_data import ShadowData
        from comparisons.reporting.shadow_report import write_shadow_outputs

        write_shadow_outputs(ShadowData.load(directory / "shadow.npz"), directory)
        print(f"shadow report: {directory / 'shadow.md'}")
        return _report_run(directory / "run", options)
    if (directory / "log.npz").exists():
        return _report_run(directory, options)
    if (directory / "runs").is_dir():
        if options is not None:
            raise InputError("--animate", f"needs a run directory (log.npz), for example one of {directory / 'runs'}/*")
        print(f"report: {write_report(directory)}")
        return EXIT_OK
    raise InputError(str(directory), "is neither a run directory (log.npz), a shadow directory (shadow.npz) nor a compare directory (runs/)")


def _report_run(directory: Path, options) -> int:
    from comparisons.reporting.figures import save_run_figures
    from covert_nmpc.sim.log import SimLog

    log = SimLog.load(directory / "log.npz")
    paths = save_run_figures(log, directory / "plots")
    print(f"redrew {len(paths)} figures in {directory / 'plots'}")
    if options is not None:
        from comparisons.reporting.animation import animate_run

        print(f"animation: {animate_run(log, directory / 'animation.gif', options)}")
    return EXIT_OK


def cmd_ceiling(args: argparse.Namespace) -> int:
    from comparisons.experiments.ceiling import CeilingOptions, solve_ceiling, summary_lines, write_result
    from covert_nmpc.config.scenario import load_scenario

    given = {
        "constant_starts": args.constant_starts, "random_starts": args.random_starts, "hold_slots": args.hold_slots,
        "max_iter": args.max_iter, "seed": args.seed, "slots": args.slots,
    }
    options = {k: v for k, v in given.items() if v is not None}
    if args.flights is not None:
        options["flights"] = () if args.flights == "none" else _csv(args.flights, "--flights")
    ceiling_options = CeilingOptions(**options)
    scenario = load_scenario(args.scenario)
    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    result = solve_ceiling(scenario, ceiling_options, progress)
    print("\n".join(summary_lines(result)))
    if args.out is not None:
        write_result(result, args.out)
        print(f"wrote {args.out}")
    return EXIT_OK


def cmd_shadow(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from comparisons.experiments.shadow import run_shadow
    from comparisons.reporting.shadow_report import write_shadow_outputs

    shadows = _csv(args.shadow, "--shadow")
    scenario = _load(args.scenario, args.fly, args.constraints, args.horizon, args.set)
    changes = {k: v for k, v in (("slots", args.slots), ("seed", args.seed)) if v is not None}
    if changes:
        scenario = scenario.with_run(**changes)
    bar = tqdm(total=scenario.run.slots, unit="slot", delay=1.0, disable=args.quiet, desc=f"shadow {scenario.run.name}", file=sys.stderr)
    try:
        outcome = run_shadow(
            scenario, args.fly, shadows, args.out, force=args.force, figures=_figure_writer(args.no_plots),
            outputs=write_shadow_outputs, on_slot=lambda record: bar.update(1), horizon=_one_horizon(args.horizon),
        )
    finally:
        bar.close()
    data = outcome.data
    if not args.quiet:
        import numpy as np

        from comparisons.reporting.shadow_report import lane_title, per_slot_objective

        print(f"shadow directory: {outcome.out_dir} ({data.slots_done} slots; tables in shadow.md; J/L: J (13) per planned slot)")
        per_slot = per_slot_objective(data)
        for i, name in enumerate(data.meta["uav_names"]):
            parts = [
                f"{lane_title(data, b)}: agrees {100 * np.mean(data.agrees[:, i, b]):.0f}%, mean J/L {np.mean(per_slot[:, i, b]):.3f}, "
                f"median {1e3 * np.median(data.solve_time[:, i, b]):.1f} ms"
                for b in range(len(data.lanes))
            ] if data.slots_done else ["no slot flown"]
            print(f"{name}: " + "; ".join(parts))
    if outcome.interrupted:
        print(f"covert-nmpc: interrupted after {_count(data.slots_done, 'slot')}; partial results kept in {outcome.out_dir}", file=sys.stderr)
        return EXIT_FAILED
    if outcome.error is not None:
        print(f"covert-nmpc: run stopped after {_count(data.slots_done, 'slot')}: {outcome.error}; partial results kept in {outcome.out_dir}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


COMMANDS = {
    "run": cmd_run,
    "solve": cmd_solve,
    "check": cmd_check,
    "scenarios": cmd_scenarios,
    "options": cmd_options,
    "compare": cmd_compare,
    "report": cmd_report,
    "shadow": cmd_shadow,
    "ceiling": cmd_ceiling,
}


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except InputError as err:
        print(f"covert-nmpc: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("covert-nmpc: interrupted", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
