"""Roads as curves in the ground plane, and nodes moving along them.

A road is sampled densely into a polyline and parametrised by arc length. Nodes move
along their road at a constant speed from a start offset; on a closed road they go
round and round, on an open road they stop at its end (**[choice]**). Node altitude is
0 (section II).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from covert_nmpc.errors import InputError

#: Largest road coordinate or size (m); roads are sampled every SAMPLE_SPACING metres.
MAX_ROAD_SIZE = 1e5
#: Spacing of the dense polyline that represents every road (m).
SAMPLE_SPACING = 0.5


class RoadKind(enum.Enum):
    SINE = "sine"  #: open curvy road: a sine wave along a straight axis
    ELLIPSE = "ellipse"  #: closed loop
    POLYLINE = "polyline"  #: explicit vertices, open or closed


@dataclass(frozen=True)
class RoadConfig:
    """One road of a scenario (``[[roads]]``). Which fields apply depends on ``kind``.

    sine: ``origin``, ``heading`` (rad), ``length`` (m, along the axis), ``amplitude``
    (m), ``wavelength`` (m). ellipse: ``origin`` (centre), ``semi_axes`` (m),
    ``heading`` (rotation, rad). polyline: ``points`` and ``closed``.
    """

    name: str
    kind: RoadKind
    origin: tuple[float, float] = (0.0, 0.0)
    heading: float = 0.0
    length: float = 1000.0
    amplitude: float = 0.0
    wavelength: float = 400.0
    semi_axes: tuple[float, float] = (150.0, 100.0)
    points: tuple[tuple[float, float], ...] = ()
    closed: bool = False

    def __post_init__(self) -> None:
        sizes = {
            "length": [self.length],
            "amplitude": [self.amplitude],
            "wavelength": [self.wavelength],
            "semi_axes": list(self.semi_axes),
            "origin": list(self.origin),
            "points": [c for pt in self.points for c in pt],
        }
        for name, values in sizes.items():
            if values and max(abs(v) for v in values) > MAX_ROAD_SIZE:
                raise InputError(name, f"sizes and coordinates beyond {MAX_ROAD_SIZE:g} m are not supported, got {values}")
        if self.kind is RoadKind.SINE:
            if self.length <= 0:
                raise InputError("length", f"must be > 0 m, got {self.length}")
            if self.wavelength <= 0:
                raise InputError("wavelength", f"must be > 0 m, got {self.wavelength}")
        elif self.kind is RoadKind.ELLIPSE:
            if min(self.semi_axes) <= 0:
                raise InputError("semi_axes", f"must be > 0 m, got {list(self.semi_axes)}")
        elif len(self.points) < 2:
            raise InputError("points", f"a polyline needs >= 2 points, got {len(self.points)}")


class Road:
    """A road sampled as a dense polyline with arc-length lookup."""

    def __init__(self, config: RoadConfig) -> None:
        self.config = config
        vertices, closed = _vertices(config)
        if closed:
            vertices = np.vstack([vertices, vertices[:1]])
        seg = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-12])
        vertices = vertices[keep]
        self.closed = closed
        self.vertices = vertices
        self.arclength = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(vertices, axis=0), axis=1))])
        if self.arclength[-1] <= 0:
            raise InputError(f"roads.{config.name}", "has zero length")

    @property
    def length(self) -> float:
        return float(self.arclength[-1])

    def position(self, s: np.ndarray) -> np.ndarray:
        """Ground positions ``(..., 3)`` at arc lengths ``s`` (wrapped or clamped)."""
        s = np.asarray(s, dtype=float)
        s = np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)
        x = np.interp(s, self.arclength, self.vertices[:, 0])
        y = np.interp(s, self.arclength, self.vertices[:, 1])
        return np.stack([x, y, np.zeros_like(x)], axis=-1)


def _vertices(config: RoadConfig) -> tuple[np.ndarray, bool]:
    c, s = math.cos(config.heading), math.sin(config.heading)
    rot = np.array([[c, -s], [s, c]])
    if config.kind is RoadKind.SINE:
        # dense in the along-track coordinate; the curve's own spacing is close to it
        n = max(int(config.length / SAMPLE_SPACING), 2) + 1
        u = np.linspace(0.0, config.length, n)
        w = config.amplitude * np.sin(2 * math.pi * u / config.wavelength)
        return np.asarray(config.origin) + np.stack([u, w], axis=1) @ rot.T, False
    if config.kind is RoadKind.ELLIPSE:
        a, b = config.semi_axes
        perimeter = math.pi * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))
        n = max(int(perimeter / SAMPLE_SPACING), 16)
        t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        return np.asarray(config.origin) + np.stack([a * np.cos(t), b * np.sin(t)], axis=1) @ rot.T, True
    pts = np.asarray(config.points, dtype=float)
    return pts, config.closed
