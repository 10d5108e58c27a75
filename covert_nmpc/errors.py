"""Errors for user input.

Every mistake a user can make in a scenario file, an instance file or on the command
line raises :class:`InputError`, which names the offending field and value. The CLI
turns it into a one-line message and exit code 2, without a traceback.
"""

from __future__ import annotations

import difflib
import enum
from typing import Iterable, TypeVar

E = TypeVar("E", bound=enum.Enum)


class InputError(ValueError):
    """A user-supplied value is invalid.

    Parameters
    ----------
    field:
        Dotted path of the offending key, for example ``"model.Z_min"``.
    message:
        What is wrong, with the value.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)

    def __reduce__(self):
        """Pickled with its two arguments, so that it crosses a process pool (a cell of
        ``compare`` refused in a worker broke the pool before)."""
        return type(self), (self.field, self.message)


def unknown_key(field: str, key: str, known: Iterable[str], what: str = "key") -> InputError:
    """The error of an unknown ``key`` at ``field``: the known ones, and the nearest of
    them ("did you mean ...?") when one is close. One message for the files and for
    ``--set``."""
    names = sorted(known)
    close = difflib.get_close_matches(key, names, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return InputError(field, f"unknown {what} (known: {', '.join(names) or 'none'}){hint}")


def enum_value(value: object, enum_type: type[E], field: str) -> E:
    """``value`` as a member of ``enum_type``: a member as it is, a string by its value;
    anything else is an InputError naming ``field`` and the known values."""
    if isinstance(value, enum_type):
        return value
    known = ", ".join(str(member.value) for member in enum_type)
    if isinstance(value, str):
        try:
            return enum_type(value)
        except ValueError:
            raise InputError(field, f"unknown value {value!r} (known: {known})") from None
    raise InputError(field, f"must be one of {known}, got {value!r}")


class InfeasibleScenarioError(InputError):
    """The closed-form feasibility check (docs/model.md section 9) refused a scenario."""


def require_integer(value: object, field: str, least: int) -> None:
    """Refuse ``value`` unless it is an integer (not a bool) of at least ``least``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise InputError(field, f"must be an integer >= {least}, got {value!r}")
