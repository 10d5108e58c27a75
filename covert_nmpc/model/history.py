"""The average-distance requirement (12)/(20) as a rolling window with memory
(docs/model.md section 5).

:class:`AvgConstraint` says which windows a plan must keep: ``horizon`` (the paper's
(12): the one window of its own horizon, l = 1..L) or ``rolling`` (every window of
W = ``params.avg_window`` consecutive instants that ends inside its horizon, at
l = 1..L; the instants l <= 0 of a window are flown ones, from the instance's
:class:`AvgHistory`).

:class:`AvgHistory` is what the planning UAV remembers of the flown instants: at each,
the positions of every UAV of the instance and of every node as it estimated them
then (its own exactly), with the margins of those estimates. Its last entry is the
instant l = 0 of the plan (t_k), the one before it l = -1, and so on.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import numpy as np

from covert_nmpc.errors import InputError


class AvgConstraint(enum.Enum):
    """Which windows of the average-distance requirement (12)/(20) a plan keeps."""

    HORIZON = "horizon"  #: the paper's (12): the mean over the plan's own horizon l = 1..L
    ROLLING = "rolling"  #: every window of W instants ending at l = 1..L, flown instants from the history


def rolling_window_ends(W: int, L: int, H: int) -> range:
    """The ends l of the windows a rolling plan keeps: every window of W instants
    ending at l = 1..L whose instants l - W + 1 .. 0 are all in a history of H flown
    instants (l = 1 - H .. 0)."""
    return range(max(1, W - H), L + 1)


#: The keys of one flown instant of the instance's ``history``.
HISTORY_KEYS = frozenset({"uav_positions", "uav_margins", "node_positions", "node_margins"})


def _frozen(array: Any) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class AvgHistory:
    """The flown instants l = 1 - H .. 0 a rolling plan's windows reach back to, oldest first.

    ``uav_positions (H, N, 3)`` and ``uav_margins (H, N)``: every UAV of the instance as
    the planner estimated it then (its own row: its own position, margin 0);
    ``node_positions (H, M, 3)`` and ``node_margins (H, M)``: every node, likewise.
    """

    uav_positions: np.ndarray
    uav_margins: np.ndarray
    node_positions: np.ndarray
    node_margins: np.ndarray

    def __post_init__(self) -> None:
        for name in ("uav_positions", "uav_margins", "node_positions", "node_margins"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    @property
    def length(self) -> int:
        """H, the number of flown instants."""
        return self.uav_positions.shape[0]

    def lower_bounds(self, signs: np.ndarray | None = None) -> np.ndarray:
        """``(N, M, H)``: the smallest true distance of UAV h to node j at each flown
        instant that the estimates allow, |p_h - q_j| - D_h - E_j (the robust form (20)
        written per instant, with the margins of that instant). ``signs (N,)``: the
        formulation's sign of each UAV's margins (-1 loosens: |p_h - q_j| + D_h + E_j;
        :func:`~covert_nmpc.model.formulation.row_signs`); None: all +1."""
        d = np.linalg.norm(self.uav_positions[:, :, None, :] - self.node_positions[:, None, :, :], axis=-1)  # (H, N, M)
        s = np.ones(d.shape[1]) if signs is None else np.asarray(signs, dtype=float)
        lower = d - s[None, :, None] * (self.uav_margins[:, :, None] + self.node_margins[:, None, :])
        return np.transpose(lower, (1, 2, 0))

    def validate(self, n_uavs: int, n_nodes: int, planner: int, max_length: int, max_distance: float) -> None:
        H = self.length
        shapes = {
            "uav_positions": (H, n_uavs, 3),
            "uav_margins": (H, n_uavs),
            "node_positions": (H, n_nodes, 3),
            "node_margins": (H, n_nodes),
        }
        for name, shape in shapes.items():
            arr = getattr(self, name)
            if arr.shape != shape:
                raise InputError(f"history[].{name}", f"need shape {shape} (H = {H} instants, N = {n_uavs}, M = {n_nodes}), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise InputError(f"history[].{name}", "must be finite (found NaN or infinity)")
            if arr.size and np.max(np.abs(arr)) > max_distance:
                raise InputError(f"history[].{name}", f"distances beyond {max_distance:g} m are not supported, got {np.max(np.abs(arr)):g}")
        if H > max_length:
            raise InputError("history", f"a window of avg_window = {max_length + 1} instants reaches back {max_length} flown instants at most, got {H}")
        for name in ("uav_margins", "node_margins"):
            arr = getattr(self, name)
            if np.any(arr < 0):
                t = int(np.argwhere(arr < 0)[0][0])
                raise InputError(f"history[{t}].{name}", f"error bounds must be >= 0, got {arr[t].tolist()}")
        if H and np.any(self.uav_margins[:, planner] != 0):
            t = int(np.flatnonzero(self.uav_margins[:, planner] != 0)[0])
            raise InputError(f"history[{t}].uav_margins", f"the planner knew its own position: its margin must be 0, got {self.uav_margins[t, planner]:g}")

    # -- JSON -----------------------------------------------------------------
    def to_list(self) -> list[dict[str, Any]]:
        """One object per flown instant, oldest first (docs/instances.md)."""
        return [
            {
                "uav_positions": self.uav_positions[t].tolist(),
                "uav_margins": self.uav_margins[t].tolist(),
                "node_positions": self.node_positions[t].tolist(),
                "node_margins": self.node_margins[t].tolist(),
            }
            for t in range(self.length)
        ]

    @classmethod
    def from_list(cls, entries: list[dict], n_uavs: int, n_nodes: int, numbers) -> "AvgHistory":
        """From the instance's ``history`` list of objects with the keys :data:`HISTORY_KEYS`
        (checked by the caller); ``numbers(value, name, shape)`` checks each field."""
        shapes = {"uav_positions": (n_uavs, 3), "uav_margins": (n_uavs,), "node_positions": (n_nodes, 3), "node_margins": (n_nodes,)}
        arrays = {
            key: np.array([numbers(entry[key], f"history[{t}].{key}", shp) for t, entry in enumerate(entries)]).reshape((len(entries),) + shp)
            for key, shp in shapes.items()
        }
        return cls(**arrays)

    @classmethod
    def empty(cls, n_uavs: int, n_nodes: int) -> "AvgHistory":
        return cls(np.zeros((0, n_uavs, 3)), np.zeros((0, n_uavs)), np.zeros((0, n_nodes, 3)), np.zeros((0, n_nodes)))
