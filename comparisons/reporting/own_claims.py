"""covert-nmpc's own claims beside the paper's (:mod:`comparisons.reporting.claims`):
the recommended NMPC against the paper's method at equal safety, each method's share of
the whole-mission ceiling, and our NLP's speed against do-mpc's and rockit's. Verdicts are
computed from the runs and the stored references (:mod:`comparisons.reporting.references_report`),
never written in advance; a reference that is not there is "not measured".
"""

from __future__ import annotations

from comparisons.reporting.claims import (
    NOT_MEASURED, ClaimRow, Sample, _bool_verdict, _select, at_shortest_horizon, evaluate_claims, mark_tentative,
)
from comparisons.reporting.references_report import Ceiling, ceiling_shares, peer_ratios
from comparisons.reporting.stats import DISGUISE, INFEASIBLE_PERCENT
from covert_nmpc.planners.horizon import Lane
from covert_nmpc.planners.registry import paper_method
from covert_nmpc.sim.metrics_record import RunMetrics

#: The targets of these claims (docs/comparisons.md, "Our claims").
DISGUISE_RATIO = 1.3
INFEASIBLE_RATIO = 0.25
CEILING_SHARE_PCT = 80.0
PEER_SPEEDUP = 2.0
RECOMMENDED = "nmpc"


def own_horizons(metrics: list[RunMetrics]) -> dict[tuple[str, str], int]:
    """(scenario, backend) -> the horizon the preset gives the backend, for every preset
    scenario of ``metrics`` (a scenario file's stem is not loaded: it may have moved)."""
    from covert_nmpc.config.scenario import load_scenario, preset_names

    presets = set(preset_names())
    loaded = {scen: load_scenario(scen) for scen in sorted({m.scenario for m in metrics}) if scen in presets}
    return {(m.scenario, m.backend): loaded[m.scenario].with_backend(m.backend).horizon for m in metrics if m.scenario in loaded}


def mission_slots(metrics: list[RunMetrics]) -> dict[str, int]:
    """scenario -> the slots of its mission, for every preset scenario of ``metrics``
    (a scenario file's stem is not loaded: :class:`~comparisons.reporting.claims.Sample`
    then takes its longest run)."""
    from covert_nmpc.config.scenario import load_scenario, preset_names

    presets = set(preset_names())
    return {scen: load_scenario(scen).run.slots for scen in sorted({m.scenario for m in metrics}) if scen in presets}


def claims_sample(metrics: list[RunMetrics]) -> Sample | None:
    """The sample behind the verdicts of :func:`all_claims` (None: no runs)."""
    return Sample.of(metrics, mission_slots(metrics))


def recommended_runs(metrics: list[RunMetrics], scenario: str, backend: str = RECOMMENDED, own: dict | None = None) -> list[RunMetrics]:
    """The robust runs of ``backend`` in ``scenario`` at the horizon the scenario gives it
    (a scenario file: the one horizon flown, else none)."""
    runs = _select(metrics, scenario=scenario, backend=backend, constraints="robust")
    horizon = (own if own is not None else own_horizons(runs)).get((scenario, backend))
    if horizon is None:
        flown = {m.horizon for m in runs}
        horizon = flown.pop() if len(flown) == 1 else None
    return [m for m in runs if m.horizon == horizon] if horizon is not None else []


def recommended_claim(metrics: list[RunMetrics], method: str, own: dict) -> ClaimRow:
    """The recommended NMPC flies at least DISGUISE_RATIO x the paper method's disguise,
    with no constraint broken on the truth and at most INFEASIBLE_RATIO of its infeasible UAV-slots."""
    paper = at_shortest_horizon(_select(metrics, backend=method, constraints="robust"))
    parts, short, checks = [], [], []
    for s in sorted({m.scenario for m in metrics}):
        ours, theirs = recommended_runs(metrics, s, own=own), [m for m in paper if m.scenario == s]
        if not ours or not theirs:
            continue
        d_ours, d_theirs = DISGUISE.interval(ours), DISGUISE.interval(theirs)
        i_ours, i_theirs = INFEASIBLE_PERCENT.interval(ours), INFEASIBLE_PERCENT.interval(theirs)
        broken = sum(m.truth_violations > 0 for m in ours)
        ratio = d_ours.mean / d_theirs.mean
        inf_ratio = i_ours.mean / i_theirs.mean if i_theirs.mean > 0 else (0.0 if i_ours.mean == 0 else float("inf"))
        lane = Lane(RECOMMENDED, ours[0].horizon).label
        parts.append(
            f"{s}: {lane} {d_ours.fmt()} vs {method} {d_theirs.fmt()} (ratio {ratio:.2f}); runs with a truth violation "
            f"{broken} of {len(ours)} vs {sum(m.truth_violations > 0 for m in theirs)} of {len(theirs)}; infeasible UAV-slots "
            f"{i_ours.fmt(1)} vs {i_theirs.fmt(1)} % (ratio {inf_ratio:.2f})"
        )
        short.append(f"{s} {ratio:.2f}x, {broken} broken, infeasible x{inf_ratio:.2f}")
        checks.append(ratio >= DISGUISE_RATIO and broken == 0 and inf_ratio <= INFEASIBLE_RATIO)
    return ClaimRow(
        f"covert-nmpc: the recommended NMPC (nmpc at the horizon the scenario gives it, robust) flies at least {DISGUISE_RATIO:g}x the "
        f"disguise of the paper's method ({method}, robust) with no constraint broken on the truth in any run and at most "
        f"{INFEASIBLE_RATIO:g} of its infeasible UAV-slots",
        "; ".join(parts) or "n/a",
        _bool_verdict(checks),
        f"recommended nmpc vs {method} at equal safety",
        ", ".join(short) or "n/a",
    )


def ceiling_claim(metrics: list[RunMetrics], own: dict, ceilings: dict[str, Ceiling]) -> ClaimRow:
    """Each robust lane's share of the ceiling; the verdict is the recommended NMPC's
    (at least CEILING_SHARE_PCT in every scenario with a ceiling)."""
    shares = ceiling_shares(ceilings, metrics)
    parts, short, checks = [], [], []
    for s in sorted({scen for scen, _, _, _ in shares}):
        mine = [(lane, p) for scen, lane, _, p in shares if scen == s and p is not None]
        ours = recommended_runs(metrics, s, own=own)
        target = Lane(RECOMMENDED, ours[0].horizon).label if ours else None
        parts.append(f"{s} (ceiling {ceilings[s].disguise:.2f}): " + ", ".join(f"{lane} {p:.1f} %" for lane, p in mine))
        got = dict(mine).get(target)
        if got is not None:
            short.append(f"{s} {got:.1f} %")
            checks.append(got >= CEILING_SHARE_PCT)
    return ClaimRow(
        f"covert-nmpc: the recommended NMPC flies at least {CEILING_SHARE_PCT:g} % of the whole-mission ceiling's disguise "
        "(every robust lane's share shown)",
        "; ".join(parts) or "n/a (no ceiling/*.json beside the runs)",
        _bool_verdict(checks) if ceilings else NOT_MEASURED,
        "recommended nmpc: share of the ceiling",
        ", ".join(short) or "n/a",
    )


def peers_claim(peers: dict | None) -> ClaimRow:
    """Our fastest solver against each peer's fastest, per family: at least PEER_SPEEDUP x
    faster with their exact J never above ours."""
    ratios = peer_ratios(peers) if peers is not None else []
    parts = [f"{r.family} vs {r.peer}: {r.speedup:.2f}x ({r.ours} vs {r.theirs}; their J worse / better {r.j_worse} / {r.j_better} of {r.instances})" for r in ratios]
    return ClaimRow(
        f"covert-nmpc: our NLP solves at least {PEER_SPEEDUP:g}x faster than the same NLP in do-mpc and in rockit (median wall time "
        "per solve, each side's fastest way) at equal or better exact J",
        "; ".join(parts) or "n/a (no peers/peers.json beside the runs)",
        _bool_verdict([r.speedup >= PEER_SPEEDUP and r.j_better == 0 for r in ratios]),
        "ours vs do-mpc and rockit",
        ", ".join(f"{r.family} {r.peer} {r.speedup:.2f}x" for r in ratios) or "n/a",
    )


def all_claims(metrics: list[RunMetrics], method: str | None = None, ceilings: dict[str, Ceiling] | None = None, peers: dict | None = None) -> list[ClaimRow]:
    """The paper's claims (:func:`~comparisons.reporting.claims.evaluate_claims`), then ours;
    every verdict drawn from the runs is marked "tentative (n seeds, k slots)" when they
    hold fewer than 3 seeds per cell or a shortened mission (the peers' benchmark is not
    drawn from the runs)."""
    method = method or paper_method()
    own = own_horizons(metrics)
    from_runs = evaluate_claims(metrics, method) + [recommended_claim(metrics, method, own), ceiling_claim(metrics, own, ceilings or {})]
    return mark_tentative(from_runs, claims_sample(metrics)) + [peers_claim(peers)]
