"""What a backend is, for the tools that compare backends (docs/backends.md).

Each backend's registry entry (:class:`~covert_nmpc.planners.registry.BackendSpec`)
carries its :class:`BackendCapabilities`; the sweep, the ``compare`` defaults, the
scaling study, the claims, the report and the reliability study read them instead of
checking names. A backend registered without them (a third-party entry point) gets the
defaults: it enforces the constraints, is not a reference, is not in the default
comparison and is not the paper's method.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BackendCapabilities:
    """The roles of one backend in comparisons."""

    #: its plans are meant to satisfy the constraints (a status ``infeasible`` gets the
    #: shared fallback). False for a baseline that ignores them (``random``): the sweep
    #: flies it in one constraint mode only, figures draw it dotted, and the claims
    #: about "the random baseline" are measured on it.
    enforces_constraints: bool = True
    #: the reference the others are checked against (``tree-brute``, full enumeration):
    #: added to the scaling study of ``compare`` by default.
    is_reference: bool = False
    #: flown by ``compare`` (and the reliability study) when no ``--backends`` is given.
    in_default_comparison: bool = False
    #: the paper's own planner (``tree-paper``): the claims and the report's figures
    #: are about it.
    paper_method: bool = False
