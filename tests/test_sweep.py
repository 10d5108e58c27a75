"""Sweeps: cells persist as they finish, resume without rework, and the Dask path
gives the same results as the local one."""

from __future__ import annotations

import csv
import json
import os
from dataclasses import replace

import numpy as np
import pytest

from comparisons.reporting.own_claims import all_claims
from comparisons.reporting.report import write_report
from comparisons.reporting.stats import mean_ci
from comparisons.experiments.sweep import (
    PROVENANCE_FILE,
    SWEEP_FILE,
    Cell,
    SweepSpec,
    cell_dir,
    cell_identity,
    flown_scenario,
    reported_cells,
    run_sweep,
)
from covert_nmpc.cli import main
from covert_nmpc.model.specs import SNR
from covert_nmpc.planners import PlanStatus
from covert_nmpc.config.scenario import ConstraintMode, load_scenario, parse_scenario, preset_text, scenario_to_toml
from covert_nmpc.provenance import (
    PACKAGES,
    ROOT,
    SCALING_SOURCES,
    code_fingerprint,
    scaling_code_fingerprint,
    scenario_fingerprint,
    source_fingerprint,
)
from covert_nmpc.sim.log import SimLog

SPEC = SweepSpec(("paper-case2",), ("random",), (ConstraintMode.ROBUST,), (0, 1), slots=4)


def test_sweep_runs_every_cell_once_and_resumes(tmp_path):
    done = []
    results = run_sweep(SPEC, tmp_path, on_done=lambda c, m: done.append(c.id))
    assert len(results) == 2 and len(done) == 2
    stamp = {c.id: os.stat(cell_dir(tmp_path, c) / "log.npz").st_mtime_ns for c in SPEC.cells()}
    # a finished sweep reruns nothing
    again = run_sweep(SPEC, tmp_path)
    assert again == results
    assert {c.id: os.stat(cell_dir(tmp_path, c) / "log.npz").st_mtime_ns for c in SPEC.cells()} == stamp
    # a lost or partial cell is redone, the others are kept
    first, second = SPEC.cells()
    metrics_path = cell_dir(tmp_path, second) / "metrics.json"
    partial = json.loads(metrics_path.read_text())
    partial["complete"] = False
    metrics_path.write_text(json.dumps(partial))
    run_sweep(SPEC, tmp_path)
    assert os.stat(cell_dir(tmp_path, first) / "log.npz").st_mtime_ns == stamp[first.id]
    assert json.loads(metrics_path.read_text())["complete"]


def test_cells_of_other_code_are_rerun(tmp_path):
    """A resumed sweep reuses a cell only if this code computed it (its provenance file)."""
    run_sweep(SPEC, tmp_path)
    first, second = SPEC.cells()
    stamp = os.stat(cell_dir(tmp_path, first) / "log.npz").st_mtime_ns
    provenance = cell_dir(tmp_path, second) / PROVENANCE_FILE
    identity = json.loads(provenance.read_text())
    assert identity == cell_identity(flown_scenario(second)) and identity["code"] == code_fingerprint()
    provenance.write_text(json.dumps({**identity, "code": "computed-by-other-code"}))
    redone = []
    run_sweep(SPEC, tmp_path, on_done=lambda c, m: redone.append(c.id))
    assert json.loads(provenance.read_text()) == identity
    assert os.stat(cell_dir(tmp_path, first) / "log.npz").st_mtime_ns == stamp
    (cell_dir(tmp_path, first) / PROVENANCE_FILE).unlink()  # a run from before provenance was kept
    run_sweep(SPEC, tmp_path)
    assert os.stat(cell_dir(tmp_path, first) / "log.npz").st_mtime_ns != stamp


def _stamp(path):
    """Which file this is: a rewritten file (atomic replace) is a new inode."""
    st = os.stat(path)
    return st.st_ino, st.st_mtime_ns


def _metrics_rows(out):
    with open(out / "tables" / "metrics.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def test_compare_reruns_a_cell_whose_scenario_file_was_edited(tmp_path):
    """Issue 13 (3): after C_db was changed in a scenario file, the same compare reused
    the old cells. The cell's identity includes the scenario as flown."""
    scenario = tmp_path / "mine.toml"
    text = preset_text("paper-case2")
    assert "C_db = 5.0" in text
    scenario.write_text(text)
    out = tmp_path / "cmp"
    args = ["compare", "--scenarios", str(scenario), "--backends", "random", "--constraints", "robust", "--seeds", "1",
            "--slots", "3", "--no-scaling", "--workers", "1", "--out", str(out), "--quiet"]
    assert main(args) == 0
    log = out / "runs" / "mine__random__robust__seed0__k3" / "log.npz"
    first = _stamp(log)
    assert [float(r["C_db"]) for r in _metrics_rows(out)] == [5.0]
    assert main(args) == 0  # nothing changed: nothing reruns
    assert _stamp(log) == first
    scenario.write_text(text.replace("C_db = 5.0", "C_db = 4.0"))
    assert main(args) == 0
    assert _stamp(log) != first
    assert [float(r["C_db"]) for r in _metrics_rows(out)] == [4.0]
    assert "C_db = 4.0" in (log.parent / "scenario.toml").read_text()
    again = _stamp(log)
    assert main(args) == 0 and _stamp(log) == again


def test_the_report_shows_only_the_cells_of_the_last_sweep(tmp_path):
    """Run directories of other settings (here a second seed of an earlier sweep) or of
    another identity are left on disk but out of the report."""
    run_sweep(SPEC, tmp_path)  # seeds 0 and 1
    one_seed = SweepSpec(SPEC.scenarios, SPEC.backends, SPEC.constraints, (0,), SPEC.slots)
    run_sweep(one_seed, tmp_path)
    assert (cell_dir(tmp_path, SPEC.cells()[1]) / "log.npz").exists()  # never lost
    assert [path.name for path, _ in reported_cells(tmp_path)] == [one_seed.cells()[0].id]
    assert "| paper-case2 | random | 3 | robust | 1 |" in write_report(tmp_path).read_text()
    assert [r["cell"] for r in _metrics_rows(tmp_path)] == [one_seed.cells()[0].id]
    # a listed cell whose provenance is not the listed identity (interrupted before its rerun)
    provenance = cell_dir(tmp_path, one_seed.cells()[0]) / PROVENANCE_FILE
    provenance.write_text(json.dumps({"code": "other", "scenario": "other"}))
    assert reported_cells(tmp_path) == []
    # a compare directory of an older version (no sweep file) shows every run
    (tmp_path / SWEEP_FILE).unlink()
    assert len(reported_cells(tmp_path)) == 2


def test_scenario_fingerprint_is_the_scenario_as_flown():
    base = load_scenario("paper-case2")
    flown = base.with_backend("tree-exact", ConstraintMode.ROBUST).with_run(seed=0, slots=5)
    same = scenario_fingerprint(flown)
    assert scenario_fingerprint(load_scenario("paper-case2").with_backend("tree-exact", ConstraintMode.ROBUST).with_run(seed=0, slots=5)) == same
    changed = [
        flown.with_run(seed=1),
        flown.with_run(slots=6),
        base.with_backend("tree-exact", ConstraintMode.NOMINAL).with_run(seed=0, slots=5),
        replace(flown, model=replace(flown.model, C_db=4.0)),
        replace(flown, estimation=replace(flown.estimation, node_margin_growth=flown.estimation.node_margin_growth + 1.0)),
        replace(flown, planner=replace(flown.planner, first_step_safe=not flown.planner.first_step_safe)),
    ]
    assert scenario_fingerprint(parse_scenario(scenario_to_toml(flown))) == same  # a round trip through TOML changes nothing
    text = scenario_to_toml(flown).replace("max_nodes = 500000", "max_nodes = 1000")
    assert "max_nodes = 1000" in text
    changed.append(parse_scenario(text))  # the flown backend's options
    assert len({same, *map(scenario_fingerprint, changed)}) == len(changed) + 1
    # the option tables of backends not flown do not touch the flight
    other = scenario_to_toml(flown).replace('[planner.tree-paper]\ncollision_tie = "later"', '[planner.tree-paper]\ncollision_tie = "earlier"')
    assert 'collision_tie = "earlier"' in other
    assert scenario_fingerprint(parse_scenario(other)) == same


def test_fingerprints_follow_the_sources(tmp_path):
    """The scaling study's code fingerprint also covers its instance generator."""
    for rel in ("covert_nmpc/a.py", "tree_search/b.py", "comparisons/experiments/instances.py", "comparisons/experiments/scaling.py", "comparisons/reporting/report.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(f"# {rel}\n")

    def prints():
        return source_fingerprint(tmp_path, PACKAGES), source_fingerprint(tmp_path, PACKAGES, SCALING_SOURCES)

    code, scaling = prints()
    (tmp_path / "comparisons/reporting/report.py").write_text("# changed\n")
    assert prints() == (code, scaling)
    (tmp_path / "comparisons/experiments/instances.py").write_text("# changed\n")
    assert prints()[0] == code and prints()[1] != scaling
    (tmp_path / "covert_nmpc/a.py").write_text("# changed\n")
    assert prints()[0] != code
    assert scaling_code_fingerprint() == source_fingerprint(ROOT, PACKAGES, SCALING_SOURCES) != code_fingerprint()


def test_process_pool_gives_the_same_logs(tmp_path):
    run_sweep(SPEC, tmp_path / "serial")
    run_sweep(SPEC, tmp_path / "pool", workers=2)
    for cell in SPEC.cells():
        a = SimLog.load(cell_dir(tmp_path / "serial", cell) / "log.npz")
        b = SimLog.load(cell_dir(tmp_path / "pool", cell) / "log.npz")
        np.testing.assert_array_equal(a.uav_states, b.uav_states)
        np.testing.assert_array_equal(a.plans, b.plans)


def test_dask_local_cluster_gives_the_same_logs(tmp_path):
    distributed = pytest.importorskip("distributed", reason="the dask extra is not installed")
    run_sweep(SPEC, tmp_path / "local")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        run_sweep(SPEC, tmp_path / "dask", dask_scheduler=cluster.scheduler_address)
    for cell in SPEC.cells():
        a = SimLog.load(cell_dir(tmp_path / "local", cell) / "log.npz")
        b = SimLog.load(cell_dir(tmp_path / "dask", cell) / "log.npz")
        np.testing.assert_array_equal(a.uav_states, b.uav_states)


def test_random_baseline_is_swept_once_per_seed():
    spec = SweepSpec(("paper-case1",), ("random",), (ConstraintMode.ROBUST, ConstraintMode.NOMINAL), (0,), 5)
    assert [c.constraints for c in spec.cells()] == [ConstraintMode.ROBUST]
    assert Cell("x.toml", "random", ConstraintMode.ROBUST, 3, 5).id == "x__random__robust__seed3__k5"


def test_report_is_redrawn_from_saved_runs(tmp_path, capsys):
    run_sweep(SPEC, tmp_path)
    path = write_report(tmp_path)
    text = path.read_text()
    assert "The paper's claims beside our measurements" in text
    assert "| paper-case2 | random | 3 | robust | 2 |" in text
    assert (tmp_path / "report.html").read_text().startswith("<!DOCTYPE html>")
    assert (tmp_path / "figures" / "paper-case2_min_snr.png").exists()
    (tmp_path / "report.md").unlink()
    assert main(["report", str(tmp_path)]) == 0
    assert (tmp_path / "report.md").read_text() == text


def test_compare_cli_rejects_bad_lists(tmp_path, capsys):
    assert main(["compare", "--backends", "random,simplex", "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert "--backends: unknown value 'simplex'" in capsys.readouterr().err
    assert main(["compare", "--scenarios", "paper-case9", "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert main(["compare", "--seeds", "0", "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert not (tmp_path / "r").exists()


def test_mean_ci():
    ci = mean_ci([1.0, 2.0, 3.0, None, float("nan")])
    assert ci.n == 3 and ci.mean == pytest.approx(2.0)
    # t_{0.975, 2} = 4.303, s = 1, n = 3
    assert ci.high - ci.mean == pytest.approx(4.302652729911275 / np.sqrt(3))
    assert mean_ci([]).fmt() == "n/a"


def test_tidy_tables_have_a_row_per_cell_and_per_uav(tmp_path):
    import csv

    from comparisons.reporting.tidy import parquet_available

    results = run_sweep(SPEC, tmp_path)
    path = write_report(tmp_path)
    tables = tmp_path / "tables"

    def rows(name):
        with open(tables / f"{name}.csv", newline="") as handle:
            return list(csv.DictReader(handle))

    cells = rows("metrics")
    assert len(cells) == len(SPEC.cells()) == 2
    for row in cells:
        m = results[row["cell"]]
        assert (row["scenario"], row["backend"], row["constraints"], int(row["seed"])) == ("paper-case2", "random", "robust", m.seed)
        assert int(row["slots_below_C"]) == m.violations(SNR) and row["complete"] == "True"
        assert float(row["solve_time_median_s"]) == m.solve_time.median_s
        assert float(row["disguise_cumulative_total"]) == m.disguise_cumulative_total
        assert float(row["inverted_flight_s"]) == m.inverted.seconds and float(row["inverted_flight_share"]) == m.inverted.share
    per_uav = rows("metrics_per_uav")
    assert len(per_uav) == 2 * 2 and {r["uav_name"] for r in per_uav} == {"UAV1", "UAV2"}
    first = results[per_uav[0]["cell"]].per_uav[0]
    assert int(per_uav[0]["status_counts_infeasible"]) == first.plans.status[PlanStatus.INFEASIBLE]
    assert float(per_uav[0]["disguise_cumulative"]) == pytest.approx(sum(first.disguise_cumulative_per_node))
    assert float(per_uav[0]["inverted_flight_s"]) == first.inverted.seconds
    per_node = rows("metrics_per_uav_node")
    assert len(per_node) == 2 * 2 * 2
    assert float(per_node[1]["disguise_cumulative"]) == first.disguise_cumulative_per_node[1]
    text = path.read_text()
    assert "tables/metrics.csv" in text and "Every constraint on the truth" in text
    assert ((tables / "metrics.parquet").exists() and "Parquet skipped" not in text) == parquet_available()


def test_parquet_tables_match_the_csv(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow (the parquet extra) is not installed")
    from comparisons.reporting.tidy import Table, write_tables

    table = Table("t", ("a", "b", "c"), ({"a": 1, "b": 2.5, "c": "x"}, {"a": 2, "b": float("nan")}))
    paths, parquet = write_tables([table], tmp_path)
    assert parquet and [p.name for p in paths] == ["t.csv", "t.parquet"]
    back = pq.read_table(tmp_path / "t.parquet").to_pydict()
    assert back == {"a": [1, 2], "b": [2.5, None], "c": ["x", None]}
    assert (tmp_path / "t.csv").read_text() == "a,b,c\n1,2.5,x\n2,,\n"


def test_compare_prints_the_claims_verdicts(tmp_path, capsys):
    out = tmp_path / "cmp"
    args = ["compare", "--scenarios", "paper-case2", "--backends", "random", "--constraints", "robust", "--seeds", "1",
            "--slots", "3", "--no-scaling", "--workers", "1", "--out", str(out)]
    assert main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"report: {out / 'report.md'}"
    rows = all_claims([m for _, m in reported_cells(out)])
    assert lines[2:] == [f"  {row.line()}" for row in rows] and len(rows) == 10  # the paper's 7 and our 3
    assert "  ours vs do-mpc and rockit: not measured (n/a)" in lines  # no peers/peers.json beside the runs
    below = json.loads((out / "runs" / "paper-case2__random__robust__seed0__k3" / "metrics.json").read_text())["slots_below_C"]
    verdict = "held" if below >= 1 else "not held"
    # 1 seed of a 3-slot mission: every verdict drawn from the runs is tentative
    assert f"  random baseline fails (7): {verdict}, tentative (1 seed, 3 slots) (slots below C: paper-case2 {below:.1f})" in lines
    assert "verdicts are tentative (1 seed, 3 slots)" in (out / "report.md").read_text()
    assert "  robust: (7) holds at every slot: not measured (slots below C: n/a)" in lines


def test_report_of_a_missing_directory(tmp_path, capsys):
    missing = tmp_path / "nosuchdir"
    assert main(["report", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [f"covert-nmpc: error: directory: {missing} does not exist"]
    assert not missing.exists()


def test_two_scenario_files_with_one_name_are_refused(tmp_path):
    """Cells are filed under a file's stem: a/x.toml and b/x.toml would overwrite each
    other's run directories, so the sweep refuses them and names both."""
    from covert_nmpc.errors import InputError

    with pytest.raises(InputError, match="rename one") as err:
        SweepSpec(("a/x.toml", "b/x.toml"), ("random",), (ConstraintMode.ROBUST,), (0,), 3)
    assert err.value.field == "--scenarios" and "a/x.toml" in str(err.value) and "b/x.toml" in str(err.value)


def test_a_cell_queued_after_an_interrupt_starts_no_flight(tmp_path):
    from comparisons.experiments.sweep import run_cell, stop_marker

    (cell,) = SweepSpec(("paper-case2",), ("random",), (ConstraintMode.ROBUST,), (0,), slots=2).cells()
    stop = stop_marker(tmp_path, 12345)
    stop.touch()
    with pytest.raises(KeyboardInterrupt, match="not flown: the sweep was interrupted"):
        run_cell(cell, flown_scenario(cell), str(tmp_path), str(stop))
    assert not (tmp_path / "runs").exists()
    assert run_cell(cell, flown_scenario(cell), str(tmp_path), None).slots == 2  # no marker: it flies


def test_an_interrupted_pool_sweep_cancels_the_cells_not_begun(tmp_path):
    # Ctrl-C while the pool runs: the cells not begun are not flown (before, every queued
    # cell was flown before compare stopped), and the stop marker is removed
    from comparisons.experiments.sweep import stop_marker

    spec = SweepSpec(("paper-case2",), ("random",), (ConstraintMode.ROBUST,), tuple(range(30)), slots=2)

    def interrupt(cell, metrics):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path, workers=2, on_done=interrupt)
    flown = [d for d in (tmp_path / "runs").iterdir() if (d / "metrics.json").exists()]
    assert 1 <= len(flown) < 30
    assert not stop_marker(tmp_path, os.getpid()).exists()
    assert not [p.name for p in (tmp_path / "runs").iterdir() if p.name.startswith(".")]  # no half-written directory
