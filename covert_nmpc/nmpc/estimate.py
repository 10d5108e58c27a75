"""Memory and work of one ``nmpc`` plan call, from N, M, L and K.

The NLP (:mod:`covert_nmpc.nmpc.nlp`) has per UAV and slot the states and commands,
per (UAV, node, slot) the terms of the objective (13) and the SNR rows (18), per pair
of UAVs and slot a collision row (19), and with first-step safety (N-1) K collision
rows of the planner's first position. CasADi's expression graphs, their derivatives
and IPOPT's factorisation grow with these counts; the per-term bytes below are
measured resident memory (``python -m covert_nmpc.planners.measure``, table in
docs/nmpc.md) with a margin. A call may also run the shared fallback rule (bounded,
:func:`~covert_nmpc.planners.fallback.fallback_estimate`).
"""

from __future__ import annotations

from covert_nmpc.planners.budget import MIB, ProblemSize, WorkEstimate
from covert_nmpc.planners.fallback import fallback_estimate

#: Resident memory of an NLP of the smallest size (solver libraries, buffers).
BASE_BYTES = 20 * MIB
#: Per (UAV, node, slot) term of the objective and the SNR rows.
TERM_BYTES = 120 * 1024
#: Per (pair of UAVs, slot) collision row.
PAIR_ROW_BYTES = 100 * 1024
#: Per first-step collision row ((N-1) K of them).
FIRST_STEP_ROW_BYTES = 4 * 1024


def nlp_terms(size: ProblemSize) -> tuple[int, int, int]:
    """(UAV, node, slot) terms, (pair, slot) rows and first-step rows of the NLP."""
    first = (size.n_uavs - 1) * size.K if size.first_step_safe else 0
    return size.n_uavs * size.n_nodes * size.L, size.pairs * size.L, first


def nmpc_estimate(size: ProblemSize, max_iter: int = 200, n_starts: int = 1) -> WorkEstimate:
    """Peak memory and operations of one NMPC plan call (the NLP built, then solved)."""
    terms, pair_rows, first = nlp_terms(size)
    nlp = BASE_BYTES + TERM_BYTES * terms + PAIR_ROW_BYTES * pair_rows + FIRST_STEP_ROW_BYTES * first
    fb_bytes, fb_ops = fallback_estimate(size)
    rows = terms + pair_rows + first + size.n_uavs * size.L * 8
    operations = max(1, max_iter) * n_starts * rows * 1e3 + fb_ops
    dominant = f"the NLP: {terms} (UAV, node, slot) terms, {pair_rows} collision rows, {first} first-step rows"
    return WorkEstimate("nmpc", size, nlp + fb_bytes, operations, dominant)
