"""Every truth violation classified by cause, on logs where the cause is known by
construction (docs/model.md section 11), and judged between the instants too."""

from __future__ import annotations

import numpy as np
import pytest

from covert_nmpc.config.scenario import parse_scenario, preset_text
from covert_nmpc.model import FEASIBILITY_TOL, ModelParams, step
from covert_nmpc.model.specs import ALTITUDE, COLLISION
from covert_nmpc.sim.causes import DENSE_SAMPLES, classify, find_violations, safe_command_exists
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.metrics_record import RunMetrics
from covert_nmpc.sim.simulator import Simulation
from covert_nmpc.sim.truth import judge_run

CLIMB, DIVE = [30.0, 1.0, 0.0], [30.0, -1.0, 0.0]


def _log(states0, commands, plans=None, nodes=((0.0, 0.0, 0.0),)) -> SimLog:
    """A one-slot log of UAVs at ``states0`` flying ``commands``; every planner planned
    ``plans[i]`` (N, 3) for the team (default: what was flown)."""
    p = ModelParams()
    n = len(states0)
    meta = {"params": p.to_dict(), "uav_S": [160.0, 140.0, 120.0][:n], "slots_done": 1}
    log = SimLog.empty(meta, 1, n, len(nodes), p.L)
    log.uav_states[0] = states0
    log.node_positions[:] = np.asarray(nodes)
    log.commands[0] = commands
    for i in range(n):
        log.plans[0, i, :, :] = np.asarray(commands if plans is None else plans[i])[:, None, :]
    log.uav_states[1] = step(log.uav_states[0], log.commands[0], p.tau, p.g)
    log.fallback[:] = False
    log.given_up[:] = 0
    return log


def _disagreeing() -> SimLog:
    """UAV 0 plans that both climb, UAV 1 that both dive: each plan keeps 105 m, the mix
    (0 climbs, 1 dives) does not."""
    return _log([[0.0, 0.0, 130.0, 0.0, 0.0], [0.0, 0.0, 235.0, 0.0, 0.0]], [CLIMB, DIVE], plans=[[CLIMB, CLIMB], [DIVE, DIVE]])


def _causes(log):
    return classify(log, judge_run(log, FEASIBILITY_TOL))


def test_a_break_of_plans_that_are_each_safe_is_disagreement():
    log = _disagreeing()
    assert np.linalg.norm(log.uav_states[1, 0, :3] - log.uav_states[1, 1, :3]) < 100.0
    c = _causes(log).at_instants
    assert (c.fault, c.disagreement, c.estimation, dict(c.fallback)) == (0, 1, 0, {})


def test_a_break_in_a_planners_own_plan_is_estimation():
    log = _disagreeing()
    log.plans[0, 0] = np.array([CLIMB, DIVE])[:, None, :]  # UAV 0 itself planned the mix
    c = _causes(log).at_instants
    assert (c.disagreement, c.estimation) == (0, 1)


def test_a_fallback_comes_before_disagreement_and_names_its_layer():
    log = _disagreeing()
    log.fallback[0, 1] = True
    log.given_up[0, 1] = 1  # safety
    c = _causes(log).at_instants
    assert dict(c.fallback) == {"safety": 1} and c.disagreement == 0


def test_a_rogue_teammate_comes_first():
    log = _disagreeing()
    log.fallback[0, 1] = True
    log.meta["rogue"] = [[1, 0, 1]]
    causes = _causes(log)
    assert causes.at_instants.fault == 1 and causes.at_instants.total == 1
    # the violation involves UAV 0, which planned: had it dived (to 116.2 m) it would have
    # kept 105 m below every admissible rogue command (climbing leaves the band at 248.8 m)
    assert causes.rogue.rogue_uav_slots == 1
    assert causes.rogue.involving_planner_safe_existed == 1 and causes.rogue.no_safe_command_slots == 0


def test_a_uav_above_its_band_is_its_own_rows_not_the_teammates():
    """Altitude of UAV 1 above Z_max: in its own plan flown by all (its own command is
    exact), so estimation; UAV 0's fallback does not take it over."""
    log = _log([[0.0, 0.0, 150.0, 0.0, 0.0], [500.0, 0.0, 238.0, 0.0, 0.0]], [[30.0, 0.0, 0.0], CLIMB])
    log.fallback[0, 0] = True
    violations = find_violations(log, judge_run(log, FEASIBILITY_TOL))
    assert [(v.spec, v.uavs, v.between) for v in violations] == [(ALTITUDE, (1,), False)]
    c = _causes(log).at_instants
    assert c.estimation == 1 and c.total == 1


def test_a_hump_over_the_band_between_instants_is_found_and_is_sampling():
    """theta from 0.5 rad with mu = -1 rad/s: z rises by 30 (1 - cos 0.5) = 3.67 m while
    theta > 0 (half a slot) and falls back to its start by the slot's end, so a UAV at
    238 m is above Z_max = 240 m inside the slot only."""
    log = _log([[0.0, 0.0, 238.0, 0.5, 0.0], [500.0, 0.0, 150.0, 0.0, 0.0]], [DIVE, [30.0, 0.0, 0.0]])
    assert log.uav_states[1, 0, 2] == pytest.approx(238.0, abs=1e-9)
    peak = step(log.uav_states[0, 0], np.array(DIVE), 0.5)[2]
    assert peak == pytest.approx(238.0 + 30.0 * (1 - np.cos(0.5)), abs=1e-9)
    causes = _causes(log)
    assert causes.at_instants.total == 0
    assert causes.between_instants.sampling == 1 and causes.between_instants.total == 1
    assert causes.between_by_constraint[ALTITUDE] == 1 and causes.samples_per_slot == DENSE_SAMPLES


def test_a_pass_between_instants_of_plans_that_disagree_is_disagreement():
    """Opposite headings 99.9 m apart across, 30 m along: 104.3 m apart at both instants,
    99.9 m at mid-slot (both at x = 15 m). Each UAV flies straight and planned that the
    other turns away (bank +0.5 rad: 0.7 m more across by mid-slot), so each plan keeps
    S_0 throughout and the pair, flown, does not."""
    across = 99.9 / 2
    a, b = [0.0, across, 150.0, 0.0, 0.0], [30.0, -across, 150.0, 0.0, np.pi]
    straight, away = [30.0, 0.0, 0.0], [30.0, 0.0, 0.5]
    log = _log([a, b], [straight, straight], plans=[[straight, away], [away, straight]])
    for t in (0, 1):
        assert np.linalg.norm(log.uav_states[t, 0, :3] - log.uav_states[t, 1, :3]) == pytest.approx(np.hypot(30.0, 99.9))
    causes = _causes(log)
    assert causes.at_instants.total == 0
    assert causes.between_by_constraint[COLLISION] == 1
    assert causes.between_instants.disagreement == 1 and causes.between_instants.total == 1


def test_a_safe_command_exists_far_away_and_not_close_by():
    far = _log([[0.0, 0.0, 150.0, 0.0, 0.0], [1000.0, 0.0, 150.0, 0.0, 0.0]], [[30.0, 0.0, 0.0]] * 2)
    close = _log([[0.0, 0.0, 150.0, 0.0, 0.0], [20.0, 0.0, 150.0, 0.0, 0.0]], [[30.0, 0.0, 0.0]] * 2)
    rogue = np.array([False, True])
    assert safe_command_exists(far, 0, 0, rogue)  # >= 1000 - 60 m whatever both do
    assert not safe_command_exists(close, 0, 0, rogue)  # <= 20 + 60 m whatever both do


def test_every_violation_of_a_run_is_classified_once_and_the_record_keeps_it():
    s = parse_scenario(preset_text("paper-case1")).with_backend("random").with_run(slots=15)
    m = compute_metrics(Simulation(s).run())
    assert m.truth_violations > 0
    assert m.causes.at_instants.total == m.truth_violations
    assert RunMetrics.from_dict(m.to_dict()) == m


def test_a_window_of_the_average_distance_is_the_fallbacks_that_gave_it_up():
    """UAV 0 circles 100 m above the node (mean distance 100 m < S = 160 m) for a window
    of W = 3 slots; it flew its fallback, which gave up the average distance, in slot 1."""
    p = ModelParams()
    meta = {"params": p.to_dict(), "uav_S": [160.0, 140.0], "slots_done": 3}
    log = SimLog.empty(meta, 3, 2, 1, p.L)
    log.node_positions[:] = [[0.0, 0.0, 0.0]]
    log.uav_states[0] = [[0.0, -30.0, 100.0, 0.0, 0.0], [1000.0, 0.0, 150.0, 0.0, 0.0]]
    straight = [30.0, 0.0, 0.0]
    for k in range(3):
        log.commands[k] = [straight, straight]
        log.plans[k, :, :, :] = np.array(straight)
        log.uav_states[k + 1] = step(log.uav_states[k], log.commands[k], p.tau, p.g)
    log.fallback[:] = False
    log.given_up[:] = 0
    log.fallback[1, 0], log.given_up[1, 0] = True, 3
    verdicts = judge_run(log, FEASIBILITY_TOL)
    violations = find_violations(log, verdicts)
    assert [(v.spec.name, v.slots, v.uavs) for v in violations] == [("avg_distance", (0, 1, 2), (0,))]
    assert dict(classify(log, verdicts).at_instants.fallback) == {"average_distance": 1}
    log.fallback[1, 0] = False  # then it is UAV 0's own plan: in its own counterfactual, never disagreement
    assert classify(log, verdicts).at_instants.estimation == 1
