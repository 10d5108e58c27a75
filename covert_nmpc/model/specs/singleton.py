"""What constraint specs and objective terms share: each is its module's singleton,
named, shown by its kind and name, and pickled by reference (a sweep sends results
between processes; unpickling gives back the registered object, not a copy)."""

from __future__ import annotations


class RegisteredSingleton:
    """A named object held by its module in the global ``NAME`` (its name in capitals)."""

    #: name in violations, logs and reports (``altitude``, ``disguise``, ...)
    name: str = ""
    #: what it is, in its repr (``constraint``, ``objective term``)
    kind: str = ""

    def __repr__(self) -> str:
        return f"<{self.kind} {self.name}>"

    def __reduce__(self):
        """Pickles by reference to the global ``NAME`` of its module."""
        return self.name.upper()
