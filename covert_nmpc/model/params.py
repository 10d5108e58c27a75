"""Model parameters of the paper, Table I and section IV-B.

The parameters are kept in the units of the configuration files (dB, dBm, metres,
seconds, radians); the properties give the linear SI quantities used in every
computation (docs/model.md section 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from covert_nmpc.config.docfield import option
from covert_nmpc.errors import InputError, unknown_key

GRAVITY = 9.81
#: Upper limit of L and of the grid sizes n_v, n_mu, n_phi (a sanity bound on input).
MAX_GRID_LEVELS = 100
#: Largest magnitude of a power level in dB or dBm (a sanity bound on input).
MAX_DB = 300.0
#: Largest notice range accepted (m): a sanity bound on input.
MAX_NOTICE_RANGE = 1e7


def db_to_linear(db: float) -> float:
    """Power ratio in dB to a linear ratio."""
    return 10.0 ** (db / 10.0)


def dbm_to_watt(dbm: float) -> float:
    """Power in dBm to watts."""
    return 10.0 ** ((dbm - 30.0) / 10.0)


def linear_to_db(x: float) -> float:
    """Linear power ratio to dB (-inf for 0)."""
    return 10.0 * math.log10(x) if x > 0 else -math.inf


@dataclass(frozen=True)
class ModelParams:
    """Everything that defines one planning problem apart from the states.

    Field names follow the planning-instance format (docs/instances.md) and the paper's
    symbols. ``theta_max`` is ``None`` when the flight-path angle is free (the paper).
    """

    P_dbm: float = option(20.0, "node transmit power P", "dBm")
    noise_dbm: float = option(-80.0, "noise power sigma0^2 at a UAV", "dBm")
    P0_db: float = option(-20.0, "channel gain P0 at 1 m, (4); the paper's -50 dB does not close (docs/configuration.md)", "dB")
    a: float = option(3.0, "path-loss exponent a")
    C_db: float = option(5.0, "combined-SNR threshold C of (7)", "dB")
    kappa: float = option(100.0, "angle weight kappa of the disguise metric (10)")
    S0: float = option(100.0, "UAV-UAV safety distance S_0 of (8)", "m")
    V_max: float = option(30.0, "speed limit V_max", "m/s")
    U_max: float = option(1.0, "flight-path-angle rate limit U_max", "rad/s")
    Phi_max: float = option(0.5, "bank-angle limit Phi_max (< pi/2)", "rad")
    Z_min: float = option(60.0, "lowest altitude Z_min of the band (2)", "m")
    Z_max: float = option(240.0, "highest altitude Z_max of the band (2)", "m")
    tau: float = option(1.0, "slot length tau", "s")
    L: int = option(3, "slots per planning horizon L (>= 1)", "slots")
    n_v: int = option(1, "speed levels n_v of the control grid (14)")
    n_mu: int = option(1, "flight-path-rate levels n_mu of the control grid (14)")
    n_phi: int = option(1, "bank-angle levels n_phi of the control grid (14)")
    theta_max: float | None = option(None, "optional bound |theta| <= theta_max on the flight-path angle (unset: free, as in the paper)", "rad")
    avg_window: int | None = option(
        None, "window W of the average-distance requirement (12)/(20), in slots (unset: L, the paper's (12)); [planner] avg_constraint says how plans keep it", "slots"
    )
    fading: float = option(1.0, "fading factor lambda of the objective, in (0, 1] (section III-A)")
    g: float = option(GRAVITY, "gravitational acceleration g", "m/s^2")
    notice_range: float | None = option(
        None, "slant range within which the people at a node notice a UAV: the metrics count the disguise within and beyond it apart (unset: everywhere, as in the paper)", "m"
    )

    def __post_init__(self) -> None:
        prefix = "params"
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("theta_max", "avg_window", "notice_range") and value is None:
                continue
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise InputError(f"{prefix}.{f.name}", f"must be a number, got {value!r}")
            if isinstance(value, (np.integer, np.floating)):
                value = value.item()
                object.__setattr__(self, f.name, value)
            if not math.isfinite(value):
                raise InputError(f"{prefix}.{f.name}", f"must be finite, got {value!r}")
        for name in ("L", "n_v", "n_mu", "n_phi"):
            value = getattr(self, name)
            if int(value) != value or not 1 <= value <= MAX_GRID_LEVELS:
                raise InputError(f"{prefix}.{name}", f"must be an integer in 1..{MAX_GRID_LEVELS}, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.avg_window is not None:
            if int(self.avg_window) != self.avg_window or not 1 <= self.avg_window <= MAX_GRID_LEVELS:
                raise InputError(f"{prefix}.avg_window", f"must be an integer in 1..{MAX_GRID_LEVELS} slots (or unset: L), got {self.avg_window!r}")
            object.__setattr__(self, "avg_window", int(self.avg_window))
        for name in ("a", "kappa", "V_max", "tau", "g"):
            if getattr(self, name) <= 0:
                raise InputError(f"{prefix}.{name}", f"must be > 0, got {getattr(self, name)!r}")
        for name in ("S0", "U_max", "Phi_max"):
            if getattr(self, name) < 0:
                raise InputError(f"{prefix}.{name}", f"must be >= 0, got {getattr(self, name)!r}")
        for name in ("P_dbm", "noise_dbm", "P0_db", "C_db"):
            if abs(getattr(self, name)) > MAX_DB:
                raise InputError(f"{prefix}.{name}", f"must be within +-{MAX_DB:g} dB, got {getattr(self, name)!r}")
        if self.Phi_max >= math.pi / 2:
            raise InputError(f"{prefix}.Phi_max", f"must be < pi/2 rad, got {self.Phi_max!r}")
        if self.Z_min < 0:
            raise InputError(f"{prefix}.Z_min", f"must be >= 0 m, got {self.Z_min!r}")
        if self.Z_min >= self.Z_max:
            raise InputError(
                f"{prefix}.Z_min", f"must be < Z_max = {self.Z_max!r}, got {self.Z_min!r}"
            )
        if not 0 < self.fading <= 1:
            raise InputError(f"{prefix}.fading", f"must be in (0, 1], got {self.fading!r}")
        if self.notice_range is not None and not 0 < self.notice_range <= MAX_NOTICE_RANGE:
            raise InputError(f"{prefix}.notice_range", f"must be in (0, {MAX_NOTICE_RANGE:g}] m or unset, got {self.notice_range!r}")
        if self.theta_max is not None and not 0 < self.theta_max <= math.pi / 2:
            raise InputError(
                f"{prefix}.theta_max", f"must be in (0, pi/2] rad or null, got {self.theta_max!r}"
            )

    @property
    def W(self) -> int:
        """Window W of the average-distance requirement, in slots (``avg_window``, else L)."""
        return self.L if self.avg_window is None else self.avg_window

    # -- linear SI quantities -------------------------------------------------
    @property
    def P_watt(self) -> float:
        """Transmit power P in watts."""
        return dbm_to_watt(self.P_dbm)

    @property
    def noise_watt(self) -> float:
        """Noise power sigma0^2 in watts."""
        return dbm_to_watt(self.noise_dbm)

    @property
    def P0(self) -> float:
        """Channel gain at 1 m, linear."""
        return db_to_linear(self.P0_db)

    @property
    def link_gain(self) -> float:
        """P * P0 / sigma0^2, so that SNR(d) = link_gain / d^a (eqs. (4)-(5))."""
        return self.P_watt * self.P0 / self.noise_watt

    @property
    def C(self) -> float:
        """Combined-SNR threshold C, linear."""
        return db_to_linear(self.C_db)

    @property
    def horizon_weights(self) -> tuple[float, ...]:
        """lambda^l for l = 1..L (fading of the objective)."""
        return tuple(self.fading**l for l in range(1, self.L + 1))

    def to_dict(self) -> dict[str, float | int | None]:
        """The fields as a JSON-ready dict (the instance's ``params``)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict, prefix: str = "params", *, complete: bool = False) -> "ModelParams":
        """Build from a mapping, rejecting unknown keys with their name.

        A scenario's ``[model]`` (``complete=False``) takes the defaults of the keys it
        leaves out. An instance's ``params`` (``complete=True``) must give every key
        but those of :data:`INSTANCE_OPTIONAL`; ``theta_max`` must be there too, as a
        number or null (docs/instances.md, "Required fields").
        """
        if not isinstance(data, dict):
            raise InputError(prefix, f"must be a table/object, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise unknown_key(f"{prefix}.{key}", key, known)
        if complete:
            for f in fields(cls):
                if f.name not in data and f.name not in INSTANCE_OPTIONAL:
                    null = " (null when unset)" if f.default is None else ""
                    raise InputError(f"{prefix}.{f.name}", f"missing: an instance gives every parameter{null}")
        try:
            return cls(**data)
        except InputError as err:
            raise InputError(err.field.replace("params", prefix, 1), err.message) from None


#: Keys of an instance's ``params`` that may be left out (then the default): the
#: project's additions to the instance format, which files of other tools lack.
INSTANCE_OPTIONAL = frozenset({"g", "avg_window", "notice_range"})
