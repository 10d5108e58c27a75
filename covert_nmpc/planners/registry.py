"""The backend registry: configuration names to planner classes and their options.

Built-in backends are listed here by import path and loaded on first use, so that a
backend's heavy dependencies (CasADi for the NMPC) are imported only when it is
chosen. Third-party backends join through the entry-point group
``covert_nmpc.backends``; each entry point names a :class:`BackendSpec`.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Callable

from covert_nmpc.errors import InputError
from covert_nmpc.planners.base import Planner, PlannerContext
from covert_nmpc.planners.budget import ProblemSize, ResourceLimits, WorkEstimate, require_within
from covert_nmpc.planners.capabilities import BackendCapabilities

ENTRY_POINT_GROUP = "covert_nmpc.backends"


@dataclass(frozen=True)
class BackendSpec:
    """A planner backend: its name, its options dataclass and how to build it.

    ``estimate(size, options)``, if given, is the backend's memory and work estimate
    of one plan call (:mod:`covert_nmpc.planners.budget`); a backend without one is
    never refused for its size. ``capabilities``: its roles in comparisons
    (:mod:`covert_nmpc.planners.capabilities`; the defaults unless it says otherwise).
    """

    name: str
    options_type: type
    factory: Callable[[PlannerContext, object], Planner]
    summary: str
    estimate: Callable[[ProblemSize, object], WorkEstimate] | None = None
    capabilities: BackendCapabilities = BackendCapabilities()

    def work_estimate(self, size: ProblemSize, options: object | None = None) -> WorkEstimate | None:
        """The estimate for ``size`` with ``options`` (the defaults if None)."""
        if self.estimate is None:
            return None
        return self.estimate(size, options if options is not None else self.options_type())

    def check_size(self, size: ProblemSize, options: object | None = None) -> WorkEstimate | None:
        """The estimate, after raising :class:`InputError` (one line) if it is beyond
        the options' memory limit (or a size limit of the backend's own)."""
        options = options if options is not None else self.options_type()
        estimate = self.work_estimate(size, options)
        if estimate is not None:
            require_within(estimate, ResourceLimits.from_options(options))
        return estimate


#: name -> "module:attribute" of a BackendSpec; extended by entry points. The order is
#: the order of tables and legends (:func:`backend_order`).
BUILTIN_BACKENDS: dict[str, str] = {
    "tree-paper": "tree_search.backends:PAPER_SPEC",
    "tree-exact": "tree_search.backends:EXACT_SPEC",
    "tree-brute": "tree_search.backends:BRUTE_SPEC",
    "nmpc": "covert_nmpc.nmpc.backend:SPEC",
    "hybrid": "covert_nmpc.nmpc.hybrid:SPEC",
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
