"""The backend registry: configuration names to planner classes and their options.

Built-in backends are listed here by import path and loaded on first use, so that a
backend's heavy dependencies (CasADi for the NMPC) are imported only when it is
chosen. Third-party backends join through the entry-point group
``covert_nmpc.backends``; each entry point names a
:class:`~covert_nmpc.planners.spec.BackendSpec`.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

from covert_nmpc.errors import InputError
from covert_nmpc.planners.base import Planner, PlannerContext
from covert_nmpc.planners.spec import BackendSpec

ENTRY_POINT_GROUP = "covert_nmpc.backends"


#: name -> "module:attribute" of a BackendSpec; extended by entry points.
BUILTIN_BACKENDS: dict[str, str] = {
    "random": "covert_nmpc.planners.random_planner:SPEC",
    "tree-exact": "tree_search.backends:EXACT_SPEC",
    "tree-paper": "tree_search.backends:PAPER_SPEC",
    "tree-brute": "tree_search.backends:BRUTE_SPEC",
    "nmpc": "covert_nmpc.nmpc.backend:SPEC",
    "hybrid": "covert_nmpc.nmpc.hybrid:SPEC",
}


def _load(path: str) -> BackendSpec:
    module, _, attr = path.partition(":")
    spec = getattr(importlib.import_module(module), attr)
    if not isinstance(spec, BackendSpec):
        raise TypeError(f"{path} is not a BackendSpec")
    return spec


def backend_paths() -> dict[str, str]:
    """Every known backend name with the import path of its spec."""
    paths = dict(BUILTIN_BACKENDS)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        paths.setdefault(ep.name, ep.value)
    return paths


def backend_names() -> list[str]:
    return sorted(backend_paths())


def get_backend(name: str, field: str = "planner.backend") -> BackendSpec:
    """The spec of backend ``name``; unknown names are an :class:`InputError`."""
    paths = backend_paths()
    if name not in paths:
        raise InputError(field, f"unknown backend {name!r} (known: {', '.join(sorted(paths))})")
    return _load(paths[name])


def make_planner(name: str, context: PlannerContext, options: object | None = None) -> Planner:
    """Build backend ``name`` for one UAV, with its options (defaults if None)."""
    spec = get_backend(name)
    return spec.factory(context, options if options is not None else spec.options_type())
