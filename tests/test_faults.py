"""Faults in flight: lost measurements, dropouts, planner overruns, solver errors."""

from __future__ import annotations

import numpy as np
import pytest

from covert_nmpc.config.scenario import parse_scenario, preset_text
from covert_nmpc.errors import InputError
from covert_nmpc.planners import PlanStatus
from covert_nmpc.model import ControlGrid
from covert_nmpc.model.specs import ALTITUDE
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation


def scenario_with(faults: str, name: str = "paper-case3", backend: str = "tree-exact", slots: int = 12, extra: str = "", extra_edit=None):
    text = preset_text(name)
    if extra_edit is not None:
        text = extra_edit(text)
    text = text.replace("seed = ", f"{extra}\nseed = ", 1) if extra else text
    return parse_scenario(text + "\n" + faults).with_backend(backend).with_run(slots=slots)


def test_lost_node_measurements_keep_predicting_with_growing_margins():
    s = scenario_with('[[faults]]\nkind = "lost_measurements"\nuav = 0\ntarget = "node"\nindex = 1\nstart = 4\nduration = 3\n')
    log = Simulation(s).run()
    margins = log.node_margins[:, 0, 1]
    base = s.node_bounds()[0, 1]
    growth = s.estimation.node_margin_growth
    np.testing.assert_allclose(margins[:4], base)
    np.testing.assert_allclose(margins[4:7], base + growth * np.arange(1, 4))
    np.testing.assert_allclose(margins[7:], base)
    # the prediction while blind continues the last one, one slot on per slot
    np.testing.assert_allclose(log.est_node_trajectories[4, 0, 1, :-1], log.est_node_trajectories[3, 0, 1, 1:], atol=1e-9)
    # the other UAVs still see node 1
    np.testing.assert_allclose(log.node_margins[4:7, 1, 1], s.node_bounds()[1, 1])
    assert compute_metrics(log).complete


def _coasting(text: str) -> str:
    return text.replace('mode = "bounded"', 'mode = "bounded"\nlost_track_slots = 3')


def test_lost_uav_measurements_coast_then_drop_the_track():
    s = scenario_with('[[faults]]\nkind = "lost_measurements"\nuav = 0\ntarget = "uav"\nindex = 2\nstart = 3\nduration = 5\n', extra_edit=_coasting)
    log = Simulation(s).run()
    lost = s.estimation.lost_track_slots
    assert lost == 3
    growth = s.model.V_max * s.model.tau
    # coasting: margins grow for lost_track_slots - 1 slots, then the track is dropped
    np.testing.assert_allclose(log.uav_margins[3:3 + lost - 1, 0, 2], s.uav_bounds()[0, 2] + growth * np.arange(1, lost))
    assert np.all(np.isnan(log.est_uav_states[3 + lost - 1 : 8, 0, 2]))
    assert np.all(np.isnan(log.plans[3 + lost - 1 : 8, 0, 2]))
    assert np.all(np.isfinite(log.plans[8:, 0, 2]))  # seen again, planned for again


def test_dropout_is_noticed_from_measurements_and_the_rest_replan():
    s = scenario_with('[[faults]]\nkind = "dropout"\nuav = 2\nstart = 5\n', slots=14, extra_edit=_coasting)
    log = Simulation(s).run()
    assert log.alive[4, 2] and not log.alive[5, 2] and not log.alive[-1, 2]
    assert np.all(np.isnan(log.commands[5:, 2])) and np.all(log.status[5:, 2] == -1)
    lost = s.estimation.lost_track_slots
    # the others coast their estimate of UAV 3 for lost_track_slots - 1 slots, then drop it
    for i in (0, 1):
        assert np.all(np.isfinite(log.plans[5 : 5 + lost - 1, i, 2, 0, 0]))
        assert np.all(np.isnan(log.plans[5 + lost - 1 :, i, 2]))
    m = compute_metrics(log)
    assert m.uavs_lost == 1 and m.complete
    # the UAV that left is not judged: its frozen position does not count for SNR or separation
    assert m.per_uav[2].truth[ALTITUDE].violations == 0


def test_overrun_flies_the_fallback_and_the_run_continues():
    s = scenario_with(
        '[[faults]]\nkind = "planner_overrun"\nuav = 1\nstart = 3\nduration = 2\nextra_seconds = 5.0\n',
        name="paper-case2",
        extra="plan_time_budget = 1.0",
    )
    log = Simulation(s).run()
    assert np.all(log.status[3:5, 1] == PlanStatus.FAILED.code) and np.all(log.fallback[3:5, 1])
    assert np.all(log.solve_time[3:5, 1] >= 5.0)
    assert not np.any(log.fallback[3:5, 0])
    assert log.complete and log.slots_done == 12


def test_solver_error_is_caught_at_the_backend_boundary():
    s = scenario_with('[[faults]]\nkind = "solver_error"\nuav = 0\nstart = 2\nduration = 3\n', name="paper-case1")
    log = Simulation(s).run()
    assert np.all(log.status[2:5, 0] == PlanStatus.FAILED.code) and np.all(log.fallback[2:5, 0])
    assert log.status[5, 0] in (PlanStatus.OPTIMAL.code, PlanStatus.INFEASIBLE.code, PlanStatus.FEASIBLE.code)


@pytest.mark.parametrize(
    "fault,field",
    [
        ('kind = "dropout"\nuav = 7\nstart = 1', "faults[0].uav"),
        ('kind = "lost_measurements"\nuav = 0\nstart = 1', "faults[0].target"),
        ('kind = "lost_measurements"\nuav = 0\ntarget = "node"\nindex = 9\nstart = 1', "faults[0].index"),
        ('kind = "lost_measurements"\nuav = 0\ntarget = "uav"\nindex = 0\nstart = 1', "faults[0].index"),
        ('kind = "lost_measurements"\nuav = 0\ntarget = "node"\nindex = 0\nstart = 0', "faults[0].start"),
        ('kind = "meteor"\nuav = 0\nstart = 1', "faults[0].kind"),
        ('kind = "solver_error"\nuav = 0\nstart = 1\nduration = 0', "faults[0].duration"),
    ],
)
def test_bad_faults_are_rejected(fault, field):
    with pytest.raises(InputError) as err:
        scenario_with("[[faults]]\n" + fault + "\n")
    assert str(err.value).startswith(field), str(err.value)


def test_by_default_an_unmeasured_uav_is_left_out_at_once():
    s = scenario_with('[[faults]]\nkind = "dropout"\nuav = 2\nstart = 5\n', slots=8)
    assert s.estimation.lost_track_slots == 1
    log = Simulation(s).run()
    assert np.all(np.isfinite(log.plans[4, 0, 2])) and np.all(np.isnan(log.plans[5:, :2, 2]))


ROGUE = '[[faults]]\nkind = "rogue"\nuav = 0\nstart = 3\nduration = 5\n'


def test_a_rogue_flies_the_random_rule_and_leaves_every_other_stream_as_it_was():
    plain = Simulation(scenario_with("", name="paper-case1", backend="tree-paper", slots=10)).run()
    s = scenario_with(ROGUE, name="paper-case1", backend="tree-paper", slots=10)
    log = Simulation(s).run()
    assert log.meta["rogue"] == [[0, 3, 5]]
    # before the fault the flights are the same; in it UAV 0 flies grid commands that keep it in the band, not its plan
    np.testing.assert_array_equal(log.commands[:3], plain.commands[:3])
    grid = ControlGrid(s.model)
    for k in range(3, 8):
        assert any(np.array_equal(log.commands[k, 0], c) for c in grid.commands)
        assert s.model.Z_min <= log.uav_states[k + 1, 0, 2] <= s.model.Z_max
    assert any(not np.array_equal(log.commands[k, 0], log.plans[k, 0, 0, 0]) for k in range(3, 8))
    # UAV 1's estimation draws are the same bits of error, though the truth it estimates differs
    assert not np.allclose(log.uav_states[8, 0], plain.uav_states[8, 0])
    error = log.est_uav_states[:, 1, 0, :3] - log.uav_states[:10, 0, :3]
    np.testing.assert_allclose(error, plain.est_uav_states[:, 1, 0, :3] - plain.uav_states[:10, 0, :3], atol=1e-9)
    np.testing.assert_allclose(log.est_node_trajectories[:, 1], plain.est_node_trajectories[:, 1], atol=1e-9)
    # the others were not told: UAV 1 still plans for UAV 0
    assert np.all(np.isfinite(log.plans[3:8, 1, 0]))
    rogue = compute_metrics(log).causes.rogue
    assert rogue.rogue_uav_slots == 5


def test_the_rogues_stream_is_its_own_and_reproducible():
    a = Simulation(scenario_with(ROGUE, name="paper-case1", backend="tree-paper", slots=8)).run()
    b = Simulation(scenario_with(ROGUE, name="paper-case1", backend="tree-paper", slots=8)).run()
    np.testing.assert_array_equal(a.commands, b.commands)
