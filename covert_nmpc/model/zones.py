"""No-fly zones as data: the vertical cylinders of ``[[no_fly]]`` tables and of an
instance's ``no_fly`` list. The constraint they make is
:mod:`covert_nmpc.model.specs.no_fly`; this module holds only the configuration, so the
instance format can carry zones without depending on the constraint specs."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from covert_nmpc.errors import InputError

#: Largest centre coordinate, radius or ceiling accepted (m): a sanity bound on input.
MAX_ZONE_DISTANCE = 1e7


@dataclass(frozen=True)
class NoFlyZone:
    """``[[no_fly]]`` / instance ``no_fly[k]``: a vertical cylinder no UAV may enter."""

    center: tuple[float, float]
    radius: float
    ceiling: float | None = None

    def __post_init__(self) -> None:
        center = tuple(float(v) for v in self.center)
        object.__setattr__(self, "center", center)
        if len(center) != 2 or not all(math.isfinite(v) and abs(v) <= MAX_ZONE_DISTANCE for v in center):
            raise InputError("center", f"must be [x, y] in metres within {MAX_ZONE_DISTANCE:g} m, got {list(self.center)}")
        if not (math.isfinite(self.radius) and 0 < self.radius <= MAX_ZONE_DISTANCE):
            raise InputError("radius", f"must be in (0, {MAX_ZONE_DISTANCE:g}] m, got {self.radius!r}")
        if self.ceiling is not None and not (math.isfinite(self.ceiling) and abs(self.ceiling) <= MAX_ZONE_DISTANCE):
            raise InputError("ceiling", f"must be a finite altitude in metres, got {self.ceiling!r}")

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"center": list(self.center), "radius": self.radius}
        if self.ceiling is not None:
            out["ceiling"] = self.ceiling
        return out

    def describe(self) -> str:
        ceiling = "" if self.ceiling is None else f", ceiling {self.ceiling:g} m"
        return f"centre ({self.center[0]:g}, {self.center[1]:g}) m, radius {self.radius:g} m{ceiling}"


def zones_from_list(items: Any, path: str = "no_fly") -> tuple[NoFlyZone, ...]:
    """Zones from a list of tables / JSON objects (``center``, ``radius``, optional ``ceiling``)."""
    from covert_nmpc.config.tables import load_table

    if not isinstance(items, (list, tuple)):
        raise InputError(path, f"must be a list of zones, got {type(items).__name__}")
    return tuple(z if isinstance(z, NoFlyZone) else load_table(NoFlyZone, z, f"{path}[{k}]") for k, z in enumerate(items))
