"""The decentralised closed loop, its log and its metrics."""

from __future__ import annotations

import numpy as np
import pytest

from covert_nmpc.config.scenario import load_scenario, parse_scenario, preset_text
from covert_nmpc.feasibility import check_scenario
from covert_nmpc.model import ModelParams, PlanningInstance, snr, step
from covert_nmpc.model.specs import ALTITUDE, FLIGHT_PATH, SNR
from covert_nmpc.planners import PlanStatus
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics import compute_metrics, series
from covert_nmpc.sim.simulator import Simulation


@pytest.mark.parametrize("name", ["paper-case1", "paper-case2", "paper-case3"])
def test_short_run_per_preset(name, tmp_path):
    s = load_scenario(name).with_backend("random").with_run(slots=6)
    log = Simulation(s, dump_dir=tmp_path / "inst").run()
    assert log.complete and log.slots_done == 6
    n = s.n_uavs
    assert log.uav_states.shape == (7, n, 5) and log.plans.shape == (6, n, n, 3, 3)
    # each UAV flies its own first command; the truth advances by the shared step
    for k in range(6):
        for i in range(n):
            np.testing.assert_array_equal(log.commands[k, i], log.plans[k, i, i, 0])
        np.testing.assert_allclose(log.uav_states[k + 1], step(log.uav_states[k], log.commands[k], 1.0), atol=1e-12)
    # every planning step was dumped and loads back with the logged estimates
    files = sorted((tmp_path / "inst").glob("*.json"))
    assert len(files) == 6 * n
    inst = PlanningInstance.load(tmp_path / "inst" / "slot0003_uav1.json")
    np.testing.assert_array_equal(inst.uav_states, log.est_uav_states[3, 1])
    np.testing.assert_array_equal(inst.node_trajectories, log.est_node_trajectories[3, 1])
    assert inst.planner == 1 and inst.meta["slot"] == 3


def test_each_uav_uses_its_own_estimates():
    s = load_scenario("paper-case1").with_backend("random").with_run(slots=3)
    log = Simulation(s).run()
    est = log.est_uav_states
    # UAV 1 knows itself exactly, UAV 2's view of UAV 1 is off by at most Delta^u_21 = 20 m
    np.testing.assert_array_equal(est[:, 0, 0], log.uav_states[:3, 0])
    err = np.linalg.norm(est[:, 1, 0, :3] - log.uav_states[:3, 0, :3], axis=-1)
    assert np.all(err <= 20 + 1e-9) and np.all(err > 0)


def test_runs_are_reproducible_for_a_seed():
    s = load_scenario("paper-case2").with_backend("random").with_run(slots=10)
    a, b = Simulation(s).run(), Simulation(s).run()
    np.testing.assert_array_equal(a.uav_states, b.uav_states)
    c = Simulation(s.with_run(seed=99)).run()
    assert not np.array_equal(a.uav_states, c.uav_states)


def test_log_round_trip(tmp_path):
    s = load_scenario("paper-case2").with_backend("random").with_run(slots=5)
    log = Simulation(s).run()
    log.save(tmp_path / "log.npz")
    back = SimLog.load(tmp_path / "log.npz")
    assert back.meta["scenario"] == "paper-case2" and back.complete
    for name in ("uav_states", "plans", "status", "solve_time", "est_node_trajectories"):
        np.testing.assert_array_equal(getattr(back, name), getattr(log, name))
    assert compute_metrics(back) == compute_metrics(log)


def test_metrics_recomputed_by_hand():
    s = load_scenario("paper-case1").with_backend("random").with_run(slots=12)
    log = Simulation(s).run()
    m = compute_metrics(log)
    p = ModelParams(**log.meta["params"])
    below = 0
    min_db = np.inf
    for k in range(1, 13):
        F = [sum(snr(np.linalg.norm(log.uav_states[k, h, :3] - log.node_positions[k, j]), p) for h in range(2)) for j in range(3)]
        worst = 10 * np.log10(min(F))
        min_db = min(min_db, worst)
        below += worst < p.C_db
    assert m.violations(SNR) == below
    assert m.min_snr_db == pytest.approx(min_db)
    sep = np.linalg.norm(log.uav_states[1:, 0, :3] - log.uav_states[1:, 1, :3], axis=1)
    assert m.min_separation_m == pytest.approx(sep.min())
    z = log.uav_states[1:, :, 2]
    assert m.violations(ALTITUDE) == int(np.sum((z < 60) | (z > 240)))
    st = log.status
    assert m.plans.infeasible == int(np.sum(st == PlanStatus.INFEASIBLE.code))
    ser = series(log)
    assert ser.disguise.shape == (12, 2, 3)
    assert m.disguise_cumulative_total == pytest.approx(ser.disguise.sum())
    # mean per UAV per node per slot
    assert m.disguise_mean_per_uav_per_node_per_slot == pytest.approx(ser.disguise.sum() / (12 * 2 * 3))


def test_flight_path_bound_is_judged_on_the_truth():
    """theta_max is judged in flight like every other constraint: (instant, UAV) pairs
    beyond it, counted by hand from the true states (the unconstrained random walk of
    the baseline breaks it)."""
    text = preset_text("paper-case1").replace("fading = 1.0", "fading = 1.0\ntheta_max = 0.15")
    text += "\n[planner.random]\nkeep_altitude_band = false\n"
    s = parse_scenario(text).with_backend("random").with_run(slots=15)
    log = Simulation(s).run()
    m = compute_metrics(log)
    beyond = np.abs(log.uav_states[1:16, :, 3]) > 0.15 + 1e-6  # (K, N)
    assert beyond.sum() > 0
    assert m.violations(FLIGHT_PATH) == int(beyond.sum())
    assert [u.truth[FLIGHT_PATH].violations for u in m.per_uav] == [int(v) for v in beyond.sum(axis=0)]
    # without the bound there is nothing to judge
    free = compute_metrics(Simulation(load_scenario("paper-case1").with_backend("random").with_run(slots=3)).run())
    assert free.violations(FLIGHT_PATH) == 0


def test_feasibility_check():
    assert check_scenario(load_scenario("paper-case1")).feasible
    report = check_scenario(load_scenario("paper-literal"))
    assert not report.feasible
    assert "C = 5 dB needs d <= 39.8 m with 2 UAVs, but Z_min = 60 m" in report.refusals[0]


def test_feasibility_refuses_close_starts_and_empty_bands():
    from covert_nmpc.config.scenario import parse_scenario, preset_text

    text = preset_text("paper-case1").replace("state = [0.0, 200.0, 150.0", "state = [0.0, -150.0, 150.0")
    report = check_scenario(parse_scenario(text))
    assert any("start 50.0 m apart (uavs[].state), closer than S_0 = 100 m (model.S0)" in r for r in report.refusals)
    text = preset_text("paper-case1").replace("Z_max = 240.0", "Z_max = 90.0")
    report = check_scenario(parse_scenario(text))
    assert any("robust altitude band [80, 70] m is empty" in r for r in report.refusals), report.refusals


def test_a_backend_that_raises_flies_the_fallback(monkeypatch):
    from covert_nmpc.planners.random_planner import RandomPlanner

    calls = {"n": 0}
    original = RandomPlanner.plan

    def flaky(self, instance, seed_controls=None):
        calls["n"] += 1
        if instance.meta["slot"] == 2 and instance.planner == 0:
            raise RuntimeError("solver exploded")
        return original(self, instance, seed_controls)

    monkeypatch.setattr(RandomPlanner, "plan", flaky)
    s = load_scenario("paper-case2").with_backend("random").with_run(slots=4)
    log = Simulation(s).run()
    assert log.complete and calls["n"] == 8
    assert log.status[2, 0] == PlanStatus.FAILED.code and log.fallback[2, 0]
    assert not log.fallback[1, 0] and not log.fallback[2, 1]


def test_plan_messages_are_logged_and_logs_without_them_still_load(tmp_path):
    s = load_scenario("paper-case2").with_backend("tree-paper").with_run(slots=4)
    log = Simulation(s).run()
    assert log.message[0, 0] == "paper's procedure: best surviving combination, optimality not claimed"
    log.save(tmp_path / "log.npz")
    back = SimLog.load(tmp_path / "log.npz")
    assert back.message.dtype == object and back.message.tolist() == log.message.tolist()
    assert back.content_hash() == log.content_hash()
    # a log written before the messages were logged
    with np.load(tmp_path / "log.npz") as data:
        arrays = {name: data[name] for name in data.files if name != "message"}
    np.savez_compressed(tmp_path / "old.npz", **arrays)
    old = SimLog.load(tmp_path / "old.npz")
    assert old.message.shape == (4, 2) and set(old.message.ravel()) == {""}
    m_old, m_new = compute_metrics(old), compute_metrics(back)
    assert dict(m_old.first_messages) == {} and m_new.first_messages[PlanStatus.FEASIBLE].slot == 0
    assert m_old.plans.status == m_new.plans.status
