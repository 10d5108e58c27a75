"""Propulsion energy of a fixed-wing UAV flying the kinematics (1), after Zeng and Zhang.

Zeng and Zhang ("Energy-efficient UAV communication with trajectory optimization", IEEE
Trans. Wireless Commun. 16(6), 2017) model a fixed wing's propulsion power as
``c1 v^3 + (c2 / v) n^2``: parasitic drag (``c1 = rho C_D0 S / 2``) and induced drag of
the lift that the load factor ``n`` asks for (``c2 = 2 W^2 / (pi e0 AR rho S)``, with the
weight ``W = m g``). Here in 3-D, with the command ``(v, mu, phi)`` held over a slot
(docs/model.md section 15):

- ``theta(t) = theta0 + mu t``; lift balances the normal acceleration and gravity's
  normal part, so ``n^2 = (cos(theta) + v mu / g)^2 + cos^2(theta) tan^2(phi)`` (level
  flight gives Zeng and Zhang's ``1 + a_n^2 / g^2``);
- the battery delivers ``P(t) = c1 v^3 + (c2 / v) n(t)^2 + m g v sin(theta(t))``, never
  below 0 (a diving UAV does not charge), so a slot costs ``int_0^tau max(0, P(t)) dt``;
- a change of speed from the previous command's ``v_prev`` costs
  ``max(0, m (v^2 - v_prev^2) / 2)`` at the slot's start.

Expanding ``n^2``, ``P(t) = A + B cos^2(theta) + C cos(theta) + D sin(theta)`` with
``A = c1 v^3 + c2 v mu^2 / g^2``, ``B = (c2 / v) sec^2(phi)``, ``C = 2 c2 mu / g`` and
``D = m g v``, whose integral from 0 to t has the closed form :func:`_antiderivative`
(sinc-weighted, exact and smooth at ``mu = 0``). The clipped integral is that closed
form over the sub-intervals where ``P >= 0``: the slot is cut into
:data:`CLIP_SUBINTERVALS` pieces, and a piece whose ends differ in sign has its root
found by bisection to machine precision. A dip of ``P`` below 0 and back inside one
piece (``|mu| tau / 16`` rad of theta) is not seen; docs/model.md bounds it.

Every function takes numpy arrays of any common broadcast shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from covert_nmpc.config.docfield import option
from covert_nmpc.errors import InputError
from covert_nmpc.model.params import GRAVITY

#: Pieces of a slot on which the sign of P(t) is looked at (see the module's docstring).
CLIP_SUBINTERVALS = 16
#: Bisection steps for a root of P in a piece: the piece's length over 2^60 is below
#: one rounding of the time.
BISECTION_STEPS = 60

#: Zeng and Zhang's constants (their section VI): c1 in kg/m, c2 in kg m^3 / s^4.
ZENG_ZHANG_C1 = 9.26e-4
ZENG_ZHANG_C2 = 2250.0
#: The mass of their airframe's kinetic-energy term, kg (docs/model.md section 15).
ZENG_ZHANG_MASS = 10.0


@dataclass(frozen=True)
class EnergyParams:
    """``[energy]``: the airframe's power constants (the energy is measured on every flight)
    and the objective weight of the energy term (:mod:`covert_nmpc.model.specs.energy_term`;
    weight 0, the default: the paper's objective).

    The defaults are Zeng and Zhang's fixed wing: its best level-flight speed
    ``(c2 / (3 c1))^(1/4)`` is 30 m/s, where it needs 100 W. ``c2`` holds the weight
    (``c2 = 2 (m g)^2 / (pi e0 AR rho S)``), so ``mass`` and ``c2`` must describe one
    airframe (docs/model.md section 15).
    """

    c1: float = option(ZENG_ZHANG_C1, "parasitic-drag constant c1 = rho C_D0 S / 2 of the power c1 v^3", "kg/m")
    c2: float = option(ZENG_ZHANG_C2, "induced-drag constant c2 = 2 (m g)^2 / (pi e0 AR rho S) of the power (c2/v) n^2", "kg m^3/s^4")
    mass: float = option(ZENG_ZHANG_MASS, "mass m of the climb power m g v sin(theta) and of the speed steps m (v^2 - v_prev^2) / 2", "kg")
    weight: float = option(0.0, "objective weight of the energy term: J loses weight x E_h per UAV (0: the paper's objective, no energy term)", "1/J")
    terminal_credit: float = option(
        0.5, "share of the mechanical energy m g z + m v^2 / 2 gained over the horizon that the energy term credits back (0: none)", ""
    )

    def __post_init__(self) -> None:
        for name in ("c1", "c2", "mass"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise InputError(name, f"must be a finite number > 0, got {value!r}")
        if isinstance(self.weight, bool) or not isinstance(self.weight, (int, float)) or not math.isfinite(self.weight) or self.weight < 0:
            raise InputError("weight", f"must be a finite number >= 0, got {self.weight!r}")
        credit = self.terminal_credit
        if isinstance(credit, bool) or not isinstance(credit, (int, float)) or not 0.0 <= credit <= 1.0:
            raise InputError("terminal_credit", f"must be a number in [0, 1], got {credit!r}")

    def to_dict(self) -> dict[str, float]:
        return {
            "c1": float(self.c1), "c2": float(self.c2), "mass": float(self.mass),
            "weight": float(self.weight), "terminal_credit": float(self.terminal_credit),
        }

    @property
    def in_objective(self) -> bool:
        """Whether the energy term is part of the planners' objective (weight > 0)."""
        return self.weight > 0

    @property
    def best_level_speed(self) -> float:
        """The speed of least level-flight power, ``(c2 / (3 c1))^(1/4)`` (m/s)."""
        return (self.c2 / (3.0 * self.c1)) ** 0.25


@dataclass(frozen=True)
class PowerCoefficients:
    """``P(t) = A + B cos^2(theta(t)) + C cos(theta(t)) + D sin(theta(t))`` of one command."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


def power_coefficients(v, mu, phi, params: EnergyParams, g: float = GRAVITY) -> PowerCoefficients:
    """The coefficients of the slot power of commands ``(v, mu, phi)`` (each broadcastable)."""
    v, mu, phi = (np.asarray(a, dtype=float) for a in (v, mu, phi))
    A = params.c1 * v**3 + params.c2 * v * mu**2 / g**2
    B = params.c2 / (v * np.cos(phi) ** 2)
    C = 2.0 * params.c2 * mu / g
    D = params.mass * g * v
    return PowerCoefficients(A, B, C, D)


def load_factor_squared(theta, v, mu, phi, g: float = GRAVITY) -> np.ndarray:
    """``n^2 = (cos(theta) + v mu / g)^2 + cos^2(theta) tan^2(phi)``."""
    theta = np.asarray(theta, dtype=float)
    return (np.cos(theta) + np.asarray(v) * np.asarray(mu) / g) ** 2 + np.cos(theta) ** 2 * np.tan(phi) ** 2


def power(t, theta0, v, mu, phi, params: EnergyParams, g: float = GRAVITY) -> np.ndarray:
    """``P(t)`` before the clip, at time ``t`` into a slot that starts at ``theta0`` (W)."""
    k = power_coefficients(v, mu, phi, params, g)
    return _power(k, np.asarray(theta0, dtype=float) + np.asarray(mu, dtype=float) * np.asarray(t, dtype=float))


def _power(k: PowerCoefficients, theta) -> np.ndarray:
    c = np.cos(theta)
    return k.A + k.B * c * c + k.C * c + k.D * np.sin(theta)


def _sinc(x):
    x = np.asarray(x, dtype=float)
    safe = np.where(x == 0.0, 1e-20, x)
    return np.sin(safe) / safe


def _antiderivative(k: PowerCoefficients, theta0, mu, t) -> np.ndarray:
    """``int_0^t P(s) ds`` (unclipped), in closed form:

    ``A t + B (t/2)(1 + cos(2 theta0 + mu t) sinc(mu t))
    + (C cos(theta0 + mu t / 2) + D sin(theta0 + mu t / 2)) t sinc(mu t / 2)``.
    """
    half = theta0 + mu * t / 2
    cos2 = 0.5 * t * (1.0 + np.cos(2.0 * theta0 + mu * t) * _sinc(mu * t))
    return k.A * t + k.B * cos2 + (k.C * np.cos(half) + k.D * np.sin(half)) * t * _sinc(mu * t / 2)


def slot_energy_unclipped(theta0, v, mu, phi, tau: float, params: EnergyParams, g: float = GRAVITY) -> np.ndarray:
    """``int_0^tau P(t) dt`` without the clip (J): the smooth form a planner may use
    where ``P >= 0`` over the slot (equal to :func:`slot_energy` there)."""
    theta0, mu = np.asarray(theta0, dtype=float), np.asarray(mu, dtype=float)
    return _antiderivative(power_coefficients(v, mu, phi, params, g), theta0, mu, np.asarray(tau, dtype=float))


def slot_energy(theta0, v, mu, phi, tau: float, params: EnergyParams, g: float = GRAVITY) -> np.ndarray:
    """``int_0^tau max(0, P(t)) dt`` of a slot flown from ``theta0`` with ``(v, mu, phi)`` (J)."""
    theta0, v, mu, phi = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (theta0, v, mu, phi)))
    k = power_coefficients(v, mu, phi, params, g)
    kk = PowerCoefficients(*(a[..., None] for a in (k.A, k.B, k.C, k.D)))
    th0, m = theta0[..., None], mu[..., None]
    edges = np.linspace(0.0, tau, CLIP_SUBINTERVALS + 1)
    a, b = edges[:-1], edges[1:]
    pa, pb = _power(kk, th0 + m * a), _power(kk, th0 + m * b)
    # the positive part [lo, hi] of each piece, a root found where the ends differ in sign
    crossing = (pa >= 0) != (pb >= 0)
    root = _bisect(kk, th0, m, np.broadcast_to(a, pa.shape), np.broadcast_to(b, pa.shape), pa >= 0, crossing)
    lo = np.where(crossing & (pa < 0), root, a)
    hi = np.where(crossing & (pa >= 0), root, b)
    positive = (pa >= 0) | (pb >= 0)
    pieces = np.where(positive, _antiderivative(kk, th0, m, hi) - _antiderivative(kk, th0, m, lo), 0.0)
    return np.maximum(pieces, 0.0).sum(axis=-1)


def _bisect(k: PowerCoefficients, theta0, mu, a, b, a_positive, active) -> np.ndarray:
    lo, hi = a.copy(), b.copy()
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        same_as_a = (_power(k, theta0 + mu * mid) >= 0) == a_positive
        lo = np.where(active & same_as_a, mid, lo)
        hi = np.where(active & ~same_as_a, mid, hi)
    return 0.5 * (lo + hi)


def speed_step_energy(v, v_prev, mass: float) -> np.ndarray:
    """``max(0, m (v^2 - v_prev^2) / 2)`` (J); ``v_prev`` NaN (no previous command): 0."""
    v, v_prev = np.asarray(v, dtype=float), np.asarray(v_prev, dtype=float)
    step = 0.5 * mass * (v**2 - np.nan_to_num(v_prev, nan=0.0) ** 2)
    return np.where(np.isnan(v_prev), 0.0, np.maximum(step, 0.0))


def flight_energy(theta0, commands, flown, tau: float, params: EnergyParams, g: float = GRAVITY) -> np.ndarray:
    """Each UAV's energy over a flight (J): ``theta0 (K, N)`` at each slot's start,
    ``commands (K, N, 3)`` and ``flown (K, N)`` (the UAV flew the slot). The speed step of
    a slot is from the UAV's previous flown command; its first flown slot has none."""
    theta0, commands, flown = np.asarray(theta0, float), np.asarray(commands, float), np.asarray(flown, bool)
    K, N = flown.shape
    safe = np.where(flown[..., None], commands, np.array([1.0, 0.0, 0.0]))  # finite stand-ins where not flown
    slot = np.where(flown, slot_energy(np.where(flown, theta0, 0.0), safe[..., 0], safe[..., 1], safe[..., 2], tau, params, g), 0.0)
    v_prev = np.full((K, N), np.nan)
    last = np.full(N, np.nan)
    for k in range(K):
        v_prev[k] = last
        last = np.where(flown[k], commands[k, :, 0], last)
    steps = np.where(flown, speed_step_energy(safe[..., 0], v_prev, params.mass), 0.0)
    return (slot + steps).sum(axis=0)


def mechanical_gain(dz, v, v_prev, mass: float, g: float = GRAVITY):
    """The mechanical energy a UAV gains over a slot, ``m g (z1 - z0) + m (v^2 - v_prev^2) / 2``
    (J), from the climb ``dz`` and the speeds (numpy arrays or CasADi symbols; ``v_prev``
    known: the caller puts ``v`` where it is not)."""
    return mass * g * dz + 0.5 * mass * (v * v - v_prev * v_prev)


# -- the NLP's surrogate of the clipped slot energy (CasADi) ---------------------------------

#: Midpoints of a slot at which the NLP samples the part of P(t) below 0 (the clip).
NLP_CLIP_NODES = 8
#: Width of the band of :func:`smooth_plus` for the power (W) and for the speed steps (J).
NLP_POWER_BAND_W = 10.0
NLP_STEP_BAND_J = 10.0


def smooth_plus(x, band: float):
    """A C1 surrogate of ``max(0, x)`` (CasADi): 0 for x <= 0, x for x >= ``band``, and
    ``2 x^2 / band - x^3 / band^2`` between (exact outside the band)."""
    import casadi as ca

    return ca.if_else(x <= 0, 0, ca.if_else(x >= band, x, (2.0 * x * x - x * x * x / band) / band))


def _sinc_casadi(x):
    import casadi as ca

    return ca.if_else(ca.fabs(x) < 1e-4, 1.0 - x * x / 6.0, ca.sin(x) / ca.if_else(ca.fabs(x) < 1e-4, 1.0, x))


def slot_energy_casadi(theta0, v, mu, phi, tau, c1, c2, mass, g):
    """The NLP's slot energy (CasADi): the closed form of :func:`slot_energy_unclipped`
    plus the clip's share ``int max(0, -P(t)) dt`` by the midpoint rule on
    :data:`NLP_CLIP_NODES` points with :func:`smooth_plus` (band :data:`NLP_POWER_BAND_W`).
    Where ``P >= 0`` at those points the correction is exactly 0: the closed form, which
    equals the clipped energy when ``P >= 0`` over the whole slot."""
    import casadi as ca

    cphi = ca.cos(phi)
    A = c1 * v**3 + c2 * v * mu * mu / (g * g)
    B = c2 / (v * cphi * cphi)
    C = 2.0 * c2 * mu / g
    D = mass * g * v
    half = theta0 + mu * tau / 2
    cos2 = 0.5 * tau * (1.0 + ca.cos(2.0 * theta0 + mu * tau) * _sinc_casadi(mu * tau))
    unclipped = A * tau + B * cos2 + (C * ca.cos(half) + D * ca.sin(half)) * tau * _sinc_casadi(mu * tau / 2)
    below = 0
    for k in range(NLP_CLIP_NODES):
        theta = theta0 + mu * tau * (k + 0.5) / NLP_CLIP_NODES
        c = ca.cos(theta)
        below = below + smooth_plus(-(A + B * c * c + C * c + D * ca.sin(theta)), NLP_POWER_BAND_W)
    return unclipped + below * tau / NLP_CLIP_NODES
