"""Range-dependent sensing, sensing ranges and predictions that age (docs/model.md section 8)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covert_nmpc.config.scenario import parse_scenario, preset_text
from covert_nmpc.errors import InputError
from covert_nmpc.model import PlanningInstance
from covert_nmpc.model.channel import snr
from covert_nmpc.model.specs.avg_distance import avg_distance_margin, rolling_margins
from covert_nmpc.model.specs.snr import snr_terms
from covert_nmpc.sim.estimation import BoundedEstimator, KalmanEstimator
from covert_nmpc.sim.sensing import node_error_bound, node_margin, uav_error_bound, uav_margin
from covert_nmpc.sim.simulator import Simulation, build_world
from tests.support.factories import hand_instance, paper_params, stationary_nodes


def scenario_with(estimation: str, preset: str = "paper-case1", mode: str = "bounded"):
    """A paper preset with extra ``[estimation]`` lines."""
    text = preset_text(preset).replace('mode = "bounded"', f'mode = "{mode}"\n{estimation}')
    return parse_scenario(text)


# -- the error bounds and margins, by hand ------------------------------------------------


def test_error_bounds_by_hand():
    # 20 m + 3 mrad * (1000 m)^2 / 150 m = 20 + 20 m; a UAV at 1 km: 10 + 3 m
    assert node_error_bound(20.0, 0.003, 1000.0, 150.0) == pytest.approx(40.0)
    assert uav_error_bound(10.0, 0.003, 1000.0) == pytest.approx(13.0)
    # (10 + 0.003 * 1000) / (1 - 0.003)
    assert uav_margin(10.0, 0.003, 1000.0) == pytest.approx(13.0 / 0.997)


def test_node_margin_is_the_smallest_fixed_point():
    delta0, rho, z, d_hat = 20.0, 0.003, 150.0, 1000.0
    r_hat = math.sqrt(d_hat**2 - z**2)
    # the smallest e with e = Delta0 + rho ((r_hat + e)^2 + z^2) / z, by fixed-point iteration
    e = delta0
    for _ in range(200):
        e = delta0 + rho * ((r_hat + e) ** 2 + z**2) / z
    # by hand: 40 + 2e-5 (2 * 988.69 * 41.68 + 41.68^2) = 41.683
    assert e == pytest.approx(41.683, abs=0.001)
    assert float(node_margin(delta0, rho, d_hat, z, None)) == pytest.approx(e, rel=1e-12)
    # with a sensing range of 3 km the largest error within it, 20 + 0.003 * 9e6 / 150 = 200 m, caps it
    assert float(node_margin(delta0, rho, d_hat, z, 3000.0)) == pytest.approx(e, rel=1e-12)
    assert float(node_margin(delta0, rho, 2990.0, z, 3000.0)) == pytest.approx(200.0)
    # no pointing error: the offset alone
    assert float(node_margin(delta0, 0.0, d_hat, z, None)) == delta0


def test_node_margin_without_a_root_and_a_range_is_no_fix():
    # from 60 m up at 20 km the ground projection exceeds the range itself
    assert np.isnan(node_margin(20.0, 0.005, 20000.0, 60.0, None))
    assert float(node_margin(20.0, 0.005, 20000.0, 60.0, 25000.0)) == pytest.approx(20.0 + 0.005 * 25000.0**2 / 60.0)


@settings(max_examples=400, deadline=None)
@given(
    delta0=st.floats(0.0, 50.0),
    rho=st.floats(0.0, 0.005),
    z=st.floats(60.0, 240.0),
    ground=st.floats(0.0, 3000.0),
    fraction=st.floats(0.0, 1.0),
    angle=st.floats(-math.pi, math.pi),
    sensing_range=st.one_of(st.none(), st.floats(3100.0, 5000.0)),
)
def test_true_node_error_never_exceeds_the_margin_from_the_estimated_range(delta0, rho, z, ground, fraction, angle, sensing_range):
    own = np.array([0.0, 0.0, z])
    node = np.array([ground, 0.0, 0.0])
    d = np.linalg.norm(node - own)
    error = fraction * node_error_bound(delta0, rho, d, z)
    fix = node + error * np.array([math.cos(angle), math.sin(angle), 0.0])
    d_hat = np.linalg.norm(fix - own)
    margin = float(node_margin(delta0, rho, d_hat, z, sensing_range))
    assert error <= margin * (1 + 1e-9) + 1e-9


@settings(max_examples=400, deadline=None)
@given(
    delta0=st.floats(0.0, 50.0),
    rho=st.floats(0.0, 0.05),
    distance=st.floats(0.0, 10000.0),
    fraction=st.floats(0.0, 1.0),
    direction=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(lambda v: np.linalg.norm(v) > 1e-3),
)
def test_true_uav_error_never_exceeds_the_margin_from_the_estimated_range(delta0, rho, distance, fraction, direction):
    own = np.zeros(3)
    other = np.array([distance, 0.0, 0.0])
    error = fraction * uav_error_bound(delta0, rho, distance)
    fix = other + error * np.asarray(direction) / np.linalg.norm(direction)
    assert error <= uav_margin(delta0, rho, np.linalg.norm(fix - own)) * (1 + 1e-12) + 1e-12


# -- the estimators ---------------------------------------------------------------------------


def _truth(scenario, k: int = 0, L: int = 3):
    world = build_world(scenario)
    return world.positions(k + np.arange(L + 1.0))


def test_bounded_errors_and_margins_grow_with_range_and_stay_within():
    s = scenario_with("pointing_error = 0.003\nsensing_range = 3000.0")
    future = _truth(s)
    E = s.node_bounds()[0]
    for x in (0.0, 800.0, 1600.0):
        uavs = np.array([[x, 0.0, 150.0, 0.0, 0.0], [x, 400.0, 150.0, 0.0, 0.0]])
        est = BoundedEstimator(s, 0, np.random.default_rng(5))
        for k in range(30):
            e = est.estimate(k, uavs, future)
            d = np.linalg.norm(future[:, 0] - uavs[0, :3], axis=1)
            bound = node_error_bound(E, 0.003, d, 150.0 - future[:, 0, 2])
            err = np.linalg.norm(e.node_trajectories[:, 0, :2] - future[:, 0, :2], axis=1)
            assert np.all(err <= bound + 1e-9)
            assert np.all(err <= e.node_margins + 1e-9)
            assert np.all(e.node_margins >= E + 0.003 * d**2 / 150.0 - 1e-6)  # at least the bound at the true range, roughly
    assert np.all(e.node_margins > E + 50)  # 1.6 km: 20 + 0.003 * 1.6e6 / 150 > 50 m


def test_a_node_beyond_the_sensing_range_is_not_measured():
    s = scenario_with("sensing_range = 500.0")
    future = _truth(s)
    growth = s.estimation.node_margin_growth
    E = s.node_bounds()[0]
    near = np.array([[future[0, 0, 0], future[0, 0, 1], 150.0, 0.0, 0.0], [0.0, 400.0, 150.0, 0.0, 0.0]])
    far = near.copy()
    far[0, :2] += 2000.0
    est = BoundedEstimator(s, 0, np.random.default_rng(1))
    first = est.estimate(0, near, future)
    assert np.all(first.node_age == 0)
    for k in (1, 2):
        e = est.estimate(k, far, _truth(s, k))
        assert np.all(e.node_age == k)
        np.testing.assert_allclose(e.node_margins, E + growth * k)
        # the track is the first one aged: no fresh fix
        np.testing.assert_allclose(e.node_trajectories[:, 0], first.node_trajectories[:, k])


def test_a_far_teammate_is_kept_without_a_uav_sensing_range_and_dropped_with_one():
    far = np.array([[0.0, 0.0, 150.0, 0.0, 0.0], [6000.0, 0.0, 150.0, 0.0, 0.0]])
    s = scenario_with("sensing_range = 500.0\npointing_error = 0.003")
    future = _truth(s)
    e = BoundedEstimator(s, 0, np.random.default_rng(1)).estimate(0, far, future)
    assert e.uav_known.tolist() == [True, True]
    assert e.uav_margins[1] == pytest.approx(uav_margin(10.0, 0.003, np.linalg.norm(e.uav_states[1, :3] - far[0, :3])))
    s = scenario_with("uav_sensing_range = 2000.0")
    est = BoundedEstimator(s, 0, np.random.default_rng(1))
    near = far.copy()
    near[1, 0] = 1000.0
    assert est.estimate(0, near, future).uav_known.tolist() == [True, True]
    assert est.estimate(1, far, future).uav_known.tolist() == [True, False]  # lost_track_slots = 1


def test_kalman_measurement_noise_grows_with_range():
    s = scenario_with("pointing_error = 0.003", preset="paper-case2", mode="kalman")
    future = _truth(s)
    cfg = s.estimation.kalman
    stds = []
    for x in (0.0, 1500.0):
        uavs = np.array([[future[0, 0, 0] + x, future[0, 0, 1], 150.0, 0.0, 0.0], [0.0, 400.0, 150.0, 0.0, 0.0]])
        est = KalmanEstimator(s, 0, np.random.default_rng(2))
        est.estimate(0, uavs, future)
        est.estimate(1, uavs, future)
        R = est.node_filters[0].R
        stds.append(math.sqrt(R[0, 0]))
        # R from the range to the measurement, (sigma0 + rho d_hat^2 / z)^2, d_hat within the noise of d
        d = np.linalg.norm(future[0, 0] - uavs[0, :3])
        assert stds[-1] == pytest.approx(cfg.node_measurement_std + 0.003 * d**2 / 150.0, rel=0.1)
    assert stds[1] > 3 * stds[0]


def estimates_at_the_start(s, uav: int, slots: int):
    """(slot, true node future, estimate) of UAV ``uav`` with every UAV at its start."""
    world = build_world(s)
    uavs = np.array([u.state for u in s.uavs])
    est = BoundedEstimator(s, uav, np.random.default_rng(4))
    for k in range(slots):
        future = world.positions(k + np.arange(4.0))
        yield k, future, est.estimate(k, uavs, future)


def test_constant_velocity_predictor_extends_the_fixes():
    s = scenario_with('node_predictor = "constant-velocity"\nvelocity_window = 3')
    fixes = []
    for k, _, e in estimates_at_the_start(s, 0, 6):
        fixes.append(e.node_trajectories[:, 0, :2])
        if k == 0:  # one fix: no velocity yet
            np.testing.assert_allclose(e.node_trajectories[:, 3, :2], fixes[0])
    # at slot 5 the velocity is (fix_5 - fix_2) / 3 s, the oldest fix at most 3 slots old
    v = (fixes[5] - fixes[2]) / 3.0
    np.testing.assert_allclose(e.node_trajectories[:, 2, :2], fixes[5] + 2.0 * v)


def test_the_path_predictor_errors_grow_within_the_margins():
    s = scenario_with("node_prediction_growth = 2.0")
    drifts = []
    for _, future, e in estimates_at_the_start(s, 1, 20):
        assert e.node_prediction_growth == 2.0
        error = e.node_trajectories[..., :2] - future[..., :2]  # (M, L+1, 2)
        err = np.linalg.norm(error, axis=-1)
        assert np.all(err <= e.node_margins[:, None] + 2.0 * np.arange(4)[None, :] + 1e-9)
        drifts.append(np.linalg.norm(error[:, 3] - error[:, 0], axis=-1))  # within 3 slots * 2 m
    drifts = np.array(drifts)
    assert np.all(drifts <= 6.0 + 1e-9) and drifts.max() > 4.0  # the drift is real


# -- the margins per slot ahead in the instance and the shared model --------------------------


def test_prediction_growth_appears_in_the_instances_margins():
    s = scenario_with("node_prediction_growth = 2.0")
    sim = Simulation(s)
    uavs = np.array([u.state for u in s.uavs])
    future = build_world(s).positions(np.arange(sim.predict_horizon + 1.0))
    e = sim.estimators[0].estimate(0, uavs, future)
    instance = sim.instance_for(0, 0, e, None)
    assert instance.node_prediction_growth == 2.0
    np.testing.assert_allclose(instance.node_margins_ahead(), e.node_margins[:, None] + 2.0 * np.arange(instance.L + 1))


def test_checker_margins_use_the_growing_node_margins():
    p = paper_params()
    nodes = stationary_nodes(p, [[0.0, 0.0], [300.0, 0.0]])
    inst = hand_instance(p, [[0, -200, 150, 0, 0], [0, 200, 150, 0, 3.14]], nodes, uav_margins=[0.0, 10.0], node_margins=[20.0, 30.0], node_prediction_growth=4.0)
    d = np.full((2, 2, p.L), 250.0)
    extra = np.array([0.0, 10.0])[:, None, None] + np.array([20.0, 30.0])[None, :, None] + 4.0 * np.arange(1, p.L + 1)[None, None, :]
    np.testing.assert_allclose(snr_terms(d, inst, np.arange(2)), snr(d + extra, p))
    # (20) over the horizon: mean d - (S + D + E + g (L + 1) / 2)
    want = 250.0 - (np.array([160.0, 140.0])[:, None] + np.array([0.0, 10.0])[:, None] + np.array([20.0, 30.0])[None, :] + 4.0 * (p.L + 1) / 2)
    np.testing.assert_allclose(avg_distance_margin(d, inst, np.arange(2)), want)
    rolling = inst.replace(avg_constraint="rolling")
    assert rolling_margins(d, rolling, np.arange(2)).shape[-2] == 2


def test_nmpc_parameters_carry_the_growing_margins():
    from covert_nmpc.model.specs.snr import SNR
    from covert_nmpc.nmpc.options import ProblemShape

    p = paper_params()
    nodes = stationary_nodes(p, [[0.0, 0.0]])
    plain = hand_instance(p, [[0, -200, 150, 0, 0]], nodes, node_margins=[20.0])
    grown = plain.replace(node_prediction_growth=4.0)
    assert ProblemShape.of(plain) != ProblemShape.of(grown)
    shift = SNR.nlp_values(grown, ProblemShape.of(grown))["snr_shift"]
    np.testing.assert_allclose(shift[0, 0], 20.0 + 4.0 * np.arange(1, p.L + 1))
    assert SNR.nlp_values(plain, ProblemShape.of(plain))["snr_shift"].shape == (1, 1)


def test_instances_keep_the_growth_through_json_and_old_files_read_without_it():
    p = paper_params()
    inst = hand_instance(p, [[0, -200, 150, 0, 0]], stationary_nodes(p, [[0.0, 0.0]]), node_margins=[20.0], node_prediction_growth=1.5)
    data = inst.to_dict()
    assert data["node_prediction_growth"] == 1.5
    back = PlanningInstance.from_dict(json.loads(json.dumps(data)))
    assert back.node_prediction_growth == 1.5
    del data["node_prediction_growth"]
    assert PlanningInstance.from_dict(data).node_prediction_growth == 0.0
    assert "node_prediction_growth" not in inst.replace(node_prediction_growth=0.0).to_dict()
    assert inst.nominal().node_prediction_growth == 0.0
    old = dict(data, format="covert-instance/1", node_prediction_growth=1.0)
    with pytest.raises(InputError, match="node_prediction_growth"):
        PlanningInstance.from_dict(old)
    with pytest.raises(InputError, match="node_prediction_growth"):
        inst.replace(node_prediction_growth=-1.0)


# -- configuration -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "line, field",
    [
        ("sensing_range = 0.0", "estimation.sensing_range"),
        ("uav_sensing_range = -5.0", "estimation.uav_sensing_range"),
        ("pointing_error = 1.0", "estimation.pointing_error"),
        ("pointing_error = -0.001", "estimation.pointing_error"),
        ("node_prediction_growth = -1.0", "estimation.node_prediction_growth"),
        ('velocity_window = 0\nnode_predictor = "constant-velocity"', "estimation.velocity_window"),
        ("velocity_window = 5", "estimation.velocity_window"),
        ('node_predictor = "oracle"', "node_predictor"),
    ],
)
def test_bad_sensing_keys_name_the_field(line, field):
    with pytest.raises(InputError) as err:
        scenario_with(line)
    assert field in str(err.value)


def test_kalman_mode_refuses_a_node_predictor():
    with pytest.raises(InputError, match="estimation.node_predictor"):
        scenario_with('node_predictor = "constant-velocity"', preset="paper-case2", mode="kalman")


def test_unset_keys_leave_the_scenario_text_unchanged():
    from covert_nmpc.config.scenario import load_scenario, scenario_to_toml

    text = scenario_to_toml(load_scenario("paper-case1"))
    for key in ("sensing_range", "pointing_error", "uav_sensing_range", "node_prediction_growth", "node_predictor", "velocity_window"):
        assert key not in text


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["tree-exact", "tree-paper", "nmpc"])
def test_every_backend_plans_with_the_growing_margins(backend):
    """A plan that a backend calls feasible keeps the SNR with E_j + g l, judged by the
    shared checker; the plan it makes without the growth does not always."""
    from covert_nmpc.model.plan import score_plan
    from covert_nmpc.planners import PlannerContext, PlanStatus, make_planner

    s = parse_scenario(preset_text("fixed-wing-case1")).with_backend(backend).with_horizon(3)
    sim = Simulation(s)
    uavs = np.array([u.state for u in s.uavs])
    e = sim.estimators[0].estimate(0, uavs, build_world(s).positions(np.arange(sim.predict_horizon + 1.0)))
    grown = sim.instance_for(0, 0, e, None).cut(3).replace(node_prediction_growth=25.0)
    planner = make_planner(backend, PlannerContext(uav=0), s.planner.options)
    result = planner.plan(grown)
    assert result.status in (PlanStatus.OPTIMAL, PlanStatus.FEASIBLE)
    assert score_plan(grown, result.controls).feasible
    plain = make_planner(backend, PlannerContext(uav=0), s.planner.options).plan(grown.replace(node_prediction_growth=0.0))
    judged = score_plan(grown, plain.controls)
    assert np.min(judged.margins.snr) < np.min(score_plan(grown, result.controls).margins.snr)


def test_the_preflight_check_counts_the_camera_and_the_growth():
    from covert_nmpc.feasibility import check_scenario

    assert not check_scenario(scenario_with("node_prediction_growth = 10.0")).refusals
    report = check_scenario(scenario_with("node_prediction_growth = 400.0"))
    assert any("robust combined SNR stays below C" in r for r in report.refusals)
    facts = check_scenario(scenario_with("pointing_error = 0.003\nsensing_range = 2000.0")).facts
    # 20 m + 0.003 * 2000^2 / 150 m (the middle of the band 60-240 m) = 100 m
    assert any("camera: pointing error 3 mrad; a node fix errs by up to 100 m at 2000 m" in f for f in facts)


@pytest.mark.parametrize("mode, preset", [("bounded", "paper-case1"), ("kalman", "paper-case2")])
def test_the_first_estimate_is_a_cue_at_any_range(mode, preset):
    s = scenario_with("sensing_range = 300.0\npointing_error = 0.003", preset=preset, mode=mode)
    future = _truth(s)
    far = np.array([[5000.0, 0.0, 150.0, 0.0, 0.0], [5000.0, 400.0, 150.0, 0.0, 0.0]])
    est = (BoundedEstimator if mode == "bounded" else KalmanEstimator)(s, 0, np.random.default_rng(3))
    first = est.estimate(0, far, future)
    assert np.all(first.node_age == 0) and np.all(np.isfinite(first.node_trajectories))
    if mode == "bounded":
        err = np.linalg.norm(first.node_trajectories[:, 0, :2] - future[:, 0, :2], axis=1)
        assert np.all(err <= first.node_margins + 1e-9) and np.all(first.node_margins > 100.0)
    assert np.all(est.estimate(1, far, _truth(s, 1)).node_age == 1)
