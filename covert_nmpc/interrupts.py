"""Ctrl-C (SIGINT) around foreign code that swallows it, and around writes that must finish.

Python raises KeyboardInterrupt at the next bytecode after a SIGINT, which is what a
run wants almost everywhere. Two places need more:

- **Foreign code that swallows it.** CasADi's IPOPT interface asks Python for pending
  signals at every IPOPT iteration; the handler raises KeyboardInterrupt, CasADi stops
  the solve within that iteration, warns ``KeyboardInterruptException`` and *clears
  the exception*: the call returns normally with status ``NonIpopt_Exception_Thrown``
  (a RuntimeError with ``error_on_fail``). A planner that takes that for a solver
  failure flies on. :func:`surfacing_interrupts` notes the signal and raises
  KeyboardInterrupt when the foreign call returns. CasADi's warning line
  (``CasADi - <time> WARNING("KeyboardInterruptException") [...]``, written through
  Python's ``sys.stderr``) is dropped during the block: the run says itself that it
  was interrupted, in one line.
- **Writes that must finish.** The log of a run is written whole even if Ctrl-C comes
  while it is written: :func:`holding_interrupts` notes a Ctrl-C during its block and
  lets the block finish; the caller decides what to do with it.

Python delivers signals to the main thread only and lets only it install handlers; in
another thread (a worker of a thread pool) both are plain blocks. They also leave a
SIGINT that is ignored (``SIG_IGN``) or not handled by Python alone.
"""

from __future__ import annotations

import signal
import sys
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator, TextIO

#: The line CasADi writes on stderr when an interrupt stops IPOPT (after its prefix
#: ``CasADi - <date> <time> ``); :func:`surfacing_interrupts` drops it.
CASADI_INTERRUPT_WARNING = 'WARNING("KeyboardInterruptException")'
CASADI_PREFIX = "CasADi - "


@dataclass
class InterruptNote:
    """Whether a Ctrl-C arrived during a block."""

    received: bool = False


def _python_handles_sigint() -> bool:
    return threading.current_thread() is threading.main_thread() and callable(signal.getsignal(signal.SIGINT))


class _DroppingCasadiInterruptLines:
    """A text stream in front of ``stream`` that drops the lines of CasADi's interrupt
    warning. A line is held back only while it may still become one (it starts like
    CasADi's prefix); every other write goes through at once."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self._line = ""  #: the start of a line that may be CasADi's

    def write(self, text: str) -> int:
        for piece in text.splitlines(keepends=True):
            line = self._line + piece
            self._line = ""
            maybe = line.startswith(CASADI_PREFIX) or CASADI_PREFIX.startswith(line)
            if not maybe:
                self.stream.write(line)
            elif not line.endswith("\n"):
                self._line = line  # wait for the rest of the line
            elif CASADI_INTERRUPT_WARNING not in line:
                self.stream.write(line)
        return len(text)

    def release(self) -> None:
        """Write what is held back (an unfinished line that is not the warning)."""
        if self._line and CASADI_INTERRUPT_WARNING not in self._line:
            self.stream.write(self._line)
        self._line = ""

    def flush(self) -> None:
        self.stream.flush()

    def __getattr__(self, name: str):
        return getattr(self.stream, name)


@contextmanager
def _without_casadi_interrupt_warning() -> Iterator[None]:
    """``sys.stderr`` without CasADi's interrupt warning during the block."""
    original = sys.stderr
    if original is None:
        yield
        return
    filtered = _DroppingCasadiInterruptLines(original)
    sys.stderr = filtered
    try:
        yield
    finally:
        if sys.stderr is filtered:
            sys.stderr = original
        filtered.release()


@contextmanager
def surfacing_interrupts() -> Iterator[None]:
    """Run foreign code (a CasADi solve, a planner backend) so that a Ctrl-C during it
    ends as KeyboardInterrupt even if the code catches it: the handler still raises at
    once (so CasADi stops IPOPT within an iteration), notes it, and the block raises
    KeyboardInterrupt when it ends, whatever it returned or raised."""
    if not _python_handles_sigint():
        yield
        return
    note = InterruptNote()
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        note.received = True
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        with _without_casadi_interrupt_warning():
            yield
    except KeyboardInterrupt:
        raise
    except BaseException as err:
        if note.received:  # the foreign code turned the interrupt into an error of its own
            raise KeyboardInterrupt from err
        raise
    else:
        if note.received:
            raise KeyboardInterrupt
    finally:
        signal.signal(signal.SIGINT, previous)


@contextmanager
def holding_interrupts() -> Iterator[InterruptNote]:
    """Let the block finish through Ctrl-C: a SIGINT during it only sets the note's
    ``received``. The caller decides what an interrupt held meant (nothing is raised)."""
    note = InterruptNote()
    if not _python_handles_sigint():
        yield note
        return
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        note.received = True

    signal.signal(signal.SIGINT, handler)
    try:
        yield note
    finally:
        signal.signal(signal.SIGINT, previous)
