"""Fixed-wing kinematics (1), integrated exactly over one slot.

With the command u = [v, mu, phi] held over a slot, theta and psi are linear in time
(theta' = mu, psi' = g tan(phi) / v), so the position has a closed form. Writing
cos(theta) cos(psi) = (cos(theta - psi) + cos(theta + psi)) / 2 and integrating a
cosine of a linear phase exactly,

    int_0^tau cos(a + b t) dt = tau * cos(a + b tau / 2) * sinc(b tau / 2),

with sinc(x) = sin(x) / x, gives the step below. It is exact (no integration error)
and smooth in every argument, which the NMPC needs. The same function body serves
numpy arrays (any leading batch shape) and CasADi symbols.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from covert_nmpc.model.params import GRAVITY

STATE_DIM = 5  #: [x, y, z, theta, psi]
CONTROL_DIM = 3  #: [v, mu, phi]

# Below this |x|, sinc uses its Taylor series (error < 1e-20), avoiding 0/0.
_SINC_SERIES_BELOW = 1e-3


def _np_sinc(x):
    """sin(x)/x, 1 at 0. For x != 0 the quotient is accurate in floating point down to
    the smallest x (sin(x) rounds to x there), so no series is needed."""
    x = np.asarray(x, dtype=float)
    return np.divide(np.sin(x), x, out=np.ones_like(x), where=x != 0)


def _casadi_ops():
    import casadi as ca

    def sinc(x):
        x2 = x * x
        series = 1 - x2 / 6 + x2 * x2 / 120
        safe = ca.if_else(ca.fabs(x) < _SINC_SERIES_BELOW, 1.0, x)
        return ca.if_else(ca.fabs(x) < _SINC_SERIES_BELOW, series, ca.sin(safe) / safe)

    return SimpleNamespace(sin=ca.sin, cos=ca.cos, tan=ca.tan, sinc=sinc)


_NUMPY_OPS = SimpleNamespace(sin=np.sin, cos=np.cos, tan=np.tan, sinc=_np_sinc)


def _increments(ops, theta, psi, v, mu, phi, tau, g):
    """Increments of [x, y, z, theta, psi] over one slot; shared by both backends."""
    omega = g * ops.tan(phi) / v  # heading rate psi'
    half = tau / 2
    # phases theta - psi and theta + psi evolve at rates mu - omega and mu + omega
    rate_m = mu - omega
    rate_p = mu + omega
    phase_m = theta - psi + rate_m * half
    phase_p = theta + psi + rate_p * half
    weight_m = tau * ops.sinc(rate_m * half)
    weight_p = tau * ops.sinc(rate_p * half)
    # cos(theta) cos(psi) = (cos(theta - psi) + cos(theta + psi)) / 2,
    # cos(theta) sin(psi) = (sin(theta + psi) - sin(theta - psi)) / 2
    dx = v / 2 * (weight_m * ops.cos(phase_m) + weight_p * ops.cos(phase_p))
    dy = v / 2 * (weight_p * ops.sin(phase_p) - weight_m * ops.sin(phase_m))
    dz = v * tau * ops.sin(theta + mu * half) * ops.sinc(mu * half)
    return dx, dy, dz, mu * tau, omega * tau


def step(states: np.ndarray, controls: np.ndarray, tau: float, g: float = GRAVITY) -> np.ndarray:
    """Advance states by one slot of length ``tau`` under constant controls.

    Parameters
    ----------
    states:
        Array ``(..., 5)`` of [x, y, z, theta, psi].
    controls:
        Array ``(..., 3)`` of [v, mu, phi], broadcastable against ``states``; v > 0.

    Returns
    -------
    Array of the broadcast shape ``(..., 5)``: the states at the end of the slot.
    """
    states = np.asarray(states, dtype=float)
    controls = np.asarray(controls, dtype=float)
    dx, dy, dz, dtheta, dpsi = _increments(
        _NUMPY_OPS,
        states[..., 3],
        states[..., 4],
        controls[..., 0],
        controls[..., 1],
        controls[..., 2],
        tau,
        g,
    )
    out = np.empty(np.broadcast_shapes(states.shape, controls.shape[:-1] + (STATE_DIM,)))
    out[..., 0] = states[..., 0] + dx
    out[..., 1] = states[..., 1] + dy
    out[..., 2] = states[..., 2] + dz
    out[..., 3] = states[..., 3] + dtheta
    out[..., 4] = states[..., 4] + dpsi
    return out


def step_casadi(state, control, tau: float, g: float = GRAVITY):
    """The same slot step for CasADi column vectors (5x1 state, 3x1 control)."""
    import casadi as ca

    dx, dy, dz, dtheta, dpsi = _increments(
        _casadi_ops(), state[3], state[4], control[0], control[1], control[2], tau, g
    )
    return ca.vertcat(state[0] + dx, state[1] + dy, state[2] + dz, state[3] + dtheta, state[4] + dpsi)


def rollout(state0: np.ndarray, controls: np.ndarray, tau: float, g: float = GRAVITY) -> np.ndarray:
    """States at l = 0..L from ``state0 (..., 5)`` under ``controls (..., L, 3)``.

    Returns an array ``(..., L + 1, 5)``; index 0 is ``state0``.
    """
    controls = np.asarray(controls, dtype=float)
    state = np.asarray(state0, dtype=float)
    n_slots = controls.shape[-2]
    batch = np.broadcast_shapes(state.shape[:-1], controls.shape[:-2])
    out = np.empty(batch + (n_slots + 1, STATE_DIM))
    out[..., 0, :] = state
    for l in range(n_slots):
        out[..., l + 1, :] = step(out[..., l, :], controls[..., l, :], tau, g)
    return out


def derivative(state: np.ndarray, control: np.ndarray, g: float = GRAVITY) -> np.ndarray:
    """Right-hand side of (1), for reference integration (``solve_ivp``) and tests."""
    x, y, z, theta, psi = state
    v, mu, phi = control
    return np.array(
        [
            v * np.cos(theta) * np.cos(psi),
            v * np.cos(theta) * np.sin(psi),
            v * np.sin(theta),
            mu,
            g * np.tan(phi) / v,
        ]
    )
