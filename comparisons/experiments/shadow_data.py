"""The arrays of a shadow run (:class:`ShadowData`), saved as ``shadow.npz``.

Written by the shadow experiment (:mod:`comparisons.experiments.shadow`) and read by its
report (:mod:`comparisons.reporting.shadow_report`) and by ``covert-nmpc report DIR``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Sequence

import numpy as np

from covert_nmpc.io_utils import load_npz, save_npz
from covert_nmpc.model import Constraint

SHADOW_FORMAT = "covert-shadow/1"
#: Constraints in the order of the last axis of ``ShadowData.worst``.
CONSTRAINTS = tuple(Constraint)


@dataclass
class ShadowData:
    """Arrays of a shadow run: K slots, N UAVs, B lanes (lane 0 is the flying backend).

    ``worst[k, i, b, c]`` is the smallest margin of constraint ``CONSTRAINTS[c]`` of lane
    b's plan on UAV i's instance at slot k (m, dB, rad; +inf when the constraint has no
    entries, NaN for an unbounded flight path).
    """

    meta: dict
    objective: np.ndarray  #: (K, N, B) exact J of the plan
    feasible: np.ndarray  #: (K, N, B) passes the shared checker
    status: np.ndarray  #: (K, N, B) PlanStatus codes
    fallback: np.ndarray  #: (K, N, B) the plan is the fallback rule's
    total_violation: np.ndarray  #: (K, N, B) weighted violation (0 if feasible)
    worst: np.ndarray  #: (K, N, B, C) worst margins
    solve_time: np.ndarray  #: (K, N, B) wall-clock seconds of the plan() call
    first_command: np.ndarray  #: (K, N, B, 3) UAV i's first command [v, mu, phi]
    command_distance: np.ndarray  #: (K, N, B) max |difference| to the flying command, in fractions of the bounds
    agrees: np.ndarray  #: (K, N, B) command_distance <= COMMAND_AGREEMENT_TOL (covert_nmpc.model.agreement)

    @classmethod
    def empty(cls, meta: dict, slots: int, n: int, lanes: int) -> "ShadowData":
        shape = (slots, n, lanes)
        return cls(
            meta=meta,
            objective=np.full(shape, np.nan),
            feasible=np.zeros(shape, bool),
            status=np.full(shape, -1, np.int8),
            fallback=np.zeros(shape, bool),
            total_violation=np.full(shape, np.nan),
            worst=np.full(shape + (len(CONSTRAINTS),), np.nan),
            solve_time=np.full(shape, np.nan),
            first_command=np.full(shape + (3,), np.nan),
            command_distance=np.full(shape, np.nan),
            agrees=np.zeros(shape, bool),
        )

    @property
    def lanes(self) -> list[str]:
        """Labels of the lanes: ``<backend> (flying)`` first, then the shadows."""
        return list(self.meta["lanes"])

    @property
    def slots_done(self) -> int:
        return int(self.meta["slots_done"])

    def truncated(self, slots: int) -> "ShadowData":
        arrays = {f.name: getattr(self, f.name)[:slots] for f in fields(self) if f.name != "meta"}
        return ShadowData(meta=dict(self.meta, slots_done=slots), **arrays)

    def save(self, path: Path) -> None:
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "meta"}
        save_npz(Path(path), SHADOW_FORMAT, self.meta, arrays)

    @classmethod
    def load(cls, path: Path) -> "ShadowData":
        meta, arrays = load_npz(Path(path), SHADOW_FORMAT, [f.name for f in fields(cls) if f.name != "meta"])
        return cls(meta=meta, **arrays)


def lane_labels(fly: str, shadows: Sequence[str]) -> list[str]:
    return [f"{fly} (flying)"] + list(shadows)
