"""What one UAV remembers of the flown instants, for the rolling windows of the
average distance (12)/(20) (docs/model.md section 5).

At every slot k >= 1 the UAV records, for the instant t_k it has just reached, what it
estimated then: its own position (exact), the other UAVs' and the nodes' positions and
the margins of those estimates. A plan at slot k gets the last W - 1 of them as its
:class:`~covert_nmpc.model.history.AvgHistory` (the instants l = 2 - W .. 0 of its
windows). The start t_0 is not a flown instant (the truth judges windows of instants
t_1.. only), so it is never recorded.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from covert_nmpc.model.history import AvgHistory


@dataclass(frozen=True)
class _Instant:
    slot: int
    uav_positions: np.ndarray  #: (N, 3) of the whole team, NaN where not known
    uav_margins: np.ndarray  #: (N,)
    node_positions: np.ndarray  #: (M, 3)
    node_margins: np.ndarray  #: (M,)


class WindowMemory:
    """The flown instants one UAV keeps: at most ``keep`` (W - 1), the newest last,
    of a world of ``n_nodes`` nodes."""

    def __init__(self, keep: int, n_nodes: int) -> None:
        self._instants: deque[_Instant] = deque(maxlen=max(keep, 0))
        self.n_nodes = n_nodes

    def record(self, slot: int, estimate) -> None:
        """Remember the instant t_slot as estimated at slot ``slot`` (an :class:`~covert_nmpc.sim.estimation.Estimate`)."""
        if slot < 1 or self._instants.maxlen == 0:
            return
        self._instants.append(
            _Instant(
                slot,
                np.array(estimate.uav_states[:, :3], dtype=float),
                np.array(estimate.uav_margins, dtype=float),
                np.array(estimate.node_trajectories[:, 0], dtype=float),
                np.array(estimate.node_margins, dtype=float),
            )
        )

    def history(self, slot: int, ids: np.ndarray) -> AvgHistory:
        """The history of a plan at slot ``slot`` for the UAVs ``ids`` of its instance:
        the recorded instants up to t_slot without a gap, back to the first where one
        of ``ids`` was not known (windows reaching further back are not kept)."""
        kept: list[_Instant] = []
        expected = slot
        for inst in reversed(self._instants):
            if inst.slot != expected or not np.all(np.isfinite(inst.uav_positions[ids])):
                break
            kept.append(inst)
            expected -= 1
        kept.reverse()
        if not kept:
            return AvgHistory.empty(len(ids), self.n_nodes)
        return AvgHistory(
            np.stack([inst.uav_positions[ids] for inst in kept]),
            np.stack([inst.uav_margins[ids] for inst in kept]),
            np.stack([inst.node_positions for inst in kept]),
            np.stack([inst.node_margins for inst in kept]),
        )
