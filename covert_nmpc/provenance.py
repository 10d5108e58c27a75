"""What produced a result: fingerprints of the code and of the inputs that decide it.

A resumed sweep (``covert-nmpc compare --out DIR`` on an existing DIR) reuses a
finished cell only when its identity -- the code fingerprint and the fingerprint of
the scenario exactly as flown -- is the one the cell would have now, and the saved
scaling study only when its code and its inputs are the same; anything different is
run again, so a report never mixes old and new results.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

if TYPE_CHECKING:
    from covert_nmpc.config.scenario import Scenario

#: The project's root (the directory holding the packages).
ROOT = Path(__file__).resolve().parent.parent
#: Packages whose source decides a run's or a plan's result.
PACKAGES = ("covert_nmpc", "tree_search")
#: Further sources that decide the scaling study's plans (its instances and its worker).
SCALING_SOURCES = ("comparisons/experiments/instances.py", "comparisons/experiments/scaling.py")


def source_fingerprint(root: Path, packages: Iterable[str], files: Iterable[str] = ()) -> str:
    """SHA-256 (first 16 hex digits) of the Python sources and ``.toml`` files of
    ``packages`` and of the single ``files`` (paths relative to ``root``), in sorted
    path order."""
    paths: set[Path] = set()
    for package in packages:
        paths.update(p for p in (root / package).rglob("*") if p.suffix in (".py", ".toml") and "__pycache__" not in p.parts)
    paths.update(root / f for f in files)
    digest = hashlib.sha256()
    for path in sorted(paths):
        digest.update(str(path.relative_to(root).as_posix()).encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()[:16]


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Fingerprint of the sources and presets of :data:`PACKAGES` (computed once per process)."""
    return source_fingerprint(ROOT, PACKAGES)


@lru_cache(maxsize=1)
def scaling_code_fingerprint() -> str:
    """:func:`code_fingerprint` widened by :data:`SCALING_SOURCES` (computed once per process)."""
    return source_fingerprint(ROOT, PACKAGES, SCALING_SOURCES)


def data_fingerprint(data: Any) -> str:
    """SHA-256 (first 16 hex digits) of the canonical TOML of a TOML-ready dict: keys
    sorted at every level, so the order in which a file gave them does not matter."""
    import tomli_w

    return hashlib.sha256(tomli_w.dumps(_canonical(data)).encode()).hexdigest()[:16]


def _canonical(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _canonical(value[k]) for k in sorted(value, key=str)}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    return value


def scenario_fingerprint(scenario: "Scenario") -> str:
    """Fingerprint of a :class:`~covert_nmpc.config.scenario.Scenario` as flown, after
    every override: its whole :func:`~covert_nmpc.config.scenario.scenario_to_dict`
    (run, model, UAVs, roads, nodes, estimation, faults, planner) with the option
    tables of backends other than the flown one left out (they do not touch the flight)."""
    from covert_nmpc.config.scenario import scenario_to_dict

    planner = scenario.planner
    own = replace(planner, other_options={planner.backend: planner.other_options.get(planner.backend, {})})
    return data_fingerprint(scenario_to_dict(replace(scenario, planner=own)))
