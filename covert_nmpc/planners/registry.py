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
from typing import Callable

from covert_nmpc.errors import InputError
from covert_nmpc.planners.base import Planner, PlannerContext
from covert_nmpc.planners.capabilities import BackendCapabilities
from covert_nmpc.planners.spec import BackendSpec

ENTRY_POINT_GROUP = "covert_nmpc.backends"


#: name -> "module:attribute" of a BackendSpec; extended by entry points. The order is
#: the order of tables and legends (:func:`backend_order`).
BUILTIN_BACKENDS: dict[str, str] = {
    "tree-paper": "tree_search.backends:PAPER_SPEC",
    "tree-exact": "tree_search.backends:EXACT_SPEC",
    "tree-brute": "tree_search.backends:BRUTE_SPEC",
    "nmpc": "covert_nmpc.nmpc.backend:SPEC",
    "hybrid": "covert_nmpc.nmpc.hybrid:SPEC",
    "sampling": "covert_nmpc.planners.sampling:SPEC",
    "random": "covert_nmpc.planners.random_planner:SPEC",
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


# -- capabilities -------------------------------------------------------------------------
def capabilities_of(name: str) -> BackendCapabilities:
    """The capabilities of backend ``name``; the defaults for a name that is not
    installed (for example in the saved runs of a report)."""
    path = backend_paths().get(name)
    return _load(path).capabilities if path is not None else BackendCapabilities()


def backends_where(predicate: Callable[[BackendCapabilities], bool]) -> tuple[str, ...]:
    """The installed backends whose capabilities satisfy ``predicate``, in :func:`backend_order`."""
    return tuple(name for name, path in backend_paths().items() if predicate(_load(path).capabilities))


def default_comparison() -> tuple[str, ...]:
    """What ``compare`` flies without ``--backends``: every installed backend marked
    ``in_default_comparison``."""
    return backends_where(lambda c: c.in_default_comparison)


def paper_method() -> str:
    """The backend marked ``paper_method`` (the claims and the report's figures are about it)."""
    marked = backends_where(lambda c: c.paper_method)
    if len(marked) != 1:
        raise LookupError(f"exactly one backend must be marked paper_method, found {list(marked) or 'none'}")
    return marked[0]


def backend_order(name: str) -> int:
    """Position of ``name`` in tables and legends: the registry's order, unknown names last."""
    names = list(backend_paths())
    return names.index(name) if name in names else len(names)
