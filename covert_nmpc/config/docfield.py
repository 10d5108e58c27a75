"""The one place of an option's documentation: dataclass field metadata.

Every field of an options dataclass (each backend's, and those of the ``[scenario]``,
``[model]``, ``[estimation]`` and ``[planner]`` tables) is declared with
:func:`option`, which records a one-line meaning and a unit next to the default.
:mod:`covert_nmpc.config.describe` reads them for ``covert-nmpc options`` and the
option tables of docs/configuration.md. This module imports nothing of the project,
so that any module (the model, the backends) may use it.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

#: Metadata keys.
HELP, UNIT, DEFAULT_TEXT, INTERNAL = "help", "unit", "default_text", "internal"


def option(
    default: Any = dataclasses.MISSING,
    help: str = "",
    unit: str = "",
    *,
    factory: Callable[[], Any] | Any = dataclasses.MISSING,
    default_text: str | None = None,
) -> Any:
    """A dataclass field that is a key of a configuration table.

    ``help``: one line of meaning; ``unit``: SI unit or "" (dimensionless, a flag, a
    choice); ``default_text``: how to show the default when its value does not say it
    (``"1/S_h"`` for an unset weight, ``"required"`` for a matrix the file must give).
    """
    if not help:
        raise TypeError("an option needs a one-line meaning (help=...)")
    metadata: dict[str, Any] = {HELP: help, UNIT: unit}
    if default_text is not None:
        metadata[DEFAULT_TEXT] = default_text
    return dataclasses.field(default=default, default_factory=factory, metadata=metadata)


def internal(default: Any = dataclasses.MISSING, *, factory: Callable[[], Any] | Any = dataclasses.MISSING) -> Any:
    """A dataclass field that is no key of the table (filled by the loader)."""
    return dataclasses.field(default=default, default_factory=factory, metadata={INTERNAL: True})
