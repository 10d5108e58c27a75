"""What produced a result: a fingerprint of the code that computes runs and plans.

A resumed sweep (``covert-nmpc compare --out DIR`` on an existing DIR) reuses finished
cells and the saved scaling study only when they were computed by the same code, so a
report regenerated after a change of the model, a planner or the simulator never mixes
old and new results.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

#: Packages whose source decides a run's or a plan's result.
_PACKAGES = ("covert_nmpc", "tree_search")


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 (first 16 hex digits) of the Python sources and preset files of the
    packages in ``_PACKAGES``, in sorted path order (computed once per process)."""
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent
    for package in _PACKAGES:
        base = root / package
        for path in sorted(p for p in base.rglob("*") if p.suffix in (".py", ".toml") and "__pycache__" not in p.parts):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(b"\0")
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()[:16]
