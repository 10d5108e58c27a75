"""The command line: subcommands, exit codes, and output safety."""

from __future__ import annotations

import json

import numpy as np
import pytest

from covert_nmpc.cli import main
from covert_nmpc.model import PlanningInstance, score_plan
from covert_nmpc.sim.log import SimLog


def test_scenarios_lists_and_prints(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("paper-case1", "paper-case2", "paper-case3", "paper-literal", "fixed-wing-case1", "fixed-wing-case2", "fixed-wing-case3"):
        assert name in out
    assert main(["scenarios", "paper-case2"]) == 0
    assert "[[roads]]" in capsys.readouterr().out


def test_check_refuses_paper_literal_with_the_numbers(capsys):
    assert main(["check", "paper-literal"]) == 2
    out = capsys.readouterr().out
    assert "REFUSED" in out and "39.8 m" in out and "Z_min = 60 m" in out
    assert main(["check", "paper-case1"]) == 0


def test_run_writes_a_run_directory(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", "paper-case2", "--backend", "random", "--slots", "8", "--out", str(out), "--quiet"])
    assert rc == 0
    assert capsys.readouterr().out == ""
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["slots"] == 8 and metrics["backend"] == "random" and metrics["complete"]
    log = SimLog.load(out / "log.npz")
    assert log.slots_done == 8
    for name in ("tracks", "altitudes", "min_snr", "cumulative_disguise"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 1000
    assert "backend = \"random\"" in (out / "scenario.toml").read_text()
    # never overwritten without --force, and the old results survive
    before = (out / "metrics.json").read_text()
    assert main(["run", "paper-case2", "--backend", "random", "--slots", "3", "--out", str(out), "--quiet"]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert (out / "metrics.json").read_text() == before
    assert main(["run", "paper-case2", "--backend", "random", "--slots", "3", "--out", str(out), "--quiet", "--force"]) == 0
    assert json.loads((out / "metrics.json").read_text())["slots"] == 3
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_run_refuses_infeasible_scenario_before_flying(tmp_path, capsys):
    out = tmp_path / "lit"
    assert main(["run", "paper-literal", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "39.8 m" in err and "Traceback" not in err
    assert not out.exists()


def test_bad_input_exit_code_2_without_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[model]\nZ_min = 300.0\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("covert-nmpc: error: model.Z_min") and "Traceback" not in err
    assert len(err.splitlines()) == 1  # the InputError's one line (the fuzz tests check the library raises them)
    assert main(["solve", str(tmp_path / "missing.json"), "--backend", "random"]) == 2
    assert len(capsys.readouterr().err.splitlines()) == 1
    (tmp_path / "inst.json").write_text('{"format": "covert-instance/1", "params": {}, "planner": 0, "uavs": [], "nodes": []}')
    assert main(["solve", str(tmp_path / "inst.json"), "--backend", "random"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("covert-nmpc: error: uavs: must be a non-empty list") and len(err.splitlines()) == 1


def test_solve_prints_the_shared_models_objective(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "paper-case1", "--backend", "random", "--slots", "2", "--out", str(out), "--quiet", "--dump-instances", "--no-plots"]) == 0
    path = out / "instances" / "slot0001_uav0.json"  # slot 1, UAV 0 (both counted from 0)
    assert main(["solve", str(path), "--backend", "random", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) >= {"status", "objective", "sequences", "controls", "first_control", "solve_time_s"}
    instance = PlanningInstance.load(path)
    score = score_plan(instance, np.array(result["controls"]))
    assert result["objective"] == pytest.approx(score.objective, rel=1e-12)
    assert result["first_control"] == result["controls"][0][0]
    assert result["status"] == ("feasible" if score.feasible else "infeasible")


def test_solve_refuses_an_instance_without_a_parameter(tmp_path, capsys):
    """An instance file without params.L is broken: exit 2 naming the field, never
    solved with the default L (docs/instances.md, "Required fields")."""
    out = tmp_path / "run"
    assert main(["run", "paper-case1", "--backend", "random", "--slots", "1", "--out", str(out), "--quiet", "--dump-instances", "--no-plots"]) == 0
    data = json.loads((out / "instances" / "slot0000_uav0.json").read_text())
    del data["params"]["L"]
    broken = tmp_path / "no_L.json"
    broken.write_text(json.dumps(data))
    assert main(["solve", str(broken), "--backend", "random"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("covert-nmpc: error: params.L: missing") and "Traceback" not in err


SOLVER_ERROR = '\n[[faults]]\nkind = "solver_error"\nuav = 0\nstart = 2\nduration = 3\n'


def test_run_says_what_flies_and_counts_every_status_with_its_first_message(tmp_path, capsys):
    from covert_nmpc.config.scenario import preset_text
    from covert_nmpc.planners import PlanStatus

    path = tmp_path / "faulty.toml"
    path.write_text(preset_text("paper-case1") + SOLVER_ERROR)
    out = tmp_path / "run"
    assert main(["run", str(path), "--slots", "12", "--no-plots", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "paper-case1: backend tree-paper, horizon 3, robust constraints, 12 slots, seed 1"
    log = SimLog.load(out / "log.npz")
    n = {st: int(np.sum(log.status == st.code)) for st in PlanStatus}
    fallback = int(np.sum(log.fallback))
    assert n[PlanStatus.FAILED] == 3 and n[PlanStatus.INFEASIBLE] >= 1 and fallback == n[PlanStatus.FAILED] + n[PlanStatus.INFEASIBLE]
    assert (
        f"plans of 24 UAV-slots: {n[PlanStatus.OPTIMAL]} optimal, {n[PlanStatus.FEASIBLE]} feasible, "
        f"{n[PlanStatus.INFEASIBLE]} infeasible, 3 failed; fallback flown in {fallback} ({100 * fallback / 24:.1f} %)"
    ) in lines
    given_up = {code: int(np.sum(log.given_up == code)) for code in (1, 2, 3)}
    assert 0 < sum(given_up.values()) <= fallback  # a fallback plan may keep every constraint
    assert f"layer given up (docs/model.md section 7): {given_up[1]} safety, {given_up[2]} surveillance, {given_up[3]} average distance" in lines
    injected = "backend raised RuntimeError: injected solver error (fault solver_error)"
    assert f"  first failed (slot 2, UAV1): {injected}" in lines
    k, h = np.argwhere(log.status == PlanStatus.INFEASIBLE.code)[0]
    assert log.message[k, h] and f"  first infeasible (slot {k}, UAV{h + 1}): {log.message[k, h]}" in lines
    assert all(log.message[s, 0] == injected for s in (2, 3, 4))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status_counts"] == {st.value: n[st] for st in PlanStatus}
    assert metrics["first_messages"]["failed"] == {"slot": 2, "uav": 0, "uav_name": "UAV1", "message": injected}
    assert metrics["fallback_share"] == fallback / 24


def test_run_warns_when_most_uav_slots_flew_the_fallback(tmp_path, capsys):
    from covert_nmpc.config.scenario import preset_text

    path = tmp_path / "no_time.toml"
    text = preset_text("paper-case2").replace("seed = 2\n", "seed = 2\nplan_time_budget = 1e-9\n", 1)
    path.write_text(text)
    assert main(["run", str(path), "--slots", "5", "--no-plots", "--out", str(tmp_path / "a"), "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("covert-nmpc: warning: 10 of 10 UAV-slots (100 %, more than 50 %) flew the fallback plan, not tree-paper's")
    # a run below the threshold says nothing
    assert main(["run", "paper-case2", "--slots", "5", "--no-plots", "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert json.loads((tmp_path / "b" / "metrics.json").read_text())["fallback_share"] <= 0.5
    assert capsys.readouterr().err == ""


def test_fallback_warning_threshold_is_a_strict_share(capsys):
    from covert_nmpc.cli import _warn_fallback
    from covert_nmpc.planners import PlanStatus
    from covert_nmpc.sim.metrics import FALLBACK_WARN_SHARE
    from covert_nmpc.sim.metrics_record import FrozenMap, PlanCounts

    ten = FrozenMap.of({PlanStatus.FEASIBLE: 4, PlanStatus.INFEASIBLE: 6})
    assert PlanCounts(ten, 5, 10).fallback_share == FALLBACK_WARN_SHARE
    _warn_fallback(PlanCounts(ten, 5, 10), "nmpc")
    assert capsys.readouterr().err == ""
    _warn_fallback(PlanCounts(ten, 6, 10), "nmpc")
    assert "6 of 10 UAV-slots (60 %" in capsys.readouterr().err


def test_run_summary_counts_in_the_singular(tmp_path, capsys):
    out = tmp_path / "one"
    assert main(["run", "paper-case1", "--backend", "random", "--slots", "1", "--no-plots", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "random, horizon 3, robust constraints, 1 slot, seed 1" in text
    assert "\n1 slot: min F" in text and "plans of 2 UAV-slots:" in text
    assert "slots 1" not in text


BREAKING = "\n[planner.random]\nkeep_altitude_band = false\n\n[[no_fly]]\ncenter = [80.0, -200.0]\nradius = 60.0\n"


def test_run_summary_shows_every_constraint_on_the_truth(tmp_path, capsys):
    """The summary's truth block: every constraint's count on the true positions (the
    theta envelope counted by hand from the log), the windows' length W, and the time
    beyond abs(theta) = pi/2 as UAV-seconds and share of the flight time."""
    from covert_nmpc.config.scenario import preset_text

    path = tmp_path / "breaking.toml"
    path.write_text(preset_text("paper-case1").replace("fading = 1.0", "fading = 1.0\ntheta_max = 0.15") + BREAKING)
    out = tmp_path / "run"
    assert main(["run", str(path), "--backend", "random", "--slots", "30", "--no-plots", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    m = json.loads((out / "metrics.json").read_text())
    log = SimLog.load(out / "log.npz")
    assert m["flight_path_violations"] == int(np.sum(np.abs(log.uav_states[1:, :, 3]) > 0.15)) > 0
    assert m["no_fly_violations"] > 0 and m["altitude_violations"] > 0 and m["slots_below_C"] > 0
    block = lines.index("run directory: " + str(out)) + 2
    assert lines[block] == (
        f"on the truth: altitude violations {m['altitude_violations']}, slots below C {m['slots_below_C']}, "
        f"slots below S0 {m['slots_below_S0']}, avg-distance windows violated {m['avg_distance_windows_violated']} (W = 3 slots), "
        f"theta-envelope violations {m['flight_path_violations']}, no-fly entries {m['no_fly_violations']}, "
        f"operating-area exits {m['keep_in_violations']}, instants beyond sensing range {m['sensing_range_violations']}"
    )
    assert m["flight_time_s"] == 60.0 and 0 < m["inverted_flight_s"] < 60.0
    c = m["truth_causes"]["at_instants"]
    assert lines[block + 1] == f"  by cause (first that applies): fault 0, fallback 0, disagreement {c['disagreement']}, estimation {c['estimation']}"
    judged = ("altitude_violations", "slots_below_C", "slots_below_S0", "avg_distance_windows_violated", "flight_path_violations", "no_fly_violations")
    assert c["disagreement"] + c["estimation"] == sum(m[k] for k in judged)  # the random baseline flies no fallback
    between = m["truth_causes"]["between_instants"]
    assert lines[block + 2].startswith(f"  between instants (10 samples per slot): {between['disagreement'] + between['sampling']}")
    assert lines[block + 3] == (
        f"  inverted flight (abs(theta) > pi/2): {m['inverted_flight_s']:.1f} of 60.0 UAV-s "
        f"({100 * m['inverted_flight_s'] / 60.0:.1f} % of flight time)"
    )
    energy = ", ".join(f"{u['name']} {u['energy_J'] / 1e3:.1f} kJ ({u['mean_power_W']:.0f} W)" for u in m["per_uav"])
    assert lines[block + 4] == f"  propulsion energy (docs/model.md section 15): {energy}"
    assert lines[block + 5].startswith("plans of 60 UAV-slots: 0 optimal, 0 feasible, 60 infeasible, 0 failed; fallback flown in 0")


def test_presets_fly_the_papers_method():
    from covert_nmpc.config.scenario import load_scenario, preset_names
    from covert_nmpc.model.formulation import Formulation, TerminalSet

    paper = ["paper-case1", "paper-case2", "paper-case3", "paper-literal"]
    fixed_wing = ["fixed-wing-case1", "fixed-wing-case2", "fixed-wing-case3"]
    assert sorted(preset_names()) == fixed_wing + paper
    for name in paper:
        planner = load_scenario(name).planner
        assert (planner.backend, planner.formulation, planner.terminal) == ("tree-paper", Formulation.PAPER, TerminalSet.NONE), name
    for name in fixed_wing:  # the project's formulation, flown by the exact tree search
        planner = load_scenario(name).planner
        assert (planner.backend, planner.formulation, planner.terminal) == ("tree-exact", Formulation.CONSISTENT, TerminalSet.LEVEL_OFF), name


def test_default_run_directories_of_different_scenarios_never_collide(tmp_path, monkeypatch, capsys):
    import hashlib

    from covert_nmpc.config.scenario import preset_text

    monkeypatch.chdir(tmp_path)
    (tmp_path / "edited").mkdir()
    edited = tmp_path / "edited" / "paper-case2.toml"  # an edited copy: same file stem, same [scenario] name
    edited.write_text(preset_text("paper-case2").replace("S = 160.0", "S = 150.0", 1))
    args = ["--backend", "random", "--slots", "2", "--no-plots", "--quiet"]
    assert main(["run", "paper-case2", *args]) == 0
    assert main(["run", str(edited), *args]) == 0
    assert main(["run", str(edited), "--seed", "5", *args]) == 0
    dirs = sorted((tmp_path / "runs").iterdir())
    assert len(dirs) == 3
    for d in dirs:  # <stem>-<backend>-<constraints>-seed<seed>-<8 hex digits of the scenario flown>
        digest = hashlib.sha256((d / "scenario.toml").read_bytes()).hexdigest()[:8]
        seed = SimLog.load(d / "log.npz").meta["seed"]
        assert d.name == f"paper-case2-random-robust-seed{seed}-{digest}"
    # the same scenario again finds its own directory
    assert main(["run", "paper-case2", *args]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    # a file is named by its stem
    (tmp_path / "mine.toml").write_text(preset_text("paper-case2"))
    assert main(["run", "mine.toml", *args]) == 0
    assert len(list((tmp_path / "runs").glob("mine-random-robust-seed2-*"))) == 1


def test_dumped_instances_count_slots_and_uavs_from_0(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "paper-case3", "--backend", "random", "--slots", "2", "--out", str(out), "--quiet", "--dump-instances", "--no-plots"]) == 0
    files = sorted(p.name for p in (out / "instances").iterdir())
    assert files == [f"slot{k:04d}_uav{i}.json" for k in range(2) for i in range(3)]
    log = SimLog.load(out / "log.npz")
    for k in range(2):
        for i in range(3):
            instance = PlanningInstance.load(out / "instances" / f"slot{k:04d}_uav{i}.json")
            assert instance.meta["slot"] == k and instance.meta["uav_ids"][instance.planner] == i
            np.testing.assert_array_equal(instance.uav_states, log.est_uav_states[k, i])


def test_a_refused_run_says_only_why(tmp_path, capsys):
    """The 'backend ... flies' line comes after the checks: a refused scenario prints
    only the refusal (it printed that it flew and then that it was refused)."""
    assert main(["run", "paper-literal", "--slots", "2", "--no-plots", "--out", str(tmp_path / "r")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.startswith("covert-nmpc: error:")
    assert not (tmp_path / "r").exists()
