"""Errors for user input.

Every mistake a user can make in a scenario file, an instance file or on the command
line raises :class:`InputError`, which names the offending field and value. The CLI
turns it into a one-line message and exit code 2, without a traceback.
"""

from __future__ import annotations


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


class InfeasibleScenarioError(InputError):
    """The closed-form feasibility check (docs/model.md section 9) refused a scenario."""
