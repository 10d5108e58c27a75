"""Scaling study: operation counts, cells and their states, the largest team within tau."""

from __future__ import annotations

import csv
import json

import pytest

from comparisons.experiments.scaling import (
    CRASHED,
    MEASURED,
    REFUSED,
    SKIPPED,
    TIMEOUT,
    CellResult,
    ScalingResult,
    ScalingSpec,
    ensure_scaling,
    operation_count,
    run_scaling,
    total_cells,
)
from comparisons.reporting.scaling_report import largest_team_rows, scaling_table
from comparisons.reporting.tidy import csv_text
from covert_nmpc.cli import main
from covert_nmpc.model import ModelParams


def test_operation_count_of_section_iv_a():
    p = ModelParams()  # K = 9, L = 3
    assert operation_count(p, 2, 3) == (2 + 3 * 3) + 3 * 9**6
    assert operation_count(ModelParams(n_phi=2), 1, 1) == (1 + 3) + 15**3
    counts = [[operation_count(p, n, m) for m in range(1, 6)] for n in range(1, 6)]
    for n in range(5):
        assert all(a < b for a, b in zip(counts[n], counts[n][1:]))  # about linear in M
    for m in range(5):
        column = [counts[n][m] for n in range(5)]
        assert all(b > 700 * a for a, b in zip(column, column[1:]))  # a factor K^L = 729 per UAV


def test_brute_force_is_refused_where_it_refuses():
    spec = ScalingSpec(("tree-brute",), (1, 3), (1,), repeats=1, team_nodes=1, team_max_uavs=3)
    result = run_scaling(spec)
    small, large = result.cell("tree-brute", 1, 1), result.cell("tree-brute", 3, 1)
    assert small.state == MEASURED and len(small.times_s) == 1 and small.statuses[0] in ("optimal", "infeasible")
    assert large.state == REFUSED and "refused" in large.note and large.median_s != large.median_s  # NaN
    assert result.largest_team("tree-brute", 1, 1e9) == 1
    rows = {(r["n_uavs"], r["n_nodes"]): r for r in scaling_table(result).rows}
    assert rows[3, 1]["median_s"] is None and rows[3, 1]["failed"] == 1 and rows[3, 1]["within_tau"] is None


def test_a_plan_over_the_timeout_is_abandoned_and_bigger_cells_skipped():
    spec = ScalingSpec(("random",), (1, 2), (1, 2), repeats=1, setup_timeout_s=1e-4, team_nodes=1, team_max_uavs=2)
    result = run_scaling(spec)
    assert result.cell("random", 1, 1).state == TIMEOUT
    for n, m in ((1, 2), (2, 1), (2, 2)):
        cell = result.cell("random", n, m)
        assert cell.state == SKIPPED and "N = 1, M = 1 was timeout" in cell.note


def test_a_worker_that_dies_is_reported_and_stops_bigger_cells():
    spec = ScalingSpec(("no-such-backend",), (1, 2), (1,), repeats=1, team_nodes=1, team_max_uavs=2)
    result = run_scaling(spec)  # the worker's make_planner raises: the process exits
    first = result.cell("no-such-backend", 1, 1)
    assert first.state == CRASHED and "died during the warm-up" in first.note
    assert result.cell("no-such-backend", 2, 1).state == SKIPPED


def _result(times: dict[tuple[int, int], float], states: dict | None = None) -> ScalingResult:
    spec = ScalingSpec(("x",), (1, 2, 3), (1, 2), repeats=1, team_nodes=2, team_max_uavs=5)
    cells = [CellResult("x", n, m, (states or {}).get((n, m), MEASURED), [t], ["optimal"]) for (n, m), t in times.items()]
    return ScalingResult(spec, ModelParams(), cells)


def test_largest_team_within_tau():
    r = _result({(1, 1): 0.1, (2, 1): 0.5, (3, 1): 2.0, (1, 2): 0.1, (2, 2): 0.2, (3, 2): 0.3, (4, 2): 0.9, (5, 2): 1.5})
    assert r.largest_team("x", 1, 1.0) == 2
    assert r.largest_team("x", 2, 1.0) == 4
    header, rows = largest_team_rows(r)
    assert rows == [["x", "2", "4", "900", "1.5e+03"]]
    r = _result({(1, 1): 2.0, (2, 1): 0.1, (1, 2): 0.1, (2, 2): 0.1, (3, 2): 0.1}, {(2, 2): REFUSED})
    assert r.largest_team("x", 1, 1.0) is None  # a faster larger team does not count
    assert r.largest_team("x", 2, 1.0) == 1
    r = _result({(1, 1): 0.1, (1, 2): 0.1, (2, 2): 0.1, (3, 2): 0.1})
    assert largest_team_rows(r)[1][0][2] == ">= 3 (largest tried)"


def test_scaling_table_and_reuse(tmp_path):
    spec = ScalingSpec(("random",), (1, 2), (1, 3), repeats=2, team_nodes=1, team_max_uavs=2)
    result, ran = ensure_scaling(tmp_path, spec)
    assert ran and (tmp_path / "scaling.json").exists()
    again, ran = ensure_scaling(tmp_path, spec)
    assert not ran and [c.times_s for c in again.cells] == [c.times_s for c in result.cells]
    saved = json.loads((tmp_path / "scaling.json").read_text())
    saved["meta"]["code"] = "computed-by-other-code"  # a study of other code is not reused
    (tmp_path / "scaling.json").write_text(json.dumps(saved))
    assert ensure_scaling(tmp_path, spec)[1]
    rows = list(csv.DictReader(csv_text(scaling_table(again)).splitlines()))
    assert len(rows) == 4
    counts = {(int(r["n_uavs"]), int(r["n_nodes"])): int(r["operation_count"]) for r in rows}
    assert counts[1, 1] < counts[1, 3] < counts[2, 1] < counts[2, 3]
    assert all(int(r["repeats"]) == 2 for r in rows)
    with pytest.raises(ValueError, match="team_nodes"):
        ScalingSpec(("random",), (1,), (1, 3), team_nodes=2)


def test_compare_quick_runs_the_reduced_study_into_the_report(tmp_path):
    out = tmp_path / "cmp"
    args = ["compare", "--quick", "--scenarios", "paper-case2", "--backends", "random", "--seeds", "1", "--slots", "3"]
    assert main(args + ["--scaling-backends", "random", "--out", str(out), "--quiet"]) == 0
    text = (out / "report.md").read_text()
    assert "## Plan time against N and M (Fig. 8)" in text and "fig8_scaling.png" in text
    assert (out / "figures" / "fig8_scaling.png").exists()
    with open(out / "tables" / "scaling.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    grid = [r for r in rows if int(r["n_uavs"]) <= 3]
    assert len(grid) == 9 and {r["backend"] for r in rows} == {"random"}
    assert "--scaling-backends random" in text and "--quick" in text
    assert main(args + ["--scaling-backends", "simplex", "--out", str(tmp_path / "bad"), "--quiet"]) == 2
    assert not (tmp_path / "bad").exists()


def test_progress_reaches_the_total_when_cells_are_skipped_or_reused(tmp_path):
    """Issue 13 (11): the bar stopped at 69/72 (the team sizes a search did not need
    were not counted)."""
    stopped = ScalingSpec(("random",), (1, 2), (1, 2), repeats=1, setup_timeout_s=1e-4, team_nodes=1, team_max_uavs=4)
    steps: list[int] = []
    result = run_scaling(stopped, on_progress=steps.append)
    assert len(result.cells) == 4 and total_cells(stopped) == 6  # the team search (N = 3, 4) stopped at once
    assert sum(steps) == 6 and steps == [1, 1, 1, 1, 2]
    searched = ScalingSpec(("random",), (1,), (1,), repeats=1, team_nodes=1, team_max_uavs=3)
    steps = []
    result, ran = ensure_scaling(tmp_path, searched, on_progress=steps.append)
    assert ran and len(result.cells) == 3 and steps == [1, 1, 1] == [1] * total_cells(searched)
    steps = []
    assert not ensure_scaling(tmp_path, searched, on_progress=steps.append)[1]
    assert steps == [3]  # a reused study counts all its cells


def _study(backends=("tree-paper", "tree-exact", "tree-brute")) -> ScalingResult:
    """A saved-looking study: tree-brute refused at N = 2, tree-exact timed out at N = 2, M = 2
    (and so skipped N = 3 at M = 2), the team search at M = 2 up to N = 3."""
    spec = ScalingSpec(backends, (1, 2), (1, 2), repeats=1, team_nodes=2, team_max_uavs=3, plan_timeout_s=10.0)
    states = {("tree-brute", 2, 1): REFUSED, ("tree-brute", 2, 2): REFUSED, ("tree-exact", 2, 2): TIMEOUT, ("tree-exact", 3, 2): SKIPPED}
    cells = []
    for b in backends:
        for n, m in ((1, 1), (1, 2), (2, 1), (2, 2), (3, 2)):
            state = states.get((b, n, m), MEASURED)
            cells.append(CellResult(b, n, m, state, [0.001 * n * m] if state == MEASURED else [], ["optimal"] if state == MEASURED else []))
    return ScalingResult(spec, ModelParams(), cells)


def _marks(ax, marker: str) -> list[float]:
    """x of the points drawn with ``marker`` and no line (the state marks)."""
    return sorted(x for line in ax.get_lines() if line.get_marker() == marker and line.get_linestyle() == "None" for x in line.get_xdata())


def test_scaling_figure_marks_cells_without_a_time_and_has_no_empty_panel():
    import matplotlib.pyplot as plt

    from comparisons.reporting.scaling_report import scaling_figure
    from tests.support.figure_checks import assert_legends_outside, legend_texts

    fig = scaling_figure(_study())
    panels = {ax.get_title(): ax for ax in fig.axes if ax.get_title()}
    assert set(panels) == {"tree-paper", "tree-exact", "tree-brute", "against N at M = 2", "operation count"}
    assert _marks(panels["tree-brute"], "x") == [1, 2]  # refused at N = 2 for M = 1, 2
    assert _marks(panels["tree-exact"], "^") == [2]  # timed out at N = 2, M = 2
    assert _marks(panels["against N at M = 2"], "x") == [2]
    assert _marks(panels["against N at M = 2"], "^") == [2] and _marks(panels["against N at M = 2"], "o") == [3]
    assert _marks(panels["tree-paper"], "x") == [] and _marks(panels["tree-paper"], "^") == []
    texts = legend_texts(fig)
    assert "refused (beyond the backend's limit)" in texts and "timed out (a plan over 10 s)" in texts
    assert "skipped (a smaller cell over 5 s)" in texts and "$N$ = 1" in texts and "tree-brute" in texts
    # six grid slots for five panels: the spare one holds the legend, none is left empty
    assert len([ax for ax in fig.axes if not ax.get_title()]) == 1
    spare = next(ax for ax in fig.axes if not ax.get_title())
    assert spare.get_legend() is not None and not spare.axison
    for ax in fig.axes:
        assert ax.get_lines() or ax.get_legend() is not None
    legend = spare.get_legend()
    assert min(t.get_fontsize() for t in legend.get_texts()) >= 8
    assert_legends_outside(fig)
    _assert_one_encoding_per_legend(fig)
    plt.close(fig)


def _assert_one_encoding_per_legend(fig) -> None:
    """The colours of N and those of the backends are in legends of their own."""
    from tests.support.figure_checks import legends

    found = legends(fig)
    assert len(found) == 2
    by_n, by_backend = ([t.get_text() for t in legend.get_texts()] for legend in found)
    assert by_n and all(text.startswith("$N$ = ") for text in by_n)
    assert not any(text.startswith("$N$") for text in by_backend) and "tree-brute" in by_backend
    assert found[0].get_title().get_text().startswith("UAVs $N$") and found[1].get_title().get_text().startswith("backends")


def test_scaling_figure_with_every_slot_used_has_its_legend_below(tmp_path):
    import matplotlib.pyplot as plt
    from PIL import Image

    from comparisons.reporting.scaling_report import plot_scaling, scaling_figure
    from tests.support.figure_checks import assert_legends_outside

    result = _study(("tree-paper", "tree-exact", "tree-brute", "random"))
    fig = scaling_figure(result)
    assert len(fig.axes) == 6 and len(fig.legends) == 2
    assert_legends_outside(fig)
    _assert_one_encoding_per_legend(fig)
    plt.close(fig)
    png = plot_scaling(result, tmp_path / "fig8_scaling.png")
    assert png.with_suffix(".pdf").exists()
    with Image.open(png) as im:
        assert im.info["dpi"][0] == pytest.approx(300, abs=0.5)
