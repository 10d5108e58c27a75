"""The planning horizon, a planner setting: ``[planner.<backend>] horizon``.

Every built-in backend's options derive from :class:`PlannerOptions`, whose one key
``horizon`` is the number of slots the backend plans over. Unset, it is the
scenario's ``[model] L``, so that a file without the key flies as before. The horizon
reaches a backend through its planning instance: the simulator builds each UAV's
instance with ``params.L`` = the flown backend's horizon (:func:`planning_params`), and
a backend plans over ``instance.L`` as always. The scenario's ``[model] L`` stays what
the truth is judged on (the windows of the average distance (12), docs/log_format.md).

A comparison names a backend at a horizon as a :class:`Lane`, written ``nmpc@L=10``
(docs/comparisons.md).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from covert_nmpc.config.docfield import option
from covert_nmpc.errors import InputError, enum_value
from covert_nmpc.model.formulation import FirstStepMode, Formulation, TerminalSet
from covert_nmpc.model.params import MAX_GRID_LEVELS, ModelParams

#: Largest planning horizon accepted (slots), the bound of ``[model] L``.
MAX_HORIZON = MAX_GRID_LEVELS
#: Between a backend's name and its horizon in a lane's label: ``nmpc@L=10``.
LANE_SEPARATOR = "@L="


def check_horizon(value: object, field: str = "horizon") -> int:
    """``value`` as a horizon (an integer in 1..:data:`MAX_HORIZON`), else an
    :class:`InputError` naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_HORIZON:
        raise InputError(field, f"must be an integer in 1..{MAX_HORIZON} (slots), got {value!r}")
    return int(value)


@dataclass(frozen=True)
class PlannerOptions:
    """What every backend's options have: the planning horizon, and the formulation and
    terminal set of its plans where they differ from the scenario's ``[planner]`` ones
    (the base of every built-in backend's options dataclass; a subclass that defines
    ``__post_init__`` calls this one's)."""

    horizon: int | None = option(None, "slots per planning horizon (unset: the scenario's [model] L)", "slots", default_text="[model] L")
    formulation: Formulation | None = option(
        None, "this backend's formulation, paper or consistent (unset: [planner] formulation; docs/model.md section 14)", default_text="[planner] formulation"
    )
    terminal: TerminalSet | None = option(
        None, "this backend's terminal set, none or level-off (unset: [planner] terminal; docs/model.md section 14)", default_text="[planner] terminal"
    )
    first_step_safe: FirstStepMode | None = option(
        None,
        "this backend's first-step safety: off, grid (against the others' grid commands) or reachable (against their one-slot "
        "reachable sets; unset: [planner] first_step_safe, true = grid; docs/model.md section 10)",
        default_text="[planner] first_step_safe",
    )

    def __post_init__(self) -> None:
        if self.horizon is not None:
            check_horizon(self.horizon)
        if self.formulation is not None:
            object.__setattr__(self, "formulation", enum_value(self.formulation, Formulation, "formulation"))
        if self.terminal is not None:
            object.__setattr__(self, "terminal", enum_value(self.terminal, TerminalSet, "terminal"))
        if self.first_step_safe is not None:
            object.__setattr__(self, "first_step_safe", FirstStepMode.of(self.first_step_safe))


def horizon_of(options: object, params: ModelParams) -> int:
    """The horizon a backend with ``options`` plans over in a scenario of ``params``:
    its ``horizon`` option, else ``params.L`` (also for the options of a third-party
    backend without the key)."""
    horizon = getattr(options, "horizon", None)
    return params.L if horizon is None else int(horizon)


def first_step_of(options: object, planner_wide: bool | FirstStepMode) -> FirstStepMode:
    """The first-step safety of a backend with ``options``: its ``first_step_safe``
    option, else the ``[planner] first_step_safe`` value ``planner_wide`` (true: grid)."""
    own = getattr(options, "first_step_safe", None)
    return FirstStepMode.of(planner_wide) if own is None else FirstStepMode.of(own)


def planning_params(params: ModelParams, options: object) -> ModelParams:
    """The model parameters of the planning instances of a backend with ``options``:
    ``params`` with L = its horizon (:func:`horizon_of`). The window W of the average
    distance (12) stays the scenario's (``[model] avg_window``, else its L), whatever the
    horizon, so that a longer horizon never weakens the requirement the truth judges."""
    horizon = horizon_of(options, params)
    return params if horizon == params.L else replace(params, L=horizon, avg_window=params.W)


@dataclass(frozen=True)
class Lane:
    """A backend at a horizon, as a comparison flies it: ``horizon`` None is the
    backend's own (its table's, else the scenario's ``[model] L``)."""

    backend: str
    horizon: int | None = None

    @property
    def label(self) -> str:
        """``nmpc@L=10``, or the backend's name alone for its own horizon."""
        return self.backend if self.horizon is None else f"{self.backend}{LANE_SEPARATOR}{self.horizon}"

    @classmethod
    def parse(cls, text: str, field: str) -> "Lane":
        """``nmpc`` or ``nmpc@L=10``; a bad horizon is an :class:`InputError` naming ``field``."""
        backend, sep, rest = text.partition(LANE_SEPARATOR)
        if not sep:
            if "@" in text:
                raise InputError(field, f"{text!r}: a backend at a horizon is written backend{LANE_SEPARATOR}N, for example nmpc{LANE_SEPARATOR}10")
            return cls(text)
        try:
            value = int(rest)
        except ValueError:
            raise InputError(field, f"{text!r}: the horizon after {LANE_SEPARATOR!r} must be an integer in 1..{MAX_HORIZON} (slots)") from None
        return cls(backend, check_horizon(value, field))


def parse_horizons(text: str, field: str = "--horizon") -> tuple[int, ...]:
    """A comma-separated list of horizons (``3,6,10``), each checked."""
    items = [v.strip() for v in text.split(",") if v.strip()]
    if not items:
        raise InputError(field, f"needs at least one horizon, got {text!r}")
    out = []
    for item in items:
        try:
            value = int(item)
        except ValueError:
            raise InputError(field, f"must be integers in 1..{MAX_HORIZON} (slots), got {item!r}") from None
        out.append(check_horizon(value, field))
    if len(set(out)) != len(out):
        raise InputError(field, f"names a horizon twice: {text}")
    return tuple(out)


def with_horizon(options: object, horizon: int | None, field: str = "horizon") -> object:
    """``options`` with their ``horizon`` set (None: unchanged); a backend whose options
    have no ``horizon`` key cannot be given one."""
    if horizon is None:
        return options
    if not isinstance(options, PlannerOptions):
        raise InputError(field, f"{type(options).__name__} has no horizon option: this backend plans over [model] L only")
    return replace(options, horizon=check_horizon(horizon, field))
