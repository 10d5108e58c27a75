"""The GIF of a run, drawn from its saved log."""

from __future__ import annotations

import os
import stat

import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image

from comparisons.reporting.animation import AnimationOptions, animate_run, frame_slots, planned_horizons
from covert_nmpc.cli import main
from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.errors import InputError
from covert_nmpc.runs import run_scenario
from covert_nmpc.sim.log import SimLog
from tests.support.figure_checks import assert_legends_outside, legend_texts


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("anim") / "run"
    scenario = load_scenario("paper-case2").with_backend("tree-exact").with_run(slots=6)
    run_scenario(scenario, out)
    return out


def test_gif_has_one_frame_per_drawn_instant(run_dir, tmp_path):
    log = SimLog.load(run_dir / "log.npz")
    options = AnimationOptions(every=2, dpi=40)
    assert frame_slots(log, options) == [0, 2, 4, 6]
    path = animate_run(log, tmp_path / "a.gif", options)
    assert path.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == 4
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def test_frame_subsampling():
    log = SimLog.empty({"slots_done": 10}, 10, 1, 1, 3)
    assert frame_slots(log, AnimationOptions(max_frames=4)) == [0, 3, 6, 9]
    assert frame_slots(log, AnimationOptions(every=5, max_frames=None)) == [0, 5, 10]
    assert len(frame_slots(log)) == 11
    with pytest.raises(InputError, match="every"):
        AnimationOptions(every=0)


def test_planned_horizon_starts_where_each_uav_is_and_its_first_step_is_flown(run_dir):
    log = SimLog.load(run_dir / "log.npz")
    h = planned_horizons(log)
    K, n = log.slots_done, log.uav_states.shape[1]
    assert h.shape == (K, n, n, log.meta["L"] + 1, 5)
    for i in range(n):
        # UAV i knows itself exactly and flies the first command of its own plan
        np.testing.assert_allclose(h[:, i, i, 0], log.uav_states[:K, i], atol=1e-12)
        np.testing.assert_allclose(h[:, i, i, 1], log.uav_states[1 : K + 1, i], atol=1e-9)


def test_report_animate(run_dir, tmp_path, capsys):
    assert main(["report", str(run_dir), "--animate", "--every", "3"]) == 0
    with Image.open(run_dir / "animation.gif") as im:
        assert im.n_frames == 3
    (tmp_path / "runs").mkdir()
    assert main(["report", str(tmp_path), "--animate"]) == 2
    assert "--animate: needs a run directory" in capsys.readouterr().err


def test_gif_is_wide_enough_to_read_and_has_the_mode_of_the_other_outputs(run_dir, tmp_path):
    log = SimLog.load(run_dir / "log.npz")
    path = animate_run(log, tmp_path / "a.gif", AnimationOptions(max_frames=2))
    with Image.open(path) as im:
        assert im.size[0] >= 1200 and im.size[1] >= 675
    mode = stat.S_IMODE(os.stat(run_dir / "log.npz").st_mode)
    assert stat.S_IMODE(os.stat(path).st_mode) == mode == stat.S_IMODE(os.stat(run_dir / "metrics.json").st_mode)
    assert AnimationOptions().dpi >= 100


def _circle_lines(ax) -> int:
    return sum(len(line.get_xdata()) == 73 for line in ax.get_lines())  # the circles are drawn with 73 points


def test_legend_is_outside_the_map_and_circles_are_few(run_dir):
    from comparisons.reporting.animation import Circles, animation_frames

    log = SimLog.load(run_dir / "log.npz")
    m = log.node_positions.shape[1]
    fig, draw, slots = animation_frames(log, AnimationOptions(max_frames=2))
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
    assert_legends_outside(fig)
    texts = legend_texts(fig)
    assert all(name in texts for name in log.meta["uav_names"])
    assert any(t.startswith(f"nodes ({m})") for t in texts)
    assert min(t.get_fontsize() for t in fig.legends[0].get_texts()) >= 8
    map_ax = fig.axes[0]
    assert _circle_lines(map_ax) == 2 * m  # the team's C circle and S_min per node
    plt.close(fig)
    fig, _, _ = animation_frames(log, AnimationOptions(max_frames=2, circles=Circles.ALL))
    assert _circle_lines(fig.axes[0]) == 5 * m  # one UAV and team, each also shrunk (robust run), and S_min
    plt.close(fig)
    fig, _, _ = animation_frames(log, AnimationOptions(max_frames=2, circles=Circles.NONE))
    assert _circle_lines(fig.axes[0]) == 0
    plt.close(fig)
    with pytest.raises(InputError, match="circles"):
        AnimationOptions(circles="team")
