"""The references a comparison is measured against, read from files beside its runs:
the whole-mission ceilings (``<report>/ceiling/<scenario>.json``, written by
``covert-nmpc ceiling SCENARIO --out``) and the peers benchmark
(``<report>/peers/peers.json``, written by ``python -m comparisons.benchmarks.bench_peers
--out``). Nothing is re-solved here: a stored ceiling plan of a preset scenario is
re-checked by the shared model on its mission instance before it is shown.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from comparisons.experiments.peers.record import OURS, PEERS, PEERS_FORMAT, j_tally, relative_j
from comparisons.reporting.document import Document
from comparisons.reporting.stats import DISGUISE
from covert_nmpc.errors import InputError
from covert_nmpc.planners.horizon import Lane
from covert_nmpc.planners.registry import backend_order
from covert_nmpc.sim.metrics_record import RunMetrics

CEILING_DIR = "ceiling"
PEERS_FILE = Path("peers") / "peers.json"


@dataclass(frozen=True)
class Ceiling:
    """A scenario's whole-mission ceiling as stored (``covert-ceiling/1``)."""

    scenario: str
    disguise: float  #: per UAV per node per slot
    objective: float
    slots: int
    window_slots: int
    best_start: str
    starts: int
    wall_time_s: float
    verified: bool | None  #: the stored plan re-checked feasible with this disguise (None: not a preset, not re-checked)

    def share(self, disguise: float | None) -> float | None:
        """``disguise`` as a percentage of this ceiling (:func:`~comparisons.experiments.ceiling.share_of_ceiling`)."""
        from comparisons.experiments.ceiling import share_of_ceiling

        return share_of_ceiling(disguise, self.disguise)


def _verify(scenario: str, slots: int, plan: list, disguise: float) -> bool | None:
    from comparisons.experiments.ceiling import mission_disguise, mission_instance
    from covert_nmpc.config.scenario import load_scenario, preset_names
    from covert_nmpc.model import score_plan

    if scenario not in preset_names():
        return None
    instance = mission_instance(load_scenario(scenario), slots)
    controls = np.array(plan, dtype=float)
    return bool(score_plan(instance, controls).feasible) and abs(mission_disguise(instance, controls) - disguise) <= 1e-6 * max(1.0, abs(disguise))


def load_ceilings(root: Path, verify: bool = True) -> dict[str, Ceiling]:
    """Every ``ceiling/*.json`` under ``root`` by scenario (none: empty); a file that is
    not a ceiling result is an InputError naming it."""
    from comparisons.experiments.ceiling import CEILING_FORMAT

    out = {}
    for path in sorted((Path(root) / CEILING_DIR).glob("*.json")):
        try:
            d = json.loads(path.read_text())
            if d.get("format") != CEILING_FORMAT:
                raise ValueError(f"format {d.get('format')!r}, expected {CEILING_FORMAT!r}")
            if d["ceiling_disguise_per_uav_per_node_per_slot"] is None:
                continue  # no feasible plan was found: no ceiling
            c = Ceiling(
                d["scenario"], float(d["ceiling_disguise_per_uav_per_node_per_slot"]), float(d["ceiling_objective"]), int(d["slots"]),
                int(d["window_slots"]), str(d["best_start"]), len(d["starts"]), float(d["wall_time_s"]),
                _verify(d["scenario"], int(d["slots"]), d["plan"], float(d["ceiling_disguise_per_uav_per_node_per_slot"])) if verify else None,
            )
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise InputError(str(path), f"not a ceiling result of covert-nmpc ceiling --out: {err}") from None
        out[c.scenario] = c
    return out


def ceiling_shares(ceilings: dict[str, Ceiling], metrics: list[RunMetrics]) -> list[tuple[str, str, float | None, float | None]]:
    """(scenario, lane, mean disguise, share of the ceiling %) of every robust lane flown
    in a scenario with a ceiling whose runs are as long as its mission."""
    groups: dict[tuple[str, str, int | None], list[RunMetrics]] = {}
    for m in metrics:
        c = ceilings.get(m.scenario)
        if m.constraints == "robust" and c is not None and m.slots == c.slots:
            groups.setdefault((m.scenario, m.backend, m.horizon), []).append(m)
    out = []
    for (scen, backend, horizon), ms in sorted(groups.items(), key=lambda kv: (kv[0][0], backend_order(kv[0][1]), kv[0][2] or 0)):
        d = DISGUISE.interval(ms).mean
        out.append((scen, Lane(backend, horizon).label, d, ceilings[scen].share(d)))
    return out


def ceiling_section(doc: Document, ceilings: dict[str, Ceiling], metrics: list[RunMetrics]) -> None:
    if not ceilings:
        return
    doc.heading("Share of the whole-mission ceiling")
    doc.para(
        "The ceiling of a scenario is the best known plan of a clairvoyant planner: one NLP over every slot of the mission on the "
        "true node tracks, without estimation error, with the closed loop's constraints and every window of W slots, from many "
        "starts (docs/comparisons.md, \"ceiling\"). Each robust lane's mean disguise over its seeds is shown as a share of it. "
        "Verified: the stored plan passes the shared checker on the mission instance with the stored disguise."
    )
    doc.table(
        ["scenario", "ceiling", "J", "found from", "starts", "verified"],
        [[c.scenario, f"{c.disguise:.2f}", f"{c.objective:.1f}", c.best_start, str(c.starts), {True: "yes", False: "NO", None: "not a preset"}[c.verified]]
         for c in ceilings.values()],
    )
    rows = [[s, lane, "n/a" if d is None else f"{d:.2f}", "n/a" if p is None else f"{p:.1f} %"] for s, lane, d, p in ceiling_shares(ceilings, metrics)]
    if rows:
        doc.table(["scenario", "lane", "disguise (mean)", "share of the ceiling"], rows)


# ----------------------------------------------------------------------------- peers


@dataclass(frozen=True)
class PeerRatio:
    """Per instance family: our fastest solver against a peer's fastest way."""

    family: str
    peer: str
    ours: str  #: our fastest solver's row
    theirs: str  #: the peer's fastest row
    speedup: float  #: their median wall per solve over ours (the medians over the instances)
    j_worse: int  #: instances where their exact J is below ours (of ``instances``)
    j_better: int
    instances: int


def load_peers(root: Path) -> dict | None:
    path = Path(root) / PEERS_FILE
    if not path.exists():
        return None
    try:
        d = json.loads(path.read_text())
        if d.get("format") != PEERS_FORMAT:
            raise ValueError(f"format {d.get('format')!r}, expected {PEERS_FORMAT!r}")
        if not isinstance(d["families"], dict):
            raise ValueError(f"families is a {type(d['families']).__name__}, not a table")
    except (OSError, ValueError, KeyError) as err:
        raise InputError(str(path), f"not a peers result of bench_peers --out: {err}") from None
    return d


def peer_ratios(peers: dict) -> list[PeerRatio]:
    """Per family and peer: the fastest of our rows against the fastest of the peer's
    rows, by the median wall time per solve; J compared instance by instance."""
    out = []
    for family, solvers in peers["families"].items():
        ours = min((n for n in OURS if n in solvers), key=lambda n: solvers[n]["median_ms"], default=None)
        if ours is None:
            continue
        for peer, names in PEERS.items():
            theirs = min((n for n in names if n in solvers), key=lambda n: solvers[n]["median_ms"], default=None)
            if theirs is None:
                continue
            a, b = solvers[ours], solvers[theirs]
            keys = sorted(set(a["objective"]) & set(b["objective"]))
            same, better, worse = j_tally([relative_j(b["objective"][k], a["objective"][k]) for k in keys])
            out.append(PeerRatio(family, peer, ours, theirs, b["median_ms"] / a["median_ms"], worse, better, len(keys)))
    return out


def peers_section(doc: Document, peers: dict | None) -> None:
    if peers is None:
        return
    doc.heading("Peers: the same NLP in do-mpc and rockit")
    doc.para(
        f"The NMPC's per-slot NLP written in do-mpc and in rockit, solved by IPOPT with MUMPS from the same starts "
        f"(docs/nmpc.md, \"Peers\"); load average {peers.get('load_average', float('nan')):.2f}, {peers.get('repeats')} repeats, "
        f"IPOPT tol {peers.get('tol')}. Speed-up: the peer's fastest way's median wall time per solve over our fastest's; exact J "
        f"re-scored by the shared model. Regenerate with: {peers.get('command', 'python -m comparisons.benchmarks.bench_peers --out DIR')}"
    )
    doc.table(
        ["instances", "peer", "ours (fastest)", "theirs (fastest)", "speed-up of ours", "their exact J worse / better than ours"],
        [[r.family, r.peer, r.ours, r.theirs, f"{r.speedup:.2f}x", f"{r.j_worse} / {r.j_better} of {r.instances}"] for r in peer_ratios(peers)],
    )
    rows = []
    for family, solvers in peers["families"].items():
        for name, s in solvers.items():
            rows.append([family, name, f"{s['median_ms']:.1f}", f"{s['time_vs_ours']:.2f}", f"{s['iterations']:g}",
                         f"{s['j_same']} / {s['j_better']} / {s['j_worse']}", f"{s['feasible']} / {s['instances']}"])
    doc.table(["instances", "solver", "wall ms per solve (median)", "time vs ours (median ratio)", "iterations", "exact J same / better / worse than ours", "passes our checker"], rows)
