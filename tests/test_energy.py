"""The propulsion energy (docs/model.md section 15) against independent references.

The slot energy is checked against solve_ivp of the power along the exact slot, with the
load factor derived here from the kinematics (the lift per unit mass is the part of
``a - g_vec`` normal to the velocity), not from the module's closed form; the flight's
energy in metrics.json against a computation from the log by the clipped formula.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad, solve_ivp

from covert_nmpc.config.scenario import load_scenario, parse_scenario, preset_text, scenario_to_toml
from covert_nmpc.errors import InputError
from covert_nmpc.model.energy import (
    EnergyParams,
    flight_energy,
    load_factor_squared,
    power,
    slot_energy,
    slot_energy_unclipped,
    speed_step_energy,
)
from covert_nmpc.model.kinematics import step
from covert_nmpc.model.params import GRAVITY
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation

P = EnergyParams()
G = GRAVITY


def velocity(t, theta0, psi0, v, mu, phi):
    """The velocity vector of the kinematics (1) at time t into the slot."""
    theta = theta0 + mu * t
    psi = psi0 + G * math.tan(phi) / v * t
    return v * np.array([math.cos(theta) * math.cos(psi), math.cos(theta) * math.sin(psi), math.sin(theta)])


def power_from_kinematics(t, theta0, psi0, v, mu, phi, params=P):
    """P(t) with the lift from the kinematics: n = |(a - g_vec) normal to V| / g."""
    h = 1e-5
    a = (velocity(t + h, theta0, psi0, v, mu, phi) - velocity(t - h, theta0, psi0, v, mu, phi)) / (2 * h)
    V = velocity(t, theta0, psi0, v, mu, phi)
    e = V / np.linalg.norm(V)
    specific = a - np.array([0.0, 0.0, -G])
    normal = specific - np.dot(specific, e) * e
    n2 = float(np.dot(normal, normal)) / G**2
    return params.c1 * v**3 + params.c2 / v * n2 + params.mass * G * V[2]


def energy_by_ivp(theta0, psi0, v, mu, phi, tau=1.0, params=P):
    sol = solve_ivp(
        lambda t, y: [max(0.0, power_from_kinematics(t, theta0, psi0, v, mu, phi, params))],
        (0.0, tau), [0.0], method="DOP853", rtol=1e-11, atol=1e-9,
    )
    return float(sol.y[0, -1])


commands = st.tuples(
    st.floats(-1.2, 1.2),  # theta0
    st.floats(-3.0, 3.0),  # psi0
    st.floats(8.0, 30.0),  # v
    st.floats(-1.0, 1.0),  # mu
    st.floats(-0.5, 0.5),  # phi
)


@settings(max_examples=60, deadline=None)
@given(commands)
def test_slot_energy_equals_solve_ivp_of_the_power_along_the_exact_slot(command):
    theta0, psi0, v, mu, phi = command
    ref = energy_by_ivp(theta0, psi0, v, mu, phi)
    got = float(slot_energy(theta0, v, mu, phi, 1.0, P))
    assert got == pytest.approx(ref, rel=1e-6, abs=1e-6)


def test_a_slot_that_crosses_zero_power_is_clipped_where_the_dive_starts():
    # from a climb to a dive: the power falls below 0 part way, and that part is not charged
    theta0, v, mu, phi = 0.3, 25.0, -1.0, 0.0
    p = power(np.linspace(0, 1, 101), theta0, v, mu, phi, P)
    assert p[0] > 0 > p[-1]
    clipped, raw = float(slot_energy(theta0, v, mu, phi, 1.0, P)), float(slot_energy_unclipped(theta0, v, mu, phi, 1.0, P))
    assert clipped > raw
    assert clipped == pytest.approx(energy_by_ivp(theta0, 0.0, v, mu, phi), rel=1e-6)


def test_the_unclipped_closed_form_is_the_issue_s_with_the_climb_from_the_kinematics():
    rng = np.random.default_rng(7)
    for _ in range(20):
        theta0, v, mu, phi, tau = rng.uniform(-0.3, 0.3), rng.uniform(10, 30), rng.uniform(-0.4, 0.4), rng.uniform(-0.5, 0.5), 1.0
        z0, z1 = 0.0, float(step(np.array([0.0, 0.0, 0.0, theta0, 0.2]), np.array([v, mu, phi]), tau)[2])
        theta1 = theta0 + mu * tau
        cos2 = tau / 2 * (1 + math.cos(2 * theta0 + mu * tau) * np.sinc(mu * tau / math.pi))
        by_hand = (
            tau * P.c1 * v**3
            + P.c2 / v * (tau * v**2 * mu**2 / G**2 + cos2 / math.cos(phi) ** 2)
            + 2 * P.c2 / G * (math.sin(theta1) - math.sin(theta0))
            + P.mass * G * (z1 - z0)
        )
        assert float(slot_energy_unclipped(theta0, v, mu, phi, tau, P)) == pytest.approx(by_hand, rel=1e-10)


def test_level_flight_needs_100_w_at_its_best_speed_and_a_climb_about_1_kw():
    v = P.best_level_speed
    assert v == pytest.approx(30.0, abs=0.01)
    assert float(power(0.0, 0.0, v, 0.0, 0.0, P)) == pytest.approx(100.0, rel=1e-4)
    assert float(load_factor_squared(0.0, v, 0.0, 0.0)) == 1.0
    # a steady climb at 0.35 rad: m g v sin(theta) plus the drags
    assert float(power(0.0, 0.35, 30.0, 0.0, 0.0, P)) == pytest.approx(10 * G * 30 * math.sin(0.35) + P.c1 * 30**3 + P.c2 / 30 * math.cos(0.35) ** 2, rel=1e-12)


def test_speed_steps_charge_only_speeding_up_and_nothing_without_a_previous_command():
    assert float(speed_step_energy(30.0, 15.0, 10.0)) == pytest.approx(0.5 * 10 * (900 - 225))
    assert float(speed_step_energy(15.0, 30.0, 10.0)) == 0.0
    assert float(speed_step_energy(30.0, np.nan, 10.0)) == 0.0


def test_flight_energy_adds_slots_and_steps_over_the_flown_slots_only():
    theta0 = np.zeros((3, 2))
    cmds = np.array([[[20.0, 0, 0], [30, 0, 0]], [[30.0, 0, 0], [30, 0, 0]], [[25.0, 0, 0], [15, 0, 0]]])
    flown = np.array([[True, True], [True, True], [True, False]])
    e = flight_energy(theta0, cmds, flown, 1.0, P)
    level = lambda v: P.c1 * v**3 + P.c2 / v  # noqa: E731
    assert e[0] == pytest.approx(level(20) + level(30) + 0.5 * P.mass * (900 - 400) + level(25))
    assert e[1] == pytest.approx(2 * level(30))


def test_metrics_energy_equals_the_clipped_formula_recomputed_from_the_log():
    scenario = load_scenario("fixed-wing-case1").with_backend("random")
    from dataclasses import replace

    scenario = replace(scenario, run=replace(scenario.run, slots=6))
    log = Simulation(scenario).run()
    m = compute_metrics(log)
    tau = log.meta["params"]["tau"]
    for h, uav in enumerate(m.per_uav):
        total, v_prev = 0.0, None
        for k in range(log.slots_done):
            v, mu, phi = log.commands[k, h]
            theta0 = log.uav_states[k, h, 3]
            n2 = lambda t: (math.cos(theta0 + mu * t) + v * mu / G) ** 2 + math.cos(theta0 + mu * t) ** 2 * math.tan(phi) ** 2  # noqa: E731
            p = lambda t: max(0.0, P.c1 * v**3 + P.c2 / v * n2(t) + P.mass * G * v * math.sin(theta0 + mu * t))  # noqa: E731
            total += quad(p, 0.0, tau, limit=200, epsabs=1e-10, epsrel=1e-12)[0]
            if v_prev is not None:
                total += max(0.0, P.mass * (v**2 - v_prev**2) / 2)
            v_prev = v
        assert uav.energy is not None
        assert uav.energy.joules == pytest.approx(total, rel=1e-6)
        assert uav.energy.mean_power_w == pytest.approx(total / (tau * log.slots_done), rel=1e-6)
    assert m.to_dict()["per_uav"][0]["energy_J"] == m.per_uav[0].energy.joules


def test_energy_table_is_read_checked_and_kept_out_of_the_hash_when_unset():
    base = preset_text("paper-case1")
    assert "energy" not in scenario_to_toml(parse_scenario(base))
    s = parse_scenario(base + "\n[energy]\nc1 = 1e-3\nmass = 4.0\n")
    assert s.energy == EnergyParams(c1=1e-3, c2=P.c2, mass=4.0)
    assert "[energy]" in scenario_to_toml(s) and parse_scenario(scenario_to_toml(s)).energy == s.energy
    with pytest.raises(InputError, match="mass"):
        parse_scenario(base + "\n[energy]\nmass = -1.0\n")
    with pytest.raises(InputError, match="c3"):
        parse_scenario(base + "\n[energy]\nc3 = 1.0\n")
