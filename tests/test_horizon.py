"""The planning horizon as a planner setting: ``[planner.<backend>] horizon`` and
``--horizon``, reaching the planning instance, recorded in the log, flown side by side
in one comparison, and refused with one line when it is bad."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from covert_nmpc.cli import main
from covert_nmpc.config.scenario import load_scenario, parse_scenario
from covert_nmpc.errors import InputError
from covert_nmpc.model import PlanningInstance
from covert_nmpc.model.history import AvgConstraint
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation
from tests.test_pinned_flights import flight_hash
from tests.support.factories import bare_preset_text


def _with_table(text: str, table: str, backend: str | None = None) -> str:
    if backend is not None:
        text = text.replace('backend = "tree-paper"', f'backend = "{backend}"')
    return text + "\n" + table + "\n"


def _scenario_file(tmp_path, table: str, name: str = "case1.toml", backend: str | None = None):
    path = tmp_path / name
    path.write_text(_with_table(bare_preset_text("paper-case1"), table, backend))
    return path


def test_nmpc_horizon_option_plans_five_slot_plans(tmp_path, capsys):
    scenario = _scenario_file(tmp_path, "[planner.nmpc]\nhorizon = 5")
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--backend", "nmpc", "--slots", "2", "--dump-instances", "--no-plots", "--out", str(out)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first == "paper-case1: backend nmpc, horizon 5, robust constraints, rolling average-distance windows of 3 slots (horizon 5 > W), 2 slots, seed 1"
    assert PlanningInstance.load(out / "instances" / "slot0001_uav0.json").avg_constraint is AvgConstraint.ROLLING
    instance = PlanningInstance.load(out / "instances" / "slot0001_uav0.json")
    assert instance.L == 5 and instance.node_trajectories.shape[1] == 6
    log = SimLog.load(out / "log.npz")
    assert log.meta["horizon"] == 5 and log.horizon == 5
    assert log.plans.shape[3] == 5 and log.est_node_trajectories.shape[3] == 6
    assert np.all(np.isfinite(log.plans[:2, 0, 0]))  # five commands planned every slot
    assert log.meta["params"]["L"] == 3  # the scenario's [model] L, what the truth is judged on
    assert json.loads((out / "metrics.json").read_text())["horizon"] == 5
    assert "horizon = 5" in (out / "scenario.toml").read_text()  # it flies again as it flew


def test_run_horizon_flag_sets_the_flown_backends_horizon(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "paper-case2", "--backend", "random", "--horizon", "4", "--slots", "2", "--no-plots", "--out", str(out)]) == 0
    assert capsys.readouterr().out.startswith("paper-case2: backend random, horizon 4, robust constraints")
    assert SimLog.load(out / "log.npz").horizon == 4


def test_an_unset_horizon_is_model_L_and_flies_bit_for_bit_as_before():
    base = load_scenario("paper-case1").with_backend("tree-exact").with_run(slots=4)
    assert base.horizon == 3 and base.planning_params == base.model
    same = base.with_horizon(3)
    assert flight_hash(Simulation(base).run()) == flight_hash(Simulation(same).run())
    longer = base.with_horizon(4)
    assert longer.horizon == 4 and longer.model.L == 3 and longer.planning_params.L == 4


def test_the_memory_estimate_uses_the_horizon_flown(tmp_path, capsys):
    # tree-exact at L = 3 fits; at horizon 6 (K = 9: 531441 sequences per UAV) it is refused before flying
    out = tmp_path / "run"
    assert main(["run", "paper-case1", "--backend", "tree-exact", "--horizon", "6", "--slots", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "planner.tree-exact.memory_limit_gib" in err and "L = 6" in err and "horizon" in err
    assert not out.exists()
    # check: every other backend is estimated at its own horizon
    scenario = _scenario_file(tmp_path, "[planner.tree-paper]\nhorizon = 6")
    assert main(["check", str(scenario)]) == 2
    out_text = capsys.readouterr().out
    assert "REFUSED" in out_text and "tree-paper refused for N = 2 UAVs, M = 3 nodes, L = 6" in out_text
    other = _scenario_file(tmp_path, "[planner.tree-paper]\nhorizon = 6", "other.toml", backend="random")
    assert main(["check", str(other)]) == 0
    estimates = dict(part.strip().split(" ", 1) for part in capsys.readouterr().out.split("memory of the other backends per plan:")[1].split(","))
    assert estimates["tree-paper"].endswith("(refused)") and not estimates["tree-exact"].endswith("(refused)")


@pytest.mark.parametrize("value", ["0", "101", "2.5", '"3"', "true"])
def test_bad_horizon_in_a_table_exits_2_naming_the_key(tmp_path, capsys, value):
    scenario = _scenario_file(tmp_path, f"[planner.nmpc]\nhorizon = {value}")
    assert main(["run", str(scenario), "--slots", "2", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("covert-nmpc: error: planner.nmpc.horizon: must be") and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "args, field",
    [
        (["run", "paper-case1", "--horizon", "0"], "--horizon"),
        (["run", "paper-case1", "--horizon", "x"], "--horizon"),
        (["run", "paper-case1", "--horizon", "3,4"], "--horizon"),
        (["compare", "--backends", "random", "--horizon", "3,3"], "--horizon"),
        (["compare", "--backends", "random", "--horizon", "101"], "--horizon"),
        (["compare", "--backends", "random@L=0"], "--backends"),
        (["compare", "--backends", "random@3"], "--backends"),
        (["compare", "--backends", "nope@L=3"], "--backends"),
        (["shadow", "paper-case1", "--fly", "random", "--shadow", "random@L=-1", "--out", "unused"], "--shadow"),
    ],
)
def test_bad_horizon_flags_exit_2_naming_the_flag(tmp_path, capsys, args, field):
    args = [a if a != "unused" else str(tmp_path / "x") for a in args]
    if args[0] == "compare":
        args += ["--scenarios", "paper-case1", "--seeds", "1", "--slots", "1", "--no-scaling", "--out", str(tmp_path / "c")]
    else:
        args += ["--slots", "1"] + (["--out", str(tmp_path / "r")] if args[0] == "run" else [])
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"covert-nmpc: error: {field}: ") and "Traceback" not in err
    assert not (tmp_path / "c" / "runs").exists()


def test_hybrid_parts_take_the_hybrids_one_horizon():
    text = _with_table(bare_preset_text("paper-case1"), "[planner.hybrid]\nhorizon = 4", backend="hybrid")
    options = parse_scenario(text).planner.options
    assert options.horizon == options.nmpc.horizon == 4
    assert options.tree.horizon == 3  # the tree part's default: the hybrid's horizon, at most 3
    text = _with_table(bare_preset_text("paper-case1"), "[planner.hybrid]\nhorizon = 4\ntree_horizon = 4", backend="hybrid")
    assert parse_scenario(text).planner.options.tree.horizon == 4
    with pytest.raises(InputError) as err:
        parse_scenario(_with_table(bare_preset_text("paper-case1"), "[planner.hybrid.tree]\nhorizon = 4"))
    assert err.value.field == "planner.hybrid.tree.horizon" and "planner.hybrid.horizon" in err.value.message


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_compare_flies_one_backend_at_two_horizons_as_two_cells(tmp_path, capsys):
    out = tmp_path / "compare"
    args = ["compare", "--scenarios", "paper-case2", "--backends", "random", "--horizon", "2,4", "--constraints", "robust",
            "--seeds", "1", "--slots", "2", "--no-scaling", "--workers", "1", "--quiet", "--out", str(out)]
    assert main(args) == 0
    runs = sorted(p.name for p in (out / "runs").iterdir())
    assert runs == ["paper-case2__random@L=2__robust__seed0__k2", "paper-case2__random@L=4__robust__seed0__k2"]
    for name, horizon in zip(runs, (2, 4)):
        assert SimLog.load(out / "runs" / name / "log.npz").horizon == horizon
    rows = _rows(out / "tables" / "metrics.csv")
    assert sorted((r["backend"], r["horizon"]) for r in rows) == [("random", "2"), ("random", "4")]
    report = (out / "report.md").read_text()
    assert "| scenario | backend | horizon | constraints |" in report
    assert "| paper-case2 | random | 2 | robust | 1 |" in report and "| paper-case2 | random | 4 | robust | 1 |" in report
    assert "--horizon 2,4" in (out / "command.txt").read_text()


def test_compare_lane_labels_beside_the_backends_own_horizon(tmp_path, capsys):
    out = tmp_path / "compare"
    common = ["--scenarios", "paper-case2", "--constraints", "robust", "--seeds", "1", "--slots", "2", "--no-scaling",
              "--workers", "1", "--quiet", "--out", str(out)]
    assert main(["compare", "--backends", "random,random@L=5", *common]) == 0
    rows = _rows(out / "tables" / "metrics.csv")
    assert sorted((r["cell"], r["horizon"]) for r in rows) == [
        ("paper-case2__random@L=5__robust__seed0__k2", "5"), ("paper-case2__random__robust__seed0__k2", "3"),
    ]
    # the same flight named twice is refused before any work
    assert main(["compare", "--backends", "random,random@L=3", *common]) == 2
    assert "random and random@L=3 both fly random at horizon 3" in capsys.readouterr().err


def test_claims_judge_a_backend_at_its_shortest_horizon():
    from comparisons.reporting.claims import at_shortest_horizon  # new with horizons
    from tests.support.metrics import run_metrics

    cells = [
        run_metrics("a", "tree-paper", "robust", horizon=h, seed=s) for h in (4, 3) for s in (0, 1)
    ] + [run_metrics("a", "random", "robust")]  # a metrics.json of a version before horizons
    kept = at_shortest_horizon(cells)
    assert [m.horizon for m in kept] == [3, 3, None]


def test_a_log_written_before_horizons_loads_with_its_plans_horizon(tmp_path):
    log = Simulation(load_scenario("paper-case2").with_backend("random").with_run(slots=2)).run()
    del log.meta["horizon"]
    log.save(tmp_path / "log.npz")
    old = SimLog.load(tmp_path / "log.npz")
    assert old.horizon == 3
    assert compute_metrics(old).horizon == 3


def test_solve_plans_an_instance_over_a_shorter_horizon(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "paper-case2", "--backend", "random", "--slots", "1", "--dump-instances", "--no-plots", "--quiet", "--out", str(out)]) == 0
    instance = out / "instances" / "slot0000_uav0.json"
    config = tmp_path / "opts.toml"
    config.write_text("[planner.tree-exact]\nhorizon = 2\n")
    assert main(["solve", str(instance), "--backend", "tree-exact", "--config", str(config), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert np.array(result["controls"]).shape[1] == 2
    config.write_text("[planner.tree-exact]\nhorizon = 4\n")
    assert main(["solve", str(instance), "--backend", "tree-exact", "--config", str(config)]) == 2
    assert "planner.tree-exact.horizon: 4 slots is longer than the instance's horizon L = 3" in capsys.readouterr().err


def test_instance_cut_keeps_the_first_slots():
    log_dir_scenario = load_scenario("paper-case2").with_backend("random").with_horizon(5).with_run(slots=1)
    sim = Simulation(log_dir_scenario)
    records = []
    sim.run(on_slot=records.append)
    long = records[0].instances[0]
    short = long.cut(2)
    assert short.L == 2 and np.array_equal(short.node_trajectories, long.node_trajectories[:, :3])
    assert long.cut(5) is long
    with pytest.raises(InputError):
        long.cut(6)


def test_shadow_lanes_at_their_own_horizons_leave_the_flight_unchanged(tmp_path, capsys):
    out = tmp_path / "shadow"
    args = ["shadow", "paper-case2", "--fly", "random", "--shadow", "random@L=5,tree-exact@L=2", "--slots", "2",
            "--no-plots", "--quiet", "--out", str(out)]
    assert main(args) == 0
    rows = _rows(out / "shadow.csv")
    assert {(r["backend"], r["horizon"]) for r in rows} == {("random", "3"), ("random", "5"), ("tree-exact", "2")}
    plain = Simulation(load_scenario("paper-case2").with_backend("random").with_run(slots=2)).run()
    assert flight_hash(SimLog.load(out / "run" / "log.npz")) == flight_hash(plain)


def test_lane_labels_round_trip():
    from covert_nmpc.planners.horizon import Lane

    assert Lane.parse("nmpc@L=10", "x") == Lane("nmpc", 10) and Lane("nmpc", 10).label == "nmpc@L=10"
    assert Lane.parse("nmpc", "x").label == "nmpc"


def test_compare_refuses_a_lane_beyond_its_memory_limit_before_any_work(tmp_path, capsys):
    # tree-paper at 6 slots (K = 9) needs terabytes: refused with one line, no run directory written
    out = tmp_path / "compare"
    args = ["compare", "--scenarios", "paper-case1", "--backends", "random,tree-paper", "--horizon", "3,6", "--constraints", "robust",
            "--seeds", "1", "--slots", "1", "--no-scaling", "--workers", "2", "--quiet", "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("covert-nmpc: error: planner.tree-paper.memory_limit_gib: tree-paper@L=6 in paper-case1: tree-paper refused")
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_an_input_error_crosses_a_process_pool():
    import pickle

    err = pickle.loads(pickle.dumps(InputError("planner.nmpc.horizon", "must be an integer in 1..100 (slots), got 0")))
    assert isinstance(err, InputError) and err.field == "planner.nmpc.horizon" and str(err).endswith("got 0")


def test_a_backend_at_several_horizons_is_drawn_in_distinct_shades_and_markers():
    from comparisons.reporting.plot_style import backend_style, horizon_style

    styles = [horizon_style("nmpc", rank, 3) for rank in range(3)]
    assert len({s.colour for s in styles}) == 3 and len({s.marker for s in styles}) == 3
    assert styles[-1].colour.lower() == backend_style("nmpc").colour.lower()  # the longest in the backend's colour
    assert styles[0].marker == backend_style("nmpc").marker
    assert horizon_style("nmpc", 0, 1) == backend_style("nmpc")  # one horizon: the usual style
