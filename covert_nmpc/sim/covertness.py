"""What the covertness of a run is counted on (docs/log_format.md, docs/model.md section 11):
each UAV's flight beyond the sensing range, and its disguise split by the notice range.

Both are judged at the closing instant t_k+1 of every slot k a UAV flew from start to end
(the slots the disguise counts), on the true positions, with 3-D (slant) UAV-node
distances d_hj:

* beyond the sensing range R (``[estimation] sensing_range``): min_j d_hj(t_k+1) > R;
  the slot's tau seconds count as flown beyond it (:class:`~covert_nmpc.sim.metrics_record.SensingTime`);
* the disguise g_hj of slot k is earned **within** the notice range N (``[model]
  notice_range``) when d_hj(t_k+1) <= N, else **beyond** it; it is **unseen** when the
  UAV was beyond N of every node at t_k+1 (part of beyond: nobody could see the UAV,
  so the score did not rest on covertness) (:class:`~covert_nmpc.sim.metrics_record.DisguiseSplit`).
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.disguise import track_distances
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics_record import DisguiseSplit, SensingTime


def closing_distances(log: SimLog) -> tuple[np.ndarray, np.ndarray]:
    """``(K, N, M)`` true UAV-node distances at the closing instants t_1..t_K and the
    ``(K, N)`` mask of the slots each UAV flew from start to end."""
    K = log.slots_done
    d = track_distances(log.uav_states[: K + 1].transpose(1, 0, 2), log.node_positions[: K + 1].transpose(1, 0, 2))  # (N, M, T)
    flying = log.alive[:K] & log.alive[1 : K + 1]
    return d.transpose(2, 0, 1)[1:], flying


def sensing_time(distances: np.ndarray, flying: np.ndarray, sensing_range: float, tau: float) -> list[SensingTime]:
    """Per UAV: its flight beyond ``sensing_range`` (distances ``(K, N, M)``, mask ``(K, N)``)."""
    nearest = np.min(distances, axis=-1)  # (K, N)
    beyond = flying & (nearest > sensing_range)
    out = []
    for h in range(flying.shape[1]):
        flown = nearest[flying[:, h], h]
        out.append(SensingTime(float(tau * np.sum(beyond[:, h])), float(tau * np.sum(flying[:, h])), float(np.max(flown)) if flown.size else None))
    return out


def disguise_split(disguise: np.ndarray, distances: np.ndarray, notice_range: float) -> list[DisguiseSplit]:
    """Per UAV: the disguise ``(K, N, M)`` (NaN where not flown) split by ``notice_range``."""
    flown = np.isfinite(disguise)
    g = np.where(flown, disguise, 0.0)
    within = distances <= notice_range  # (K, N, M)
    unseen = ~np.any(within, axis=-1, keepdims=True)  # (K, N, 1)
    return [
        DisguiseSplit(
            float(np.sum(np.where(within, g, 0.0)[:, h])),
            float(np.sum(np.where(within, 0.0, g)[:, h])),
            float(np.sum(np.where(unseen, g, 0.0)[:, h])),
            int(np.sum(flown[:, h])),
        )
        for h in range(disguise.shape[1])
    ]
