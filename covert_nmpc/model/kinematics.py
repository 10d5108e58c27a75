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

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from covert_nmpc.model.params import GRAVITY

STATE_DIM = 5  #: [x, y, z, theta, psi]
CONTROL_DIM = 3  #: [v, mu, phi]

# Below this |x|, sinc uses its Taylor series (error < 1e-20), avoiding 0/0.
_SINC_SERIES_BELOW = 1e-3


def _np_sinc(x):
    """sin(x)/x, 1 at 0. For x != 0 the quotient is accurate in floating point down to
    the smallest x (sin(x) rounds to x there), so no series is needed; x = 0 is replaced
    by 1e-20, whose sine rounds to itself, so the quotient is exactly 1 there."""
    x = np.asarray(x, dtype=float)
    safe = np.where(x == 0.0, 1e-20, x)
    return np.sin(safe) / safe


def _casadi_ops():
    import casadi as ca

    def sinc(x):
        x2 = x * x
        series = 1 - x2 / 6 + x2 * x2 / 120
        safe = ca.if_else(ca.fabs(x) < _SINC_SERIES_BELOW, 1.0, x)
        return ca.if_else(ca.fabs(x) < _SINC_SERIES_BELOW, series, ca.sin(safe) / safe)

    return SimpleNamespace(sin=ca.sin, cos=ca.cos, tan=ca.tan, sinc=sinc)


_NUMPY_OPS = SimpleNamespace(sin=np.sin, cos=np.cos, tan=np.tan, sinc=_np_sinc)


@dataclass(frozen=True)
class SlotRates:
    """What a command held over a slot fixes whatever the state (numpy arrays of the
    commands' shape, or CasADi expressions): the phase shifts and sinc weights of the
    horizontal motion, the climb's, and the angle increments."""

    shift_m: Any
    shift_p: Any
    weight_m: Any
    weight_p: Any
    v_half: Any
    v_tau: Any
    climb_shift: Any
    climb_weight: Any
    dtheta: Any
    dpsi: Any


def _rates(ops, v, mu, phi, tau, g) -> SlotRates:
    """The :class:`SlotRates` of commands (v, mu, phi); shared by both backends (and by
    a search that applies the same K commands to many states, :func:`slot_rates`)."""
    omega = g * ops.tan(phi) / v  # heading rate psi'
    half = tau / 2
    # phases theta - psi and theta + psi evolve at rates mu - omega and mu + omega
    rate_m = mu - omega
    rate_p = mu + omega
    return SlotRates(
        shift_m=rate_m * half,
        shift_p=rate_p * half,
        weight_m=tau * ops.sinc(rate_m * half),
        weight_p=tau * ops.sinc(rate_p * half),
        v_half=v / 2,
        v_tau=v * tau,
        climb_shift=mu * half,
        climb_weight=ops.sinc(mu * half),
        dtheta=mu * tau,
        dpsi=omega * tau,
    )


def _position_increments(ops, theta, psi, r: SlotRates):
    """Increments of [x, y, z] over one slot from the slot's start angles and its rates."""
    phase_m = theta - psi + r.shift_m
    phase_p = theta + psi + r.shift_p
    # cos(theta) cos(psi) = (cos(theta - psi) + cos(theta + psi)) / 2,
    # cos(theta) sin(psi) = (sin(theta + psi) - sin(theta - psi)) / 2
    dx = r.v_half * (r.weight_m * ops.cos(phase_m) + r.weight_p * ops.cos(phase_p))
    dy = r.v_half * (r.weight_p * ops.sin(phase_p) - r.weight_m * ops.sin(phase_m))
    dz = r.v_tau * ops.sin(theta + r.climb_shift) * r.climb_weight
    return dx, dy, dz


def slot_rates(controls: np.ndarray, tau: float | np.ndarray, g: float = GRAVITY) -> SlotRates:
    """The state-independent part of :func:`step` for ``controls (..., 3)``, to apply
    the same commands to many states with :func:`advance` (a grid search does)."""
    controls = np.asarray(controls, dtype=float)
    return _rates(_NUMPY_OPS, controls[..., 0], controls[..., 1], controls[..., 2], tau, g)


def advance(states: np.ndarray, rates: SlotRates) -> np.ndarray:
    """:func:`step` with the commands' :func:`slot_rates` computed beforehand (same bits).

    ``states (..., 5)`` broadcast against the shape of the commands of ``rates``.
    """
    states = np.asarray(states, dtype=float)
    theta, psi = states[..., 3], states[..., 4]
    dx, dy, dz = _position_increments(_NUMPY_OPS, theta, psi, rates)
    out = np.empty(np.broadcast_shapes(states.shape, np.shape(rates.dtheta) + (STATE_DIM,)))
    out[..., 0] = states[..., 0] + dx
    out[..., 1] = states[..., 1] + dy
    out[..., 2] = states[..., 2] + dz
    out[..., 3] = theta + rates.dtheta
    out[..., 4] = psi + rates.dpsi
    return out


def step(states: np.ndarray, controls: np.ndarray, tau: float | np.ndarray, g: float = GRAVITY) -> np.ndarray:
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
    return advance(states, slot_rates(controls, tau, g))


def step_casadi(state, control, tau, g=GRAVITY):
    """The same slot step for CasADi column vectors (5x1 state, 3x1 control)."""
    import casadi as ca

    ops = _casadi_ops()
    rates = _rates(ops, control[0], control[1], control[2], tau, g)
    dx, dy, dz = _position_increments(ops, state[3], state[4], rates)
    return ca.vertcat(state[0] + dx, state[1] + dy, state[2] + dz, state[3] + rates.dtheta, state[4] + rates.dpsi)


def rollout(state0: np.ndarray, controls: np.ndarray, tau: float, g: float = GRAVITY) -> np.ndarray:
    """States at l = 0..L from ``state0 (..., 5)`` under ``controls (..., L, 3)``.

    Returns an array ``(..., L + 1, 5)``; index 0 is ``state0``. theta and psi are
    sums of their per-slot increments, so every slot's start angles are known at once
    and the position increments of all slots come from one vectorised call; the
    running sums (``np.add.accumulate``, left to right) are those of applying
    :func:`step` slot after slot, bit for bit.
    """
    controls = np.asarray(controls, dtype=float)
    state = np.asarray(state0, dtype=float)
    n_slots = controls.shape[-2]
    batch = np.broadcast_shapes(state.shape[:-1], controls.shape[:-2])
    out = np.empty(batch + (n_slots + 1, STATE_DIM))
    out[..., 0, :] = state
    if n_slots == 0:
        return out
    rates = slot_rates(controls, tau, g)  # (..., L) each
    out[..., 1:, 3] = rates.dtheta
    out[..., 1:, 4] = rates.dpsi
    np.add.accumulate(out[..., 3:], axis=-2, out=out[..., 3:])
    dx, dy, dz = _position_increments(_NUMPY_OPS, out[..., :-1, 3], out[..., :-1, 4], rates)
    out[..., 1:, 0], out[..., 1:, 1], out[..., 1:, 2] = dx, dy, dz
    np.add.accumulate(out[..., :3], axis=-2, out=out[..., :3])
    return out


def level_off_rise(theta, speed, tau: float, casadi: bool = False):
    """Altitude change of the slot that levels off from flight-path angle ``theta``
    (mu = -theta / tau) at ``speed``: the z row of :func:`step`,
    v tau sinc(mu tau / 2) sin(theta + mu tau / 2) = v tau sinc(theta / 2) sin(theta / 2)
    (sinc is even). It has the sign of theta and is (1 - cos theta) / theta v tau.
    Numpy arrays, or CasADi expressions with ``casadi=True``."""
    ops = _casadi_ops() if casadi else _NUMPY_OPS
    half = theta / 2
    return speed * tau * ops.sinc(half) * ops.sin(half)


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
