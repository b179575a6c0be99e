"""What the command line turns into one line and an exit code: user errors, incomplete results, interrupts."""

from __future__ import annotations

import contextlib
import math
import signal
import threading
from collections.abc import Iterator


class UserError(ValueError):
    """Input that cannot work (a bad option, a folder made with other settings, a folder in use): exit code 2."""


class IncompleteResults(RuntimeError):
    """Some runs failed or some arm has no results; the summary was still written: exit code 1."""


class Interrupted(BaseException):
    """
    SIGINT or SIGTERM arrived. A ``BaseException`` like ``KeyboardInterrupt``, so that ``except Exception`` does not
    swallow it while ``finally`` blocks still run.

    :param signum: The signal
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        """128 + the signal number, as a shell reports a process ended by it (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + self.signum


@contextlib.contextmanager
def interrupts_raise() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM raise ``Interrupted`` in the main thread (elsewhere: no change)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Interrupted(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def interrupt_in(error: BaseException) -> Interrupted | None:
    """
    The interrupt an exception stands for, if any: ``Interrupted`` itself, ``KeyboardInterrupt`` (SIGINT), the
    ``SystemExit(15)`` of a SIGTERM handler that exits (Ray's), or the ``SystemError`` that an extension function
    returns when the handler raised inside it (``... returned a result with an exception set``).

    :param error: The exception caught
    """
    if isinstance(error, Interrupted):
        return error
    if isinstance(error, KeyboardInterrupt):
        return Interrupted(signal.SIGINT)
    if isinstance(error, SystemExit) and error.code == signal.SIGTERM:
        return Interrupted(signal.SIGTERM)
    if isinstance(error, SystemError):
        for inner in (error.__cause__, error.__context__):
            if inner is not None and interrupt_in(inner) is not None:
                return interrupt_in(inner)
    return None


def require_positive(**values: int) -> None:
    """``UserError`` naming the first value that is not a positive integer."""
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise UserError(f"{name} must be a positive integer, not {value!r}")


def require_non_negative(**values: int) -> None:
    """``UserError`` naming the first value that is not an integer >= 0."""
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise UserError(f"{name} must be an integer >= 0, not {value!r}")


def require_finite(**values: float | None) -> None:
    """``UserError`` naming the first value that is given but not a finite number."""
    for name, value in values.items():
        if value is not None and not math.isfinite(value):
            raise UserError(f"{name} must be a finite number, not {value!r}")
