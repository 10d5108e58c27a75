"""The decentralised guarantee, measured (docs/model.md section 7).

Each UAV plans for the whole team from its own estimates, so UAV h may fly another
first command than UAV i planned for it. For every slot k this module replays, on the
true state at t_k, the counterfactual "every UAV flies UAV i's plan" for each planner i,
and compares the true constraints at t_{k+1}:

* a violation that also happens in some planner's counterfactual comes (at least in
  part) from estimation error: that planner's own plan breaks the truth even when
  everyone follows it;
* a violation that happens in the flown state but in no planner's counterfactual is
  caused by the disagreement alone.

Only the instantaneous constraints the planners' plans can break through one another
are judged this way: the SNR (7) and the separation (8) at t_{k+1}, by the shared
checker on the true states with zero margins (:func:`covert_nmpc.sim.truth.truth`;
an instant with no UAV flying is not judged). Two first commands "differ" when they do
not agree within :data:`~covert_nmpc.model.agreement.COMMAND_AGREEMENT_TOL` (a component
by more than 0.1 % of its bound V_max, U_max, Phi_max): continuous backends solve with
slightly different estimates and never agree to the last bit.
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model import FEASIBILITY_TOL, ModelParams, step
from covert_nmpc.model.agreement import commands_agree
from covert_nmpc.model.specs import COLLISION, SNR
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.truth import truth

#: The constraints judged, with the names of their counts.
JUDGED = (("snr", SNR), ("separation", COLLISION))


def _judge(before: np.ndarray, states: np.ndarray, nodes: np.ndarray, alive: np.ndarray, transmitting: np.ndarray, p: ModelParams, S: np.ndarray) -> tuple[bool, ...]:
    """Per constraint of :data:`JUDGED`: violated by the true ``states (N, 5)`` (reached
    from ``before``) of the UAVs ``alive``, at one instant?"""
    live = np.flatnonzero(alive)
    if live.size == 0:
        return tuple(False for _ in JUDGED)
    tracks = np.stack([before[live], states[live]])
    margins = truth(p, tracks, np.stack([nodes, nodes]), np.stack([transmitting, transmitting]), S[live]).margins()
    return tuple(bool(np.any(margins[spec] < -FEASIBILITY_TOL)) for _, spec in JUDGED)


def analyse_disagreement(log: SimLog) -> dict:
    """Counts of constraint breaks at t_{k+1} by cause, and how often plans disagree."""
    p = ModelParams(**log.meta["params"])
    K = log.slots_done
    n = log.uav_states.shape[1]
    S = np.asarray(log.meta["uav_S"], dtype=float)
    counts = {f"{c}_{kind}": 0 for c, _ in JUDGED for kind in ("violated", "with_estimation_error", "disagreement_only")}
    differing, compared = 0, 0
    for k in range(K):
        alive = log.alive[k]
        if not np.any(alive):
            continue
        now = log.uav_states[k]
        nodes = log.node_positions[k + 1]
        tx = log.transmitting[k + 1]
        actual = _judge(now, log.uav_states[k + 1], nodes, log.alive[k + 1] & alive, tx, p, S)
        planners = [i for i in np.flatnonzero(alive)]
        cf = []
        for i in planners:
            planned = log.plans[k, i, :, 0]
            cmd = np.where(np.isfinite(planned), planned, log.commands[k])
            cmd = np.where(alive[:, None], cmd, [p.V_max, 0.0, 0.0])
            moved = step(now, cmd, p.tau, p.g)
            cf.append(_judge(now, np.where(alive[:, None], moved, now), nodes, log.alive[k + 1] & alive, tx, p, S))
            for h in range(n):
                if h != i and alive[h] and np.all(np.isfinite(planned[h])):
                    compared += 1
                    differing += int(not commands_agree(planned[h], log.commands[k, h], p))
        for c, (name, _) in enumerate(JUDGED):
            if actual[c]:
                counts[f"{name}_violated"] += 1
                if any(v[c] for v in cf):
                    counts[f"{name}_with_estimation_error"] += 1
                else:
                    counts[f"{name}_disagreement_only"] += 1
    counts["first_commands_compared"] = compared
    counts["first_commands_differing"] = differing
    counts["disagreement_rate"] = differing / compared if compared else 0.0  # type: ignore[assignment]  # the one float of the counts
    return counts
