"""Sweeps: cells persist as they finish, resume without rework, and the Dask path
gives the same results as the local one."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from comparisons.report import write_report
from comparisons.stats import mean_ci
from comparisons.sweep import PROVENANCE_FILE, Cell, SweepSpec, cell_dir, run_sweep
from covert_nmpc.cli import main
from covert_nmpc.config.scenario import ConstraintMode
from covert_nmpc.provenance import code_fingerprint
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
    assert json.loads(provenance.read_text()) == {"code": code_fingerprint()}
    provenance.write_text(json.dumps({"code": "computed-by-other-code"}))
    redone = []
    run_sweep(SPEC, tmp_path, on_done=lambda c, m: redone.append(c.id))
    assert json.loads(provenance.read_text()) == {"code": code_fingerprint()}
    assert os.stat(cell_dir(tmp_path, first) / "log.npz").st_mtime_ns == stamp
    (cell_dir(tmp_path, first) / PROVENANCE_FILE).unlink()  # a run from before provenance was kept
    run_sweep(SPEC, tmp_path)
    assert os.stat(cell_dir(tmp_path, first) / "log.npz").st_mtime_ns != stamp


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
    assert "| paper-case2 | random | robust | 2 |" in text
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

    from comparisons.tidy import parquet_available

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
        assert (row["scenario"], row["backend"], row["constraints"], int(row["seed"])) == ("paper-case2", "random", "robust", m["seed"])
        assert int(row["slots_below_C"]) == m["slots_below_C"] and row["complete"] == "True"
        assert float(row["solve_time_median_s"]) == m["solve_time"]["median_s"]
        assert float(row["disguise_cumulative_total"]) == m["disguise_cumulative_total"]
    per_uav = rows("metrics_per_uav")
    assert len(per_uav) == 2 * 2 and {r["uav_name"] for r in per_uav} == {"UAV1", "UAV2"}
    first = results[per_uav[0]["cell"]]["per_uav"][0]
    assert int(per_uav[0]["status_counts_infeasible"]) == first["status_counts"]["infeasible"]
    assert float(per_uav[0]["disguise_cumulative"]) == pytest.approx(sum(first["disguise_cumulative_per_node"]))
    per_node = rows("metrics_per_uav_node")
    assert len(per_node) == 2 * 2 * 2
    assert float(per_node[1]["disguise_cumulative"]) == first["disguise_cumulative_per_node"][1]
    text = path.read_text()
    assert "tables/metrics.csv" in text
    assert ((tables / "metrics.parquet").exists() and "Parquet skipped" not in text) == parquet_available()


def test_parquet_tables_match_the_csv(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow (the parquet extra) is not installed")
    from comparisons.tidy import Table, write_tables

    table = Table("t", ("a", "b", "c"), ({"a": 1, "b": 2.5, "c": "x"}, {"a": 2, "b": float("nan")}))
    paths, parquet = write_tables([table], tmp_path)
    assert parquet and [p.name for p in paths] == ["t.csv", "t.parquet"]
    back = pq.read_table(tmp_path / "t.parquet").to_pydict()
    assert back == {"a": [1, 2], "b": [2.5, None], "c": ["x", None]}
    assert (tmp_path / "t.csv").read_text() == "a,b,c\n1,2.5,x\n2,,\n"
