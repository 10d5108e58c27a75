"""Memory and work of the tree-search backends, from N, M, L and K alone.

Worst case (no sequence pruned, every pair of UAVs able to collide), with the byte
counts per element measured by ``python -m covert_nmpc.planners.measure`` (the table is
in docs/tree_search.md). With T = K^L sequences per UAV and P = N (N-1) / 2 pairs:

* candidates (:func:`~tree_search.candidates.build_problem`, every backend's first
  stage): about N T (100 + 50 L + 44 M L) bytes, the trees' vertices and the leaves'
  positions, distances, SNR terms and shares;
* ``tree-exact``: the pair tables of (19), one byte per pair of candidates, T^2 per
  pair; while they are made, 20 bytes per entry for the pair being computed, and
  while the root propagation copies them, 2 per entry and pair;
* ``tree-paper``: the vertex-removal rule compares the vertices of two trees at one
  depth with a (K^l x K^l x 3) array of distances, 57 bytes per vertex pair at depth
  L; then the search on the survivors makes the pair tables as ``tree-exact`` does;
* ``tree-brute``: every UAV's T tracks and, per pair, a (T x T x L x 3) distance
  array (about 65 L bytes per pair of sequences) for its collision table, and the
  chunk of combinations.

Every backend may end in the shared fallback rule, whose memory is bounded
(:func:`~covert_nmpc.planners.fallback.fallback_estimate`). Operations are element
operations of the arrays above (order of magnitude: about 1e8 per second here).
"""

from __future__ import annotations

from dataclasses import replace

from covert_nmpc.planners.budget import MIB, ProblemSize, WorkEstimate
from covert_nmpc.planners.fallback import fallback_estimate
from tree_search.options import TreeBruteOptions, TreeExactOptions, TreePaperOptions

#: Bytes per entry of the pair tables while one is made (collision_clear's Gram form).
TABLE_BUILD_BYTES = 20
#: Bytes per vertex pair of the vertex-removal rule (positions difference, its square,
#: the distances and the mask).
RULE_BYTES = 57
#: Fixed part of a plan's memory (grids, per-slot arrays, the plan's scoring).
FIXED_BYTES = 2 * MIB


def candidates_bytes(size: ProblemSize) -> int:
    """Peak memory of building every UAV's candidates (trees grown, leaves pruned)."""
    n, m, L, T = size.n_uavs, size.n_nodes, size.L, size.sequences
    first_step = 80 * (n - 1) * size.K * size.K if size.first_step_safe else 0
    return n * T * (100 + 50 * L + 44 * m * L) + first_step  # measured 92 + 46 L + 40 M L, and a 10% margin


def candidates_operations(size: ProblemSize) -> float:
    return size.n_uavs * size.sequences * (40 + 30 * size.n_nodes) * size.K / (size.K - 1)


def tables_bytes(size: ProblemSize) -> int:
    """Peak memory of the pair tables of the exact search (0 with one UAV)."""
    if size.n_uavs < 2:
        return 0
    T = size.sequences
    per_entry = max(TABLE_BUILD_BYTES - 1 + size.pairs, 2 * size.pairs + 1)
    last_uav = 24 * T * size.n_nodes * size.L  # LastUavTable: per SNR column, order and running maxima
    return per_entry * T * T + last_uav


def _search_operations(size: ProblemSize, max_nodes: int | None) -> float:
    combinations = float(size.sequences) ** size.n_uavs
    nodes = combinations if max_nodes is None else min(float(max_nodes), combinations)
    return nodes * (size.n_uavs + size.n_nodes * size.L) * 10


def _estimate(backend: str, size: ProblemSize, base: tuple[str, int], parts: list[tuple[str, int]], operations: float, refusal: str = "") -> WorkEstimate:
    """``base`` (held throughout) plus the largest of ``parts`` and the fallback rule
    (they come one after the other); ``dominant`` names the largest term."""
    fb_bytes, fb_ops = fallback_estimate(size)
    label, peak = max(parts + [("the fallback rule", fb_bytes)], key=lambda item: item[1])
    if base[1] > peak:
        label = base[0]
    return WorkEstimate(backend, size, FIXED_BYTES + base[1] + peak, operations + fb_ops, label, refusal)


def _candidates(size: ProblemSize) -> tuple[str, int]:
    return f"the candidate tracks of N x K^L = {size.n_uavs * size.sequences:.3g} sequences", candidates_bytes(size)


def _tables_label(size: ProblemSize) -> str:
    T = size.sequences
    return f"pair tables of (K^L)^2 = {float(T) * T:.3g} entries per pair of UAVs ({size.pairs} pairs)"


def exact_estimate(size: ProblemSize, options: TreeExactOptions = TreeExactOptions()) -> WorkEstimate:
    """``tree-exact``: candidates, pair tables, then the search (its node budget)."""
    T = size.sequences
    ops = candidates_operations(size) + size.pairs * float(T) * T * size.L * 12 + _search_operations(size, options.max_nodes)
    return _estimate("tree-exact", size, _candidates(size), [(_tables_label(size), tables_bytes(size))], ops)


def paper_estimate(size: ProblemSize, options: TreePaperOptions = TreePaperOptions()) -> WorkEstimate:
    """``tree-paper``: candidates, the vertex-removal rule, then the search on the survivors."""
    T, K, L = size.sequences, size.K, size.L
    parts = [(_tables_label(size), tables_bytes(size))]
    ops = candidates_operations(size) + _search_operations(size, options.max_nodes)
    if size.n_uavs >= 2:
        parts.append((f"the vertex-removal rule's distances of K^L x K^L = {float(T) * T:.3g} vertex pairs", RULE_BYTES * T * T))
        rule = sum(float(K) ** (2 * l) for l in range(1, L + 1)) * 10 + 2 * T * L * float(T)  # distances, then size() per removal
        ops += size.pairs * (rule + float(T) * T * L * 12)
    return _estimate("tree-paper", size, _candidates(size), parts, ops)


def brute_estimate(size: ProblemSize, options: TreeBruteOptions = TreeBruteOptions()) -> WorkEstimate:
    """``tree-brute``: every UAV's tracks, a collision table per pair, the chunks."""
    n, m, L, T = size.n_uavs, size.n_nodes, size.L, size.sequences
    combinations = T**n
    tracks = n * T * (40 * (L + 1) + 48 * m * (L + 1) + 24 * L + 8 * m * L + 32)
    pair = (65 * L + size.pairs) * T * T if n >= 2 else 0
    chunk = min(options.chunk_size, combinations) * (24 * n + 16 * m * L + 64)
    parts = [(f"the chunk of {min(options.chunk_size, combinations)} combinations", chunk)]
    if n >= 2:
        parts.append((f"a (K^L)^2 x L x 3 distance array, {float(T) * T * L * 3:.3g} numbers, per pair", pair))
    ops = float(combinations) * (n + m * L + size.pairs) + size.pairs * float(T) * T * L * 10
    refusal = ""
    if combinations > options.max_combinations:
        refusal = f"full enumeration of (K^L)^N = {combinations:.4g} combinations ({combinations}) exceeds max_combinations = {options.max_combinations} ([planner.tree-brute] max_combinations)"
    estimate = _estimate("tree-brute", size, (f"the tracks of K^L = {T} sequences per UAV", tracks), parts, ops, refusal)
    return replace(estimate, refusal_option="max_combinations") if refusal else estimate
