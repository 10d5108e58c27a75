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
    for name in ("paper-case1", "paper-case2", "paper-case3", "paper-literal"):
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
    assert main(["solve", str(tmp_path / "missing.json"), "--backend", "random"]) == 2
    (tmp_path / "inst.json").write_text('{"format": "covert-instance/1", "params": {}, "planner": 0, "uavs": [], "nodes": []}')
    assert main(["solve", str(tmp_path / "inst.json"), "--backend", "random"]) == 2
    assert "uavs: must be a non-empty list" in capsys.readouterr().err


def test_solve_prints_the_shared_models_objective(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "paper-case1", "--backend", "random", "--slots", "2", "--out", str(out), "--quiet", "--dump-instances", "--no-plots"]) == 0
    path = out / "instances" / "slot0001_uav1.json"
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
    data = json.loads((out / "instances" / "slot0000_uav1.json").read_text())
    del data["params"]["L"]
    broken = tmp_path / "no_L.json"
    broken.write_text(json.dumps(data))
    assert main(["solve", str(broken), "--backend", "random"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("covert-nmpc: error: params.L: missing") and "Traceback" not in err
