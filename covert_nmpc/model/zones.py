"""No-fly zones as data: the vertical cylinders of ``[[no_fly]]`` tables and of an
instance's ``no_fly`` list. The constraint they make is
:mod:`covert_nmpc.model.specs.no_fly`; this module holds only the configuration, so the
instance format can carry zones without depending on the constraint specs."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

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


#: Most corners of one operating area (a sanity bound: the NLP holds every edge).
MAX_AREA_POINTS = 64


@dataclass(frozen=True)
class KeepInArea:
    """``[[keep_in]]`` / instance ``keep_in[k]``: an operating area, a simple polygon
    (convex or not) given by its corners ``points = [[x, y], ...]`` in either order.
    A UAV must be inside at least one area (the union); the altitude band stays
    ``[model]``'s. The constraint is :mod:`covert_nmpc.model.specs.keep_in`."""

    points: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        from covert_nmpc.model.polygon import self_intersection, signed_area

        raw = self.points
        if not isinstance(raw, (list, tuple)) or not all(isinstance(p, (list, tuple)) and len(p) == 2 for p in raw):
            raise InputError("points", f"must be a list of [x, y] corners, got {raw!r}")
        try:
            points = tuple((float(p[0]), float(p[1])) for p in raw)
        except (TypeError, ValueError):
            raise InputError("points", f"corners must be numbers [x, y] in metres, got {list(raw)!r}") from None
        object.__setattr__(self, "points", points)
        if not 3 <= len(points) <= MAX_AREA_POINTS:
            raise InputError("points", f"need 3..{MAX_AREA_POINTS} corners [x, y], got {len(points)}")
        for k, (x, y) in enumerate(points):
            if not (math.isfinite(x) and math.isfinite(y) and max(abs(x), abs(y)) <= MAX_ZONE_DISTANCE):
                raise InputError(f"points[{k}]", f"must be finite coordinates within {MAX_ZONE_DISTANCE:g} m, got [{x!r}, {y!r}]")
        array = self.vertices
        if len({p for p in points}) != len(points):
            raise InputError("points", "the corners must be distinct (the polygon closes itself: do not repeat the first corner)")
        crossing = self_intersection(array)
        if crossing is not None:
            k, m = crossing
            raise InputError("points", f"not a simple polygon: edge {k} (corners {k}-{(k + 1) % len(points)}) meets edge {m} (corners {m}-{(m + 1) % len(points)})")
        if abs(signed_area(array)) <= 1e-9 * max(1.0, float(np.max(np.abs(array))) ** 2):
            raise InputError("points", f"the polygon has no area (collinear corners): {list(points)}")

    @property
    def vertices(self) -> np.ndarray:
        """The corners ``(V, 2)`` as given."""
        return np.array(self.points, dtype=float)

    def to_dict(self) -> dict[str, Any]:
        return {"points": [list(p) for p in self.points]}

    def describe(self) -> str:
        return f"{len(self.points)} corners from ({self.points[0][0]:g}, {self.points[0][1]:g}) m"


def areas_from_list(items: Any, path: str = "keep_in") -> tuple[KeepInArea, ...]:
    """Operating areas from a list of tables / JSON objects (``points``)."""
    from covert_nmpc.config.tables import load_table

    if not isinstance(items, (list, tuple)):
        raise InputError(path, f"must be a list of areas, got {type(items).__name__}")
    return tuple(a if isinstance(a, KeepInArea) else load_table(KeepInArea, a, f"{path}[{k}]") for k, a in enumerate(items))
