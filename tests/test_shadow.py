"""Shadow mode: every backend on the very instances of one closed-loop run."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest

from comparisons.experiments.shadow import ShadowRecorder, run_shadow
from comparisons.experiments.shadow_data import ShadowData
from comparisons.reporting.figures import save_run_figures
from comparisons.reporting.shadow_report import write_shadow_outputs
from covert_nmpc.cli import main
from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.planners import PlanStatus
from covert_nmpc.sim.log import SimLog
from tests.support.figure_checks import assert_legends_outside, legend_texts

SLOTS = 4


@pytest.fixture(scope="module")
def exact_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("shadow") / "exact"
    scenario = load_scenario("paper-case2").with_run(slots=SLOTS)
    return run_shadow(
        scenario, "tree-exact", ["tree-exact", "tree-paper", "random"], out, figures=save_run_figures, outputs=write_shadow_outputs
    )


def test_a_backend_shadowing_itself_agrees_everywhere(exact_run):
    d = exact_run.data
    assert d.lanes == ["tree-exact (flying)", "tree-exact", "tree-paper", "random"]
    assert d.objective.shape == (SLOTS, 2, 4)
    assert np.all(d.agrees[:, :, 1]) and np.all(d.command_distance[:, :, 1] == 0.0)
    np.testing.assert_array_equal(d.objective[:, :, 1], d.objective[:, :, 0])
    np.testing.assert_array_equal(d.status[:, :, 1], d.status[:, :, 0])
    np.testing.assert_array_equal(d.worst[:, :, 1], d.worst[:, :, 0])


def test_flying_lane_is_what_was_flown(exact_run):
    d = exact_run.data
    log = SimLog.load(exact_run.out_dir / "run" / "log.npz")
    np.testing.assert_allclose(d.objective[:, :, 0], log.objective[:SLOTS], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(d.status[:, :, 0], log.status[:SLOTS])
    np.testing.assert_array_equal(d.solve_time[:, :, 0], log.solve_time[:SLOTS])
    for i in range(2):
        np.testing.assert_array_equal(d.first_command[:, i, 0], log.commands[:SLOTS, i])


def test_exact_search_is_never_below_the_papers_on_the_same_instance(exact_run):
    d = exact_run.data
    both = d.feasible[:, :, 1] & d.feasible[:, :, 2]
    assert both.any()
    assert np.all(d.objective[:, :, 1][both] >= d.objective[:, :, 2][both] - 1e-9)
    optimal = d.status[:, :, 1] == PlanStatus.OPTIMAL.code
    assert np.all(d.feasible[:, :, 1][optimal])


def test_outputs_are_tidy_and_redrawn(exact_run, capsys):
    out = exact_run.out_dir
    with open(out / "shadow.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == SLOTS * 2 * 4
    first = rows[0]
    assert (first["slot"], first["uav"], first["backend"], first["role"], first["agrees"]) == ("0", "0", "tree-exact", "fly", "True")
    assert {r["role"] for r in rows if r["lane"] == "1"} == {"shadow"}
    assert float(first["objective"]) == pytest.approx(exact_run.data.objective[0, 0, 0], rel=1e-15)
    assert "worst_snr_dB" in first and "worst_collision_m" in first
    md = (out / "shadow.md").read_text()
    assert md.count("| lane | horizon L (slots) | slots | first command agrees (%)") == 2
    assert f"| tree-exact | 3 | {SLOTS} | 100.0 |" in md
    for name in ("shadow_objective.png", "shadow_solve_time.png"):
        assert (out / "figures" / name).stat().st_size > 1000
    again = ShadowData.load(out / "shadow.npz")
    np.testing.assert_array_equal(again.objective, exact_run.data.objective)
    (out / "shadow.md").unlink()
    assert main(["report", str(out)]) == 0
    assert (out / "shadow.md").read_text() == md


def test_one_planner_per_uav_and_backend_kept_across_slots():
    scenario = load_scenario("paper-case3").with_run(slots=2)
    recorder = ShadowRecorder(scenario, ["random", "tree-exact"])
    planners = [p for row in recorder.planners for p in row]
    assert len(planners) == 6 and len({id(p) for p in planners}) == 6
    assert [p.context.uav for p in planners] == [0, 0, 1, 1, 2, 2]


def test_random_shadowing_random_draws_the_same_commands(tmp_path):
    scenario = load_scenario("paper-case1").with_run(slots=5)
    outcome = run_shadow(scenario, "random", ["random"], tmp_path / "r")
    assert np.all(outcome.data.agrees)
    np.testing.assert_array_equal(outcome.data.first_command[..., 1, :], outcome.data.first_command[..., 0, :])


def test_nmpc_shadowing_nmpc_follows_the_same_warm_starts(tmp_path):
    # each lane warm-starts from its own previous plan; equal inputs give equal plans
    scenario = load_scenario("paper-case2").with_run(slots=4)
    d = run_shadow(scenario, "nmpc", ["nmpc"], tmp_path / "n").data
    assert np.all(d.agrees[:, :, 1])
    np.testing.assert_array_equal(d.objective[:, :, 1], d.objective[:, :, 0])


def test_interrupted_flight_keeps_the_shadowed_slots(tmp_path):
    def stop(record):
        if record.slot == 2:
            raise KeyboardInterrupt

    scenario = load_scenario("paper-case2").with_run(slots=8)
    outcome = run_shadow(scenario, "random", ["tree-exact"], tmp_path / "cut", outputs=write_shadow_outputs, on_slot=stop)
    assert outcome.data.slots_done == 3 and outcome.data.meta["partial"]
    assert "KeyboardInterrupt" in outcome.error
    assert ShadowData.load(tmp_path / "cut" / "shadow.npz").objective.shape == (3, 2, 2)
    assert "partial" in (tmp_path / "cut" / "shadow.md").read_text()


def test_shadow_cli(tmp_path, capsys):
    out = tmp_path / "s"
    args = ["shadow", "paper-case2", "--fly", "random", "--shadow", "tree-paper", "--slots", "3", "--out", str(out), "--no-plots"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "UAV1: random (flying) (L = 3): agrees 100%, mean J/L" in text and "tree-paper (L = 3): agrees" in text
    assert main(args + ["--quiet"]) == 2
    assert "pass --force" in capsys.readouterr().err
    assert main(args + ["--quiet", "--force"]) == 0
    assert not (out / "figures").exists() and not (out / "run" / "plots").exists()
    bad = tmp_path / "bad"
    assert main(["shadow", "paper-case2", "--fly", "random", "--shadow", "tree-paper,simplex", "--out", str(bad)]) == 2
    assert "--shadow: unknown backend 'simplex'" in capsys.readouterr().err
    assert main(["shadow", "paper-case2", "--fly", "random", "--shadow", "random,random", "--out", str(bad)]) == 2
    assert not bad.exists()


def test_fallback_slots_are_marked_and_the_legend_is_outside(exact_run, tmp_path):
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from comparisons.reporting.shadow_report import lanes_figure

    d = exact_run.data
    fallback = np.zeros_like(d.fallback)
    fallback[1, 0, 0] = fallback[2, 0, 0] = True  # UAV1 flew the fallback at slots 1 and 2
    fallback[3, 1, 2] = True  # UAV2's tree-paper lane returned it at slot 3
    data = dataclasses.replace(d, fallback=fallback)
    fig = lanes_figure(data, data.objective, "J")
    top, bottom = fig.axes[:2]
    tau = float(d.meta["tau"])

    def spans(ax):
        return sorted(round(p.get_x() + p.get_width() / 2, 9) for p in ax.patches if isinstance(p, Rectangle))

    def crosses(ax):
        return [(x, y) for line in ax.get_lines() if line.get_marker() == "X" for x, y in zip(line.get_xdata(), line.get_ydata())]

    assert spans(top) == [1 * tau, 2 * tau] and spans(bottom) == []
    assert crosses(top) == [] and crosses(bottom) == [(3 * tau, data.objective[3, 1, 2])]
    texts = legend_texts(fig)
    assert "flying lane flew the fallback plan" in texts and "a shadow lane returned the fallback plan" in texts
    assert texts[: len(d.lanes)] == [f"{lane} (L = 3)" for lane in d.lanes]
    assert_legends_outside(fig)
    plt.close(fig)
    # every PNG has a PDF beside it
    paths = write_shadow_outputs(data, tmp_path / "s")
    pngs = [p for p in paths if p.suffix == ".png"]
    assert len(pngs) == 2 and all(p.with_suffix(".pdf") in paths and p.with_suffix(".pdf").exists() for p in pngs)


def test_lanes_of_other_horizons_are_compared_per_planned_slot(tmp_path):
    # J (13) sums one term per planned slot: a lane of 6 slots is compared on J/L, and
    # every lane's horizon is in shadow.md, its figure's legend and shadow.csv
    from comparisons.reporting.shadow_report import lanes_figure, per_slot_objective, uav_summary

    scenario = load_scenario("paper-case2").with_run(slots=3)
    out = tmp_path / "h"
    d = run_shadow(scenario, "random", ["random@L=6"], out, outputs=write_shadow_outputs).data
    assert d.meta["horizons"] == [3, 6]
    np.testing.assert_allclose(per_slot_objective(d), d.objective / np.array([3.0, 6.0]), rtol=0, atol=0)
    row = uav_summary(d, 0)[1]
    JL = d.objective[:, 0, 1] / 6.0
    assert row[:2] == ["random@L=6", "6"]
    assert row[5] == f"{np.mean(JL):.3f}" and row[6] == f"{np.mean(JL - d.objective[:, 0, 0] / 3.0):.3f}"
    md = (out / "shadow.md").read_text()
    assert "random (flying) L = 3, random@L=6 L = 6" in md and "is not comparable between them" in md
    with open(out / "shadow.csv", newline="") as handle:
        rows = [r for r in csv.DictReader(handle) if r["lane"] == "1" and r["slot"] == "0" and r["uav"] == "0"]
    assert float(rows[0]["objective_per_slot"]) == pytest.approx(d.objective[0, 0, 1] / 6.0, rel=1e-12)
    fig = lanes_figure(d, per_slot_objective(d), "J/L")
    assert legend_texts(fig)[:2] == ["random (flying) (L = 3)", "random@L=6 (L = 6)"]
