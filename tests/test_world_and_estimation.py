"""Roads, node motion, transmission schedules, and per-UAV estimation (S1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covert_nmpc.config.scenario import ConstraintMode, load_scenario, parse_scenario, preset_text
from covert_nmpc.sim.estimation import BoundedEstimator, KalmanEstimator, uniform_ball
from covert_nmpc.world.nodes import ScheduleConfig
from covert_nmpc.world.roads import Road, RoadConfig, RoadKind


def test_ellipse_road_is_closed_with_the_right_perimeter():
    a, b = 120.0, 80.0
    road = Road(RoadConfig("loop", RoadKind.ELLIPSE, semi_axes=(a, b)))
    ramanujan = math.pi * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))
    assert road.length == pytest.approx(ramanujan, rel=1e-4)
    np.testing.assert_allclose(road.position(0.0), [a, 0, 0], atol=1e-9)
    np.testing.assert_allclose(road.position(road.length), road.position(0.0), atol=1e-9)
    np.testing.assert_allclose(road.position(road.length + 10.0), road.position(10.0), atol=1e-9)


def test_open_road_clamps_at_its_end_and_nodes_move_at_their_speed():
    road = Road(RoadConfig("r", RoadKind.POLYLINE, points=((0.0, 0.0), (100.0, 0.0), (100.0, 50.0))))
    assert road.length == pytest.approx(150.0)
    np.testing.assert_allclose(road.position(120.0), [100, 20, 0])
    np.testing.assert_allclose(road.position(1000.0), [100, 50, 0])
    np.testing.assert_allclose(road.position(-5.0), [0, 0, 0])


def test_sine_road_follows_its_formula():
    cfg = RoadConfig("s", RoadKind.SINE, origin=(10.0, 5.0), length=800.0, amplitude=60.0, wavelength=400.0)
    road = Road(cfg)
    pts = road.position(np.linspace(0, road.length, 50))
    u = pts[:, 0] - 10.0
    np.testing.assert_allclose(pts[:, 1] - 5.0, 60.0 * np.sin(2 * np.pi * u / 400.0), atol=0.05)


def test_paper_case_nodes_move_along_their_road():
    s = load_scenario("paper-case2")
    from covert_nmpc.sim.simulator import build_world

    world = build_world(s)
    pos = world.positions(np.arange(0, 11.0))
    steps = np.linalg.norm(np.diff(pos, axis=1), axis=-1)
    np.testing.assert_allclose(steps, 2.0, rtol=0.02)  # 2 m/s along a curve, chords ~ arcs
    assert np.all(pos[..., 2] == 0)


def test_schedule_is_periodic():
    sched = ScheduleConfig(period=4, on=3, offset=1)
    np.testing.assert_array_equal(sched.transmitting(np.arange(8)), [1, 1, 0, 1, 1, 1, 0, 1])


def test_uniform_ball_is_inside_and_fills_the_ball():
    rng = np.random.default_rng(0)
    pts = uniform_ball(rng, np.full(20000, 10.0), 3)
    r = np.linalg.norm(pts, axis=1)
    assert r.max() <= 10.0 + 1e-12
    assert r.max() > 9.9
    assert np.mean(r < 5.0) == pytest.approx(0.125, abs=0.01)  # volume fraction (1/2)^3
    assert np.all(uniform_ball(rng, np.zeros(5), 2) == 0)


def _truth(s):
    from covert_nmpc.sim.simulator import build_world

    world = build_world(s)
    uavs = np.array([u.state for u in s.uavs])
    return world, uavs


def test_bounded_estimates_stay_within_their_bounds_and_own_state_is_exact():
    s = load_scenario("paper-case3")
    world, uavs = _truth(s)
    D, E = s.uav_bounds(), s.node_bounds()
    for i in range(3):
        est = BoundedEstimator(s, i, np.random.default_rng(i))
        for k in range(50):
            future = world.positions(k + np.arange(4.0))
            e = est.estimate(k, uavs, future)
            np.testing.assert_array_equal(e.uav_states[i], uavs[i])
            err = np.linalg.norm(e.uav_states[:, :3] - uavs[:, :3], axis=1)
            assert np.all(err <= D[i] + 1e-9)
            shift = e.node_trajectories - future
            assert np.all(shift[..., 2] == 0)
            # one shift per node for the whole horizon
            np.testing.assert_allclose(shift, np.repeat(shift[:, :1], 4, axis=1), atol=1e-9)
            assert np.all(np.linalg.norm(shift[:, 0, :2], axis=1) <= E[i] + 1e-9)
            np.testing.assert_array_equal(e.uav_margins, np.where(np.arange(3) == i, 0.0, D[i]))
            np.testing.assert_array_equal(e.node_margins, E[i])


def test_nominal_constraints_keep_the_errors_but_zero_the_margins():
    s = load_scenario("paper-case1").with_backend("random", ConstraintMode.NOMINAL)
    world, uavs = _truth(s)
    e = BoundedEstimator(s, 0, np.random.default_rng(1)).estimate(0, uavs, world.positions(np.arange(4.0)))
    assert np.all(e.uav_margins == 0) and np.all(e.node_margins == 0)
    assert np.linalg.norm(e.uav_states[1, :3] - uavs[1, :3]) > 0


def _kalman_scenario(margin_source: str = "config"):
    text = preset_text("paper-case2").replace('mode = "bounded"', f'mode = "kalman"\nmargin_source = "{margin_source}"')
    return parse_scenario(text)


@pytest.mark.parametrize("margin_source", ["config", "covariance"])
def test_kalman_filter_tracks_moving_nodes(margin_source):
    s = _kalman_scenario(margin_source)
    world, uavs = _truth(s)
    est = KalmanEstimator(s, 0, np.random.default_rng(3))
    errors = []
    for k in range(60):
        future = world.positions(k + np.arange(4.0))
        e = est.estimate(k, uavs, future)
        errors.append(np.linalg.norm(e.node_trajectories[:, 0, :2] - future[:, 0, :2], axis=1))
        if margin_source == "covariance" and k > 0:
            assert np.all(e.node_margins > 0)
            assert e.uav_margins[0] == 0
    errors = np.array(errors)
    meas_std = s.estimation.kalman.node_measurement_std
    # after convergence the filtered error is well below the raw measurement error (~1.25 sigma in 2-D)
    assert np.mean(errors[20:]) < 1.25 * meas_std
    if margin_source == "config":
        np.testing.assert_array_equal(e.node_margins, s.node_bounds()[0])
