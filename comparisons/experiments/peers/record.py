"""What the peers benchmark writes (``peers.json``, format :data:`PEERS_FORMAT`) and how
its rows are grouped: our solvers and each peer's ways of writing the same NLP. Read by
the comparison report (:mod:`comparisons.reporting.references_report`)."""

PEERS_FORMAT = "covert-peers/1"
#: Relative tolerance of "the same exact J".
SAME_J = 1e-6
#: Our rows (the fastest of them is "ours, fastest").
OURS = ("ours", "ours + jit")
#: Each peer's rows that solve our NLP (rockit's RK4 approximation of (1) is not ours).
PEERS = {"do-mpc": ("do-mpc",), "rockit": ("rockit", "rockit + expand + simple bounds, to_function")}


def relative_j(theirs: float, ours: float) -> float:
    """Their exact J relative to ours (positive: theirs is better)."""
    return (theirs - ours) / max(abs(ours), 1e-12)


def j_tally(relative: list[float]) -> tuple[int, int, int]:
    """How many of the relative J (:func:`relative_j`) are the same within :data:`SAME_J`, better, worse."""
    same = sum(abs(x) <= SAME_J for x in relative)
    better = sum(x > SAME_J for x in relative)
    return same, better, len(relative) - same - better
