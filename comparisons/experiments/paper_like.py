"""Planning steps like the paper's cases, and the kept tight set (library code for the
benchmarks and the tests).

:func:`paper_like_instance` draws one planning step like the paper's cases;
:func:`tight_instance` one with coverage close to the link limit and UAVs close
together. The tight set, 54 such steps from fixed seeds, is kept as JSON files under
``comparisons/data/tight/`` (package data: the benchmarks time it, the tests check the
exact search against the kept full enumeration of three of them,
``enumeration_reference.json``, written by ``python -m comparisons.benchmarks.bench_tree
--reference``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from covert_nmpc.model import ModelParams, PlanningInstance

TIGHT_DIR = Path(__file__).resolve().parent.parent / "data" / "tight"
REFERENCE = TIGHT_DIR / "enumeration_reference.json"
#: Tight N = 3, L = 3 instances whose full enumeration (3.9e8 combinations, minutes
#: each) is kept as a reference for the tests (``--reference`` recomputes it).
REFERENCE_NAMES = ("tight_42_N3_M2", "tight_43_N3_M2", "tight_44_N3_M4")
_S = (160.0, 140.0, 120.0, 130.0)  # S_1..S_3 of the paper, then one more


def paper_like_instance(
    rng: np.random.Generator,
    n_uavs: int,
    n_nodes: int,
    params: ModelParams | None = None,
    radius: tuple[float, float] = (200.0, 290.0),
    arc: float = 2 * np.pi,
    spread: float = 50.0,
) -> PlanningInstance:
    """One planning step like the paper's cases: nodes moving slowly near the origin,
    UAVs inside the SNR band around them (over an ``arc`` of the circle), robust margins
    of the size of the paper's bounds (D 10-20 m, E 10-30 m), UAV 0 planning."""
    p = params or ModelParams()
    t = np.arange(p.L + 1) * p.tau
    heading = rng.uniform(-np.pi, np.pi)
    vel = 5.0 * np.array([np.cos(heading), np.sin(heading)]) + rng.uniform(-1, 1, size=(n_nodes, 2))
    traj = np.zeros((n_nodes, p.L + 1, 3))
    traj[..., :2] = rng.uniform(-spread, spread, size=(n_nodes, 1, 2)) + vel[:, None, :] * t[None, :, None]
    start = rng.uniform(-np.pi, np.pi)
    angles = start + arc * (np.arange(n_uavs) + rng.uniform(-0.15, 0.15, n_uavs)) / max(n_uavs, 1)
    r = rng.uniform(*radius, size=n_uavs)
    states = np.zeros((n_uavs, 5))
    states[:, 0], states[:, 1] = r * np.cos(angles), r * np.sin(angles)
    states[:, 2] = rng.uniform(110.0, 190.0, n_uavs)
    states[:, 3] = rng.uniform(-0.1, 0.1, n_uavs)
    states[:, 4] = angles + np.pi / 2 + rng.uniform(-0.5, 0.5, n_uavs)  # roughly circling
    umargin = rng.uniform(10.0, 20.0, n_uavs)
    umargin[0] = 0.0
    S = np.array([_S[h % len(_S)] for h in range(n_uavs)])
    return PlanningInstance(p, 0, states, S, umargin, traj, rng.uniform(10.0, 30.0, n_nodes))


def tight_instance(rng: np.random.Generator, n_uavs: int, n_nodes: int) -> PlanningInstance:
    """Coverage close to the link limit and UAVs close together (many colliding pairs)."""
    inst = paper_like_instance(rng, n_uavs, n_nodes, radius=(270.0, 330.0), arc=0.45 * n_uavs, spread=70.0)
    return inst.replace(meta={"set": "tight", "n_uavs": n_uavs, "n_nodes": n_nodes})


def tight_set(regenerate: bool = False) -> list[tuple[str, PlanningInstance]]:
    """The kept tight instances (written on first use or with ``regenerate``)."""
    files = sorted(TIGHT_DIR.glob("tight_*.json"))
    if regenerate or not files:
        TIGHT_DIR.mkdir(parents=True, exist_ok=True)
        for old in files:
            old.unlink()
        k = 0
        for n in (2, 3, 4):
            for m in (2, 4, 6):
                for rep in range(4):
                    inst = tight_instance(np.random.default_rng([20240613, n, m, rep]), n, m)
                    inst.save(TIGHT_DIR / f"tight_{k:02d}_N{n}_M{m}.json")
                    k += 1
        # the stream the bounds were tuned on (several needed over 1e6 nodes before)
        rng = np.random.default_rng(20240613)
        for n in (2, 3, 4):
            for m in (2, 4, 6):
                for _ in range(2):
                    tight_instance(rng, n, m).save(TIGHT_DIR / f"tight_{k:02d}_N{n}_M{m}.json")
                    k += 1
        files = sorted(TIGHT_DIR.glob("tight_*.json"))
    return [(f.stem, PlanningInstance.load(f)) for f in files]
