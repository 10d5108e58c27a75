"""The slot step of the kinematics (1) against independent computations.

References: ``scipy.integrate.solve_ivp`` at rtol = atol = 1e-12 on a right-hand side
written here (not the model's), closed-form straight lines and circles, and exact
properties of the flow (translation invariance, rotation equivariance, two half
slots equal one slot). The issue asks for < 1e-3 m per slot; the step is closed
form, so these tests assert 1e-6 m (observed: below 1e-11 m).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from covert_nmpc.model import ControlGrid, ModelParams, rollout, step, step_casadi
from covert_nmpc.model.kinematics import advance, derivative

G = 9.81
POS_TOL = 1e-6  # m per slot (the requirement is 1e-3 m)
ANGLE_TOL = 1e-9  # rad

PARAMS = ModelParams(n_v=4)  # speed box [V_max/4, V_max] = [7.5, 30] m/s


def rhs(_t: float, s: np.ndarray, v: float, mu: float, phi: float) -> list[float]:
    """Right-hand side of (1), written independently of the model."""
    _, _, _, theta, psi = s
    return [
        v * math.cos(theta) * math.cos(psi),
        v * math.cos(theta) * math.sin(psi),
        v * math.sin(theta),
        mu,
        G * math.tan(phi) / v,
    ]


def reference_step(state: np.ndarray, control: np.ndarray, tau: float) -> np.ndarray:
    sol = solve_ivp(rhs, (0.0, tau), np.asarray(state, float), method="DOP853", rtol=1e-12, atol=1e-12, args=tuple(control))
    assert sol.success, sol.message
    return sol.y[:, -1]


def random_box_cases(rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    p = PARAMS
    cases = []
    for _ in range(n):
        state = np.array(
            [rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(0, 300), rng.uniform(-1.5, 1.5), rng.uniform(-np.pi, np.pi)]
        )
        control = np.array([rng.uniform(p.V_max / p.n_v, p.V_max), rng.uniform(-p.U_max, p.U_max), rng.uniform(-p.Phi_max, p.Phi_max)])
        cases.append((state, control))
    return cases


def edge_cases() -> list[tuple[str, np.ndarray, np.ndarray]]:
    p = PARAMS
    s = np.array([10.0, -20.0, 150.0, 0.2, 0.7])
    v = 17.0
    omega = G * math.tan(0.3) / v
    cases = [
        ("mu=0", s, np.array([v, 0.0, 0.4])),
        ("phi=0", s, np.array([v, -0.8, 0.0])),
        ("mu=phi=0", s, np.array([v, 0.0, 0.0])),
        ("v=V_max/n_v", s, np.array([p.V_max / p.n_v, p.U_max, p.Phi_max])),
        ("v=V_max, corners", s, np.array([p.V_max, -p.U_max, -p.Phi_max])),
        # mu - omega tiny but non-zero: the sinc argument of the (theta - psi) phase
        ("mu-omega=1e-9", s, np.array([v, omega + 1e-9, 0.3])),
        ("mu+omega=-1e-9", s, np.array([v, -omega - 1e-9, 0.3])),
        ("mu=1e-10", s, np.array([v, 1e-10, 0.0])),
        ("phi=1e-10", s, np.array([v, 0.0, 1e-10])),
        ("mu-omega=1e-4", s, np.array([v, omega + 1e-4, 0.3])),
    ]
    for theta in (math.pi / 2 - 1e-7, math.pi / 2, math.pi / 2 + 1e-3, -math.pi / 2):
        cases.append((f"theta={theta:.9f}", np.array([0.0, 0.0, 100.0, theta, -2.0]), np.array([25.0, 0.5, -0.2])))
    return cases


def assert_close_step(got: np.ndarray, ref: np.ndarray, label: str) -> None:
    pos_err = float(np.linalg.norm(got[:3] - ref[:3]))
    ang_err = float(np.max(np.abs(got[3:] - ref[3:])))
    assert pos_err < POS_TOL, f"{label}: position error {pos_err:.3e} m >= {POS_TOL} (got {got}, ref {ref})"
    assert ang_err < ANGLE_TOL, f"{label}: angle error {ang_err:.3e} rad (got {got[3:]}, ref {ref[3:]})"


def test_reference_rhs_matches_model_derivative() -> None:
    for state, control in random_box_cases(np.random.default_rng(1), 20):
        np.testing.assert_allclose(derivative(state, control), rhs(0.0, state, *control), rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("tau", [1.0, 2.5])
def test_step_against_solve_ivp_random_box(tau: float) -> None:
    worst = 0.0
    for k, (state, control) in enumerate(random_box_cases(np.random.default_rng(int(tau * 10)), 60)):
        got = step(state, control, tau)
        ref = reference_step(state, control, tau)
        assert_close_step(got, ref, f"case {k} state={state} control={control}")
        worst = max(worst, float(np.linalg.norm(got[:3] - ref[:3])))
    assert worst < POS_TOL


@pytest.mark.parametrize("label,state,control", edge_cases(), ids=[c[0] for c in edge_cases()])
def test_step_against_solve_ivp_edge_cases(label: str, state: np.ndarray, control: np.ndarray) -> None:
    got = step(state, control, 1.0)
    assert np.all(np.isfinite(got)), f"{label}: non-finite step {got}"
    assert_close_step(got, reference_step(state, control, 1.0), label)


def test_batched_step_against_solve_ivp() -> None:
    cases = random_box_cases(np.random.default_rng(7), 25)
    states = np.array([c[0] for c in cases])
    controls = np.array([c[1] for c in cases])
    got = step(states, controls, 1.0)
    for k, (state, control) in enumerate(cases):
        assert_close_step(got[k], reference_step(state, control, 1.0), f"batch row {k}")


def test_straight_line_closed_form() -> None:
    s = np.array([1.0, 2.0, 100.0, 0.3, -2.2])
    v, tau = 22.0, 1.5
    got = step(s, [v, 0.0, 0.0], tau)
    expected = s[:3] + v * tau * np.array([math.cos(0.3) * math.cos(-2.2), math.cos(0.3) * math.sin(-2.2), math.sin(0.3)])
    np.testing.assert_allclose(got[:3], expected, atol=1e-12)
    np.testing.assert_allclose(got[3:], s[3:], atol=0)


@pytest.mark.parametrize("phi", [0.5, -0.5, 0.05])
def test_level_turn_is_a_circle(phi: float) -> None:
    """mu = 0, theta = 0: a horizontal circle of radius v^2 / (g tan phi)."""
    v, psi0, tau, n_slots = 30.0, 0.4, 1.0, 12
    radius = v * v / (G * math.tan(phi))  # signed: > 0 turns left (counter-clockwise)
    omega = G * math.tan(phi) / v
    s0 = np.array([50.0, -30.0, 120.0, 0.0, psi0])
    track = rollout(s0, np.tile([v, 0.0, phi], (n_slots, 1)), tau)
    centre = s0[:2] + radius * np.array([-math.sin(psi0), math.cos(psi0)])
    t = tau * np.arange(n_slots + 1)
    psi = psi0 + omega * t
    expected_xy = centre + radius * np.stack([np.sin(psi), -np.cos(psi)], axis=-1)
    err = np.max(np.linalg.norm(track[:, :2] - expected_xy, axis=-1))
    assert err < 1e-9, f"circle of radius {radius:.3f} m: max position error {err:.3e} m"
    np.testing.assert_allclose(np.linalg.norm(track[:, :2] - centre, axis=-1), abs(radius), rtol=1e-12)
    np.testing.assert_allclose(track[:, 2], 120.0, atol=1e-12)
    np.testing.assert_allclose(track[:, 4], psi, atol=1e-12)


def test_vertical_loop_is_a_circle() -> None:
    """phi = 0, mu != 0: a vertical circle of radius v / mu in the plane of psi."""
    v, mu, psi = 20.0, 0.7, 1.1
    s0 = np.array([0.0, 0.0, 100.0, 0.0, psi])
    track = rollout(s0, np.tile([v, mu, 0.0], (5, 1)), 1.0)
    r = v / mu
    theta = mu * np.arange(6)
    horizontal = r * np.sin(theta)
    np.testing.assert_allclose(track[:, 0], horizontal * math.cos(psi), atol=1e-9)
    np.testing.assert_allclose(track[:, 1], horizontal * math.sin(psi), atol=1e-9)
    np.testing.assert_allclose(track[:, 2], 100.0 + r * (1 - np.cos(theta)), atol=1e-9)


def test_rollout_equals_repeated_step() -> None:
    rng = np.random.default_rng(3)
    states = np.array([c[0] for c in random_box_cases(rng, 6)])
    controls = np.stack([np.array([c[1] for c in random_box_cases(rng, 4)]) for _ in range(6)])  # (6, 4, 3)
    track = rollout(states, controls, 1.0)
    assert track.shape == (6, 5, 5)
    np.testing.assert_array_equal(track[:, 0], states)
    cur = states
    for l in range(4):
        cur = step(cur, controls[:, l], 1.0)
        np.testing.assert_array_equal(track[:, l + 1], cur)


def test_advance_with_grid_rates_equals_step() -> None:
    """The tree search applies the grid's precomputed slot rates; same bits as step."""
    rng = np.random.default_rng(4)
    params = ModelParams()
    grid = ControlGrid(params)
    states = np.array([c[0] for c in random_box_cases(rng, 7)])[:, None, :]
    np.testing.assert_array_equal(advance(states, grid.rates), step(states, grid.commands, params.tau, params.g))
    assert not grid.commands.flags.writeable


def test_batch_shapes_broadcast() -> None:
    rng = np.random.default_rng(4)
    s = np.array([c[0] for c in random_box_cases(rng, 4)]).reshape(4, 1, 5)
    u = np.array([c[1] for c in random_box_cases(rng, 6)]).reshape(1, 6, 3)
    out = step(s, u, 1.0)
    assert out.shape == (4, 6, 5)
    for a in range(4):
        for b in range(6):
            np.testing.assert_allclose(out[a, b], step(s[a, 0], u[0, b], 1.0), rtol=0, atol=1e-12)
    # one state, many controls; many states, one control
    assert step(s[0, 0], u[0], 1.0).shape == (6, 5)
    assert step(s[:, 0], u[0, 0], 1.0).shape == (4, 5)
    # rollout: one state, a batch of control sequences
    seqs = np.broadcast_to(u[0, :3], (7, 3, 3)) + rng.uniform(-0.01, 0.01, (7, 3, 3))
    tr = rollout(s[0, 0], seqs, 1.0)
    assert tr.shape == (7, 4, 5)
    np.testing.assert_allclose(tr[2], rollout(s[0, 0], seqs[2], 1.0), atol=1e-12)


# -- exact properties of the flow, as property tests -------------------------------
angles = st.floats(-math.pi, math.pi)
controls_st = st.tuples(st.floats(PARAMS.V_max / PARAMS.n_v, PARAMS.V_max), st.floats(-1.0, 1.0), st.floats(-0.5, 0.5))


@settings(max_examples=60, deadline=None)
@given(theta=st.floats(-1.4, 1.4), psi=angles, u=controls_st, tau=st.floats(0.1, 3.0))
def test_two_half_slots_equal_one_slot(theta: float, psi: float, u: tuple, tau: float) -> None:
    s = np.array([3.0, -4.0, 100.0, theta, psi])
    whole = step(s, u, tau)
    halves = step(step(s, u, tau / 2), u, tau / 2)
    err = float(np.max(np.abs(whole - halves)))
    assert err < 1e-9, f"one slot vs two halves differ by {err:.3e} (state {s}, control {u}, tau {tau})"


@settings(max_examples=40, deadline=None)
@given(theta=st.floats(-1.4, 1.4), psi=angles, u=controls_st, shift=st.tuples(*[st.floats(-1e3, 1e3)] * 3), rot=angles)
def test_translation_invariance_and_heading_equivariance(theta, psi, u, shift, rot) -> None:
    s = np.array([0.0, 0.0, 0.0, theta, psi])
    base = step(s, u, 1.0)
    moved = step(s + np.r_[shift, 0.0, 0.0], u, 1.0)
    np.testing.assert_allclose(moved[:3] - np.asarray(shift), base[:3], atol=1e-9)
    rotated = step(s + np.array([0, 0, 0, 0, rot]), u, 1.0)
    c, sn = math.cos(rot), math.sin(rot)
    expected_xy = np.array([c * base[0] - sn * base[1], sn * base[0] + c * base[1]])
    np.testing.assert_allclose(rotated[:2], expected_xy, atol=1e-9, err_msg=f"rotation by {rot} of {base[:2]}")
    assert abs(rotated[2] - base[2]) < 1e-9


@settings(max_examples=40, deadline=None)
@given(theta=st.floats(-1.5, 1.5), psi=angles, u=controls_st)
def test_slot_length_is_v_tau(theta: float, psi: float, u: tuple) -> None:
    """The path length over a slot is v tau, so the chord is at most v tau."""
    s = np.array([0.0, 0.0, 100.0, theta, psi])
    chord = float(np.linalg.norm(step(s, u, 1.0)[:3] - s[:3]))
    assert chord <= u[0] * 1.0 + 1e-9, f"chord {chord} > v tau = {u[0]}"
    # and at least v tau cos(total turning), a crude lower bound for short slots
    assert chord >= 0.5 * u[0], f"chord {chord} too short for v = {u[0]}"


# -- CasADi ------------------------------------------------------------------------
ca = pytest.importorskip("casadi")


def casadi_functions(tau: float):
    x = ca.SX.sym("x", 5)
    u = ca.SX.sym("u", 3)
    out = step_casadi(x, u, tau, G)
    f = ca.Function("f", [x, u], [out])
    jac = ca.Function("J", [x, u], [ca.jacobian(out, ca.vertcat(x, u))])
    return f, jac


def test_step_casadi_equals_step() -> None:
    f, _ = casadi_functions(1.0)
    cases = [(c[1], c[2]) for c in edge_cases()] + random_box_cases(np.random.default_rng(11), 40)
    for state, control in cases:
        got = np.array(f(state, control)).ravel()
        ref = step(state, control, 1.0)
        err = float(np.max(np.abs(got - ref)))
        assert err < 1e-9, f"casadi vs numpy differ by {err:.3e} at state {state}, control {control}"


def test_step_casadi_on_mx_and_dm() -> None:
    s = np.array([1.0, 2.0, 150.0, 0.1, -0.3])
    u = np.array([30.0, 0.0, 0.0])
    dm = np.array(step_casadi(ca.DM(s), ca.DM(u), 1.0)).ravel()
    np.testing.assert_allclose(dm, step(s, u, 1.0), atol=1e-12)
    x = ca.MX.sym("x", 5)
    v = ca.MX.sym("u", 3)
    f = ca.Function("f", [x, v], [step_casadi(x, v, 1.0)])
    np.testing.assert_allclose(np.array(f(s, u)).ravel(), step(s, u, 1.0), atol=1e-12)


def numeric_jacobian(state: np.ndarray, control: np.ndarray, h: float = 1e-6) -> np.ndarray:
    z0 = np.r_[state, control]
    cols = []
    for k in range(8):
        dz = np.zeros(8)
        dz[k] = h
        plus, minus = z0 + dz, z0 - dz
        cols.append((step(plus[:5], plus[5:], 1.0) - step(minus[:5], minus[5:], 1.0)) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize(
    "control",
    [[30.0, 0.0, 0.0], [20.0, 0.0, 0.3], [20.0, 0.6, 0.0], [17.0, G * math.tan(0.3) / 17.0 + 1e-7, 0.3], [25.0, -0.9, 0.45]],
    ids=["mu=omega=0", "mu=0", "phi=0", "mu-omega~1e-7", "generic"],
)
def test_casadi_jacobian_finite_and_matches_differences(control: list[float]) -> None:
    _, jac = casadi_functions(1.0)
    state = np.array([5.0, -7.0, 150.0, 0.15, 0.8])
    J = np.array(jac(state, control))
    assert J.shape == (5, 8)
    assert np.all(np.isfinite(J)), f"non-finite jacobian at control {control}:\n{J}"
    Jn = numeric_jacobian(state, np.asarray(control))
    err = float(np.max(np.abs(J - Jn)))
    assert err < 1e-5, f"casadi jacobian differs from central differences by {err:.3e} at control {control}"
