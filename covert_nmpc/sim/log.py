"""The simulation log: what happened in a closed-loop run, saved as one ``.npz`` file.

The format is documented in docs/log_format.md. Reports read only this file (and the
metrics derived from it), so figures can be redrawn without re-running.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from covert_nmpc.io_utils import load_npz, save_npz
from covert_nmpc.planners.base import PlanStatus

LOG_FORMAT = "covert-log/1"


@dataclass
class SimLog:
    """Arrays of a run. K slots, N UAVs, M nodes, L horizon steps.

    Rows of the per-slot arrays past ``meta["slots_done"]`` are unused (partial logs).
    """

    meta: dict[str, Any]
    t: np.ndarray  #: (K+1,) times t_k (s)
    uav_states: np.ndarray  #: (K+1, N, 5) true states
    node_positions: np.ndarray  #: (K+1, M, 3) true node positions
    transmitting: np.ndarray  #: (K+1, M) schedule s_j(t_k)
    alive: np.ndarray  #: (K+1, N) whether the UAV is flying
    commands: np.ndarray  #: (K, N, 3) applied first commands
    est_uav_states: np.ndarray  #: (K, N, N, 5) UAV i's estimate of UAV h
    est_node_trajectories: np.ndarray  #: (K, N, M, L+1, 3) UAV i's node predictions
    uav_margins: np.ndarray  #: (K, N, N) margins Delta^u_ih used by UAV i
    node_margins: np.ndarray  #: (K, N, M) margins Delta^n_ij used by UAV i
    plans: np.ndarray  #: (K, N, N, L, 3) UAV i's plan for every UAV h
    sequences: np.ndarray  #: (K, N, N, L) grid indices of the plans, -1 if off-grid
    status: np.ndarray  #: (K, N) PlanStatus codes (see meta["status_names"])
    objective: np.ndarray  #: (K, N) exact J of UAV i's plan
    solve_time: np.ndarray  #: (K, N) wall-clock seconds of UAV i's planning call
    fallback: np.ndarray  #: (K, N) the plan came from the fallback rule
    total_violation: np.ndarray  #: (K, N) weighted violation of the plan as planned
    message: np.ndarray  #: (K, N) the plan's message (object array of str, "" for none)
    #: (K, N) the first layer UAV i's plan violates: 0 none, else ``Layer.code`` (1 safety,
    #: 2 surveillance, 3 average distance); -1 not logged (a log older than the field)
    given_up: np.ndarray

    @property
    def slots_done(self) -> int:
        done = self.meta.get("slots_done")
        return int(self.commands.shape[0] if done is None else done)

    @property
    def horizon(self) -> int:
        """The horizon flown: slots per plan (``meta["horizon"]``; a log written before
        the key existed planned over its ``L``, the plans' length)."""
        horizon = self.meta.get("horizon")
        return int(self.plans.shape[3] if horizon is None else horizon)

    @property
    def complete(self) -> bool:
        return not self.meta.get("partial", False)

    @classmethod
    def empty(cls, meta: dict[str, Any], slots: int, n: int, m: int, L: int) -> "SimLog":
        return cls(
            meta=meta,
            t=np.zeros(slots + 1),
            uav_states=np.full((slots + 1, n, 5), np.nan),
            node_positions=np.full((slots + 1, m, 3), np.nan),
            transmitting=np.ones((slots + 1, m)),
            alive=np.ones((slots + 1, n), dtype=bool),
            commands=np.full((slots, n, 3), np.nan),
            est_uav_states=np.full((slots, n, n, 5), np.nan),
            est_node_trajectories=np.full((slots, n, m, L + 1, 3), np.nan),
            uav_margins=np.zeros((slots, n, n)),
            node_margins=np.zeros((slots, n, m)),
            plans=np.full((slots, n, n, L, 3), np.nan),
            sequences=np.full((slots, n, n, L), -1, dtype=np.int32),
            status=np.full((slots, n), -1, dtype=np.int8),
            objective=np.full((slots, n), np.nan),
            solve_time=np.full((slots, n), np.nan),
            fallback=np.zeros((slots, n), dtype=bool),
            total_violation=np.zeros((slots, n)),
            message=np.full((slots, n), "", dtype=object),
            given_up=np.zeros((slots, n), dtype=np.int8),
        )

    def content_hash(self) -> str:
        """SHA-256 of everything the run decided (all arrays and meta but the wall-clock
        ``solve_time`` and the plans' ``message``, which may quote times): equal for the
        same scenario, backend and seed on any machine and process that computes bit for
        bit alike."""
        import hashlib

        meta = {k: v for k, v in self.meta.items() if k != "format"}
        digest = hashlib.sha256(json.dumps(meta, sort_keys=True).encode())
        for f in fields(self):
            if f.name in _UNDECIDED:
                continue
            array = np.ascontiguousarray(getattr(self, f.name))
            digest.update(f.name.encode() + str(array.dtype).encode() + str(array.shape).encode())
            digest.update(array.tobytes())
        return digest.hexdigest()

    def save(self, path: str | Path) -> None:
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "meta"}
        arrays["message"] = np.asarray(self.message, dtype=str)  # fixed-width unicode: no pickle
        save_npz(Path(path), LOG_FORMAT, self.meta, arrays)

    @classmethod
    def load(cls, path: str | Path) -> "SimLog":
        names = [f.name for f in fields(cls) if f.name not in ("meta", *_ADDED)]
        meta, arrays = load_npz(Path(path), LOG_FORMAT, names, optional=_ADDED)
        message = arrays.get("message")
        if message is None:  # a log written before messages were logged
            message = np.full(arrays["status"].shape, "")
        arrays["message"] = message.astype(object)
        if "given_up" not in arrays:  # a log written before the layers were logged: unknown where a plan failed
            failed = (arrays["status"] >= PlanStatus.INFEASIBLE.code) | arrays["fallback"]
            arrays["given_up"] = np.where(failed, GIVEN_UP_UNKNOWN, 0).astype(np.int8)
        return cls(meta=meta, **arrays)


#: Not part of :meth:`SimLog.content_hash`: meta is hashed apart, the rest may hold wall-clock numbers.
_UNDECIDED = ("meta", "solve_time", "message")
#: Arrays added to the format after its first version: older logs load without them.
_ADDED = ("message", "given_up")
#: ``given_up`` of a failed plan in a log older than the field
GIVEN_UP_UNKNOWN = -1
