"""The decentralised guarantee: breaks caused by plan disagreement, not estimation."""

from __future__ import annotations

import numpy as np

from covert_nmpc.config.scenario import parse_scenario, preset_text
from covert_nmpc.model import ModelParams
from covert_nmpc.sim.disagreement import analyse_disagreement
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.simulator import Simulation


def test_equal_information_gives_every_uav_the_same_combination():
    text = preset_text("paper-case3")
    text = text.replace("uav_bounds = [[0.0, 10.0, 10.0], [20.0, 0.0, 20.0], [15.0, 15.0, 0.0]]", "uav_bounds = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]")
    text = text.replace("node_bounds = [[20.0, 25.0], [10.0, 15.0], [10.0, 10.0]]", "node_bounds = [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]")
    s = parse_scenario(text).with_backend("tree-exact").with_run(slots=8)
    log = Simulation(s).run()
    for i in (1, 2):
        np.testing.assert_array_equal(log.plans[:, i], log.plans[:, 0])
    result = analyse_disagreement(log)
    assert result["first_commands_compared"] == 8 * 3 * 2
    assert result["first_commands_differing"] == 0 and result["disagreement_rate"] == 0.0


def _two_uav_log() -> SimLog:
    p = ModelParams()
    meta = {"params": p.to_dict(), "uav_S": [160.0, 140.0], "slots_done": 1}
    log = SimLog.empty(meta, 1, 2, 1, p.L)
    log.uav_states[0] = [[0.0, 0.0, 150.0, 0.0, 0.0], [0.0, 0.0, 255.0, 0.0, 0.0]]
    log.node_positions[:] = [[0.0, 0.0, 0.0]]
    climb, dive = [30.0, 1.0, 0.0], [30.0, -1.0, 0.0]
    # UAV 1 plans that both climb, UAV 2 that both dive: each plan keeps 105 m, the mix does not
    log.plans[0, 0, :, :] = climb
    log.plans[0, 1, :, :] = dive
    log.commands[0] = [climb, dive]
    from covert_nmpc.model import step

    log.uav_states[1] = step(log.uav_states[0], log.commands[0], p.tau, p.g)
    return log


def test_a_break_caused_by_disagreement_alone_is_counted_as_such():
    log = _two_uav_log()
    sep = np.linalg.norm(log.uav_states[1, 0, :3] - log.uav_states[1, 1, :3])
    assert sep < 100.0
    result = analyse_disagreement(log)
    assert result["separation_violated"] == 1
    assert result["separation_disagreement_only"] == 1 and result["separation_with_estimation_error"] == 0
    assert result["first_commands_differing"] == 2 and result["disagreement_rate"] == 1.0


def test_a_break_in_a_planners_own_plan_counts_as_estimation_error():
    log = _two_uav_log()
    climb, dive = [30.0, 1.0, 0.0], [30.0, -1.0, 0.0]
    log.plans[0, 0] = [[climb] * 3, [dive] * 3]  # UAV 1 itself planned the mix
    result = analyse_disagreement(log)
    assert result["separation_with_estimation_error"] == 1 and result["separation_disagreement_only"] == 0
