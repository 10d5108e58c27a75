"""Figures of runs and of the comparison report: files, resolution, legends, styles, bands."""

from __future__ import annotations

import json
import os
import stat

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from PIL import Image

from comparisons.reporting import figures as figs
from comparisons.reporting.report import write_report
from comparisons.reporting.stats import mean_ci
from covert_nmpc.config.scenario import ConstraintMode, load_scenario
from covert_nmpc.model import ModelParams
from covert_nmpc.runs import run_scenario
from covert_nmpc.sim.log import SimLog
from tests.support.figure_checks import assert_legends_outside, legend_texts, renderer

SLOTS = 6
#: Print resolution every PNG must have (comparisons.reporting.plot_style.PRINT_DPI).
DPI = 300


@pytest.fixture
def ps():
    """The style module (imported here, so that each test fails on its own without it)."""
    from comparisons.reporting import plot_style

    return plot_style


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def _fly(root, backend: str, constraints: str, seed: int, scenario: str = "paper-case1"):
    s = load_scenario(scenario).with_backend(backend, ConstraintMode(constraints)).with_run(slots=SLOTS, seed=seed)
    name = f"{scenario}__{backend}__{constraints}__seed{seed}__k{SLOTS}"
    run_scenario(s, root / "runs" / name)
    return root / "runs" / name


@pytest.fixture(scope="module")
def compare_dir(tmp_path_factory):
    """A small compare directory: tree-paper robust (3 seeds) and nominal (2 seeds), random (1 seed)."""
    root = tmp_path_factory.mktemp("cmp")
    for seed in range(3):
        _fly(root, "tree-paper", "robust", seed)
    for seed in range(2):
        _fly(root, "tree-paper", "nominal", seed)
    _fly(root, "random", "robust", 0)
    return root


def _logs(root, backend: str, constraints: str) -> list[SimLog]:
    paths = sorted((root / "runs").glob(f"*__{backend}__{constraints}__seed*"))
    return [SimLog.load(p / "log.npz") for p in paths]


def test_run_figures_are_print_resolution_with_a_vector_copy_and_the_usual_mode(compare_dir, tmp_path):
    run = sorted((compare_dir / "runs").glob("*tree-paper__robust__seed0*"))[0]
    log = SimLog.load(run / "log.npz")
    pngs = figs.save_run_figures(log, tmp_path / "plots")
    assert [p.name for p in pngs] == ["tracks.png", "altitudes.png", "min_snr.png", "cumulative_disguise.png"]
    for png in pngs:
        pdf = png.with_suffix(".pdf")
        assert pdf.read_bytes()[:5] == b"%PDF-"
        with Image.open(png) as im:
            assert im.info["dpi"][0] == pytest.approx(DPI, abs=0.5)
            assert im.size[0] >= 4 * DPI  # at least 4 in wide at print resolution
        assert _mode(png) == _mode(pdf) == _mode(run / "log.npz") == _mode(run / "metrics.json")
    assert not list((tmp_path / "plots").glob(".*"))  # no temporary file left


def test_tracks_name_every_node_and_uav_and_explain_the_markers(compare_dir):
    log = _logs(compare_dir, "tree-paper", "robust")[0]
    fig = figs.run_figure(log, "tracks")
    texts = legend_texts(fig)
    for name in log.meta["node_names"] + log.meta["uav_names"]:
        assert name in texts
    assert len(log.meta["node_names"]) == 3
    assert "start" in texts and "end" in texts and "every 1 s (labels: $t$ [s])" in texts
    ax = fig.axes[0]
    # time marks along each UAV track, labelled with their times (s)
    labels = [a.get_text() for a in ax.texts]
    assert set(labels) <= {str(k) for k in range(1, SLOTS)} and len(labels) >= 4
    marks = [line for line in ax.get_lines() if line.get_marker() == "o" and len(line.get_xdata()) == SLOTS - 1]
    assert len(marks) == len(log.meta["uav_names"])
    assert_legends_outside(fig)
    plt.close(fig)


def test_tracks_limits_are_the_data_box_with_a_margin(compare_dir):
    log = _logs(compare_dir, "tree-paper", "robust")[0]
    fig = figs.run_figure(log, "tracks")
    ax = fig.axes[0]
    xy = np.concatenate([log.uav_states[:, :, :2].reshape(-1, 2), log.node_positions[:, :, :2].reshape(-1, 2)])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    span = float(np.max(hi - lo))
    for (a, b), l, h in zip((ax.get_xlim(), ax.get_ylim()), lo, hi):
        assert a < l and b > h  # every point inside the frame
        assert l - a <= 0.07 * span and b - h <= 0.07 * span  # no empty space beyond the margin
    assert ax.get_aspect() == 1.0
    assert figs.track_limits([log]) == (ax.get_xlim(), ax.get_ylim())
    plt.close(fig)


def test_altitude_band_is_labelled_and_inside_the_frame(compare_dir):
    log = _logs(compare_dir, "tree-paper", "robust")[0]
    p = ModelParams(**log.meta["params"])
    fig = figs.run_figure(log, "altitudes")
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    assert lo < p.Z_min - 5 and hi > p.Z_max + 5
    renderer(fig)
    band_labels = [t.get_text() for a in ax.child_axes for t in a.get_yticklabels()]
    assert band_labels == [rf"$Z_{{\min}}$ = {p.Z_min:g}", rf"$Z_{{\max}}$ = {p.Z_max:g}"]
    assert_legends_outside(fig)
    plt.close(fig)


def test_backends_and_constraint_modes_are_told_apart_by_more_than_colour(ps):
    paper, exact = ps.line_kwargs("tree-paper", "robust", 90), ps.line_kwargs("tree-exact", "robust", 90)
    assert paper["marker"] != exact["marker"] and paper["color"] != exact["color"]
    assert paper["markevery"] != exact["markevery"]  # markers never on the same points
    assert paper["zorder"] > exact["zorder"]  # where the lines coincide, tree-paper is on top
    nominal = ps.line_kwargs("tree-paper", "nominal", 90)
    assert nominal["ls"] != paper["ls"] and {paper["ls"], nominal["ls"]} == {"-", "--"}
    assert ps.line_kwargs("random", "robust", 90)["ls"] == ":"


def test_min_snr_is_the_seed_mean_with_a_band_from_three_seeds(compare_dir):
    robust = figs.RunGroup.of(_logs(compare_dir, "tree-paper", "robust"))
    nominal = figs.RunGroup.of(_logs(compare_dir, "tree-paper", "nominal"))
    single = figs.RunGroup.of(_logs(compare_dir, "random", "robust"))
    assert (len(robust.logs), len(nominal.logs), len(single.logs)) == (figs.MIN_SEEDS_FOR_INTERVAL, 2, 1)
    fig = figs.series_figure([robust, nominal, single], figs.plot_min_snr, "t")
    ax = fig.axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    label = "tree-paper, robust (mean of n = 3 seeds, shaded: 95 % t-interval of the mean)"
    assert label in lines
    assert "tree-paper, nominal (mean of n = 2 seeds, no band)" in lines
    assert "random (ignores constraints) (seed 0)" in lines
    assert lines[label].get_linestyle() == "-" and lines["tree-paper, nominal (mean of n = 2 seeds, no band)"].get_linestyle() == "--"
    # the line is the mean over seeds; one band, from the three seeds, and it is their t-interval
    t, Y = figs.stack_over_seeds(robust.logs, figs.min_snr_of)
    np.testing.assert_allclose(lines[label].get_ydata(), Y.mean(axis=0))
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 1
    ys = bands[0].get_paths()[0].vertices[:, 1]
    k = int(np.argmax(np.std(Y, axis=0)))  # the instant where the seeds differ most
    ci = mean_ci(Y[:, k])
    assert np.isclose(ys, ci.low).any() and np.isclose(ys, ci.high).any() and ci.high > ci.low
    # C marked in the legend and on the axis
    params = ModelParams(**robust.logs[0].meta["params"])
    assert f"threshold $C$ = {params.C_db:g} dB" in legend_texts(fig)
    assert any(a.get_text() == f"$C$ = {params.C_db:g} dB" for a in ax.texts)
    assert ax.get_ylabel() == r"$\min_j F_j$ [dB]" and ax.get_xlabel() == r"time $t$ [s]"
    assert_legends_outside(fig)
    plt.close(fig)


def test_cumulative_disguise_is_per_uav_and_node_with_its_unit(compare_dir):
    logs = _logs(compare_dir, "tree-paper", "robust")
    for log, path in zip(logs, sorted((compare_dir / "runs").glob("*tree-paper__robust__*"))):
        t, y = figs.cumulative_disguise_of(log)
        metrics = json.loads((path / "metrics.json").read_text())
        assert len(t) == SLOTS + 1 and y[0] == 0.0
        assert y[-1] / SLOTS == pytest.approx(metrics["disguise_mean_per_uav_per_node_per_slot"], rel=1e-9)
    fig = figs.series_figure([figs.RunGroup.of(logs)], figs.plot_cumulative_disguise, "t")
    ax = fig.axes[0]
    assert "[m]" in ax.get_ylabel() and r"\kappa" in ax.get_ylabel()
    assert "seeds 0-2" in ax.get_title()
    assert_legends_outside(fig)
    plt.close(fig)


def test_report_tracks_figure_names_every_node(compare_dir):
    runs = [("robust", _logs(compare_dir, "tree-paper", "robust")[0]), ("random", _logs(compare_dir, "random", "robust")[0])]
    fig = figs.tracks_figure(runs, "x")
    texts = legend_texts(fig)
    assert {"node1", "node2", "node3", "UAV1", "UAV2", "start", "end"} <= set(texts)
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
    assert_legends_outside(fig)
    plt.close(fig)


def test_report_writes_a_vector_copy_of_every_figure(compare_dir):
    write_report(compare_dir)
    pngs = sorted((compare_dir / "figures").glob("*.png"))
    assert [p.name for p in pngs] == ["paper-case1_disguise.png", "paper-case1_min_snr.png", "paper-case1_tracks.png"]
    modes = {_mode(compare_dir / "report.md")}
    for png in pngs:
        assert png.with_suffix(".pdf").exists()
        with Image.open(png) as im:
            assert im.info["dpi"][0] == pytest.approx(DPI, abs=0.5)
        modes |= {_mode(png), _mode(png.with_suffix(".pdf"))}
    assert len(modes) == 1
    text = (compare_dir / "report.md").read_text()
    assert "95 % Student-t interval of the mean" in text and "paper-case1_min_snr.pdf" in text
    assert "no error bounds (tree-paper, seed 0)" in text


def test_save_figure_wants_a_png_path(tmp_path, ps):
    assert ps.PRINT_DPI == DPI
    fig, _ = ps.new_figure(2, 2)
    with pytest.raises(ValueError, match="png"):
        ps.save_figure(fig, tmp_path / "x.jpg")
    plt.close(fig)


def test_time_labels_stay_apart_where_a_track_folds_back(compare_dir):
    import dataclasses

    log = _logs(compare_dir, "tree-paper", "robust")[0]
    states = log.uav_states.copy()
    out_and_back = np.array([0.0, 100.0, 200.0, 300.0, 200.0, 100.0, 0.0])  # UAV1 flies out and back along one line
    states[: SLOTS + 1, 0, 0], states[: SLOTS + 1, 0, 1] = out_and_back, 0.0
    folded = dataclasses.replace(log, uav_states=states)
    fig = figs.run_figure(folded, "tracks")
    ax = fig.axes[0]
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    gap = 0.05 * max(x1 - x0, y1 - y0)
    at = [np.array(a.xy) for a in ax.texts]
    assert len(at) >= 3
    assert all(np.hypot(*(p - q)) >= gap for i, p in enumerate(at) for q in at[:i])  # no two labels piled up
    mine = sorted(float(a.xy[0]) for a in ax.texts if np.isclose(a.xy[1], 0.0))
    assert mine == [100.0, 200.0, 300.0]  # the way back is not labelled again
    assert all(a.get_path_effects() for a in ax.texts)  # a white halo keeps a label legible over a track
    plt.close(fig)


def test_node_tracks_are_drawn_above_hollow_start_and_end_markers(compare_dir, ps):
    log = _logs(compare_dir, "tree-paper", "robust")[0]
    fig = figs.run_figure(log, "tracks")
    ax = fig.axes[0]
    grey = [line for line in ax.get_lines() if line.get_color() == ps.NODE_COLOUR]
    tracks = [line for line in grey if line.get_marker() in ("None", "", None)]
    markers = [line for line in grey if line.get_marker() in ("o", "s")]
    assert len(tracks) == 3 and len(markers) == 6
    assert all(m.get_markerfacecolor() == "none" for m in markers)
    assert min(t.get_zorder() for t in tracks) > max(m.get_zorder() for m in markers)
    plt.close(fig)


def test_the_report_tracks_panels_share_one_range(compare_dir, tmp_path, ps):
    other = SimLog.load(_fly(tmp_path, "random", "robust", 0, scenario="paper-case2") / "log.npz")
    runs = [("case1", _logs(compare_dir, "tree-paper", "robust")[0]), ("case2", other)]
    fig = figs.tracks_figure(runs, "x")
    tracks = [ax for ax in fig.axes if ax.get_xlabel() == ps.X_LABEL]
    assert len(tracks) == 2
    assert tracks[0].get_xlim() == tracks[1].get_xlim() and tracks[0].get_ylim() == tracks[1].get_ylim()
    assert figs.track_limits([log for _, log in runs]) == (tracks[0].get_xlim(), tracks[0].get_ylim())
    altitudes = [ax for ax in fig.axes if ax.get_ylabel() == ps.Z_LABEL]
    assert len(altitudes) == 2 and altitudes[0].get_ylim() == altitudes[1].get_ylim() and altitudes[0].get_xlim() == altitudes[1].get_xlim()
    plt.close(fig)

