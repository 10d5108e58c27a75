"""The GIF of a run, drawn from its saved log."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from comparisons.animation import AnimationOptions, animate_run, frame_slots, planned_horizons
from covert_nmpc.cli import main
from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.errors import InputError
from covert_nmpc.runs import run_scenario
from covert_nmpc.sim.log import SimLog


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("anim") / "run"
    scenario = load_scenario("paper-case2").with_backend("tree-exact").with_run(slots=6)
    run_scenario(scenario, out, plots=False)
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
