"""SIGINT and SIGTERM during a run: stop cleanly, lose nothing.

The first signal asks the loop to stop after the tick it is in (the arm stops, the folder
is written, the summary says ``"interrupted"``); outside the loop it raises
:class:`~armservo.errors.RunInterrupted` where the program is. A second signal aborts at
once (exit status 128 + signal), after a last word to ``on_abort``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable

from armservo.errors import RunInterrupted

__all__ = ["Interrupts", "exit_status"]

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_status(signum: int) -> int:
    """The shell's exit status of a process ended by ``signum`` (130, 143)."""
    return 128 + int(signum)


class Interrupts:
    """Handle SIGINT and SIGTERM inside a ``with`` block (main thread only; elsewhere
    the block runs with the handlers it has).

    Parameters
    ----------
    on_abort : callable, optional
        ``on_abort(signum)`` just before a second signal ends the process.

    Attributes
    ----------
    signum : int or None
        The first signal received.
    in_loop : bool
        Set while the control loop runs: the signal is then only recorded, and the loop
        polls :meth:`pending` between blocks of ticks.
    """

    def __init__(self, on_abort: Callable[[int], None] | None = None) -> None:
        self.on_abort = on_abort
        self.signum: int | None = None
        self.in_loop = False
        self._old: dict = {}

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old.clear()

    def pending(self) -> int | None:
        """The signal received so far, if any."""
        return self.signum

    def _handle(self, signum: int, frame) -> None:
        if self.signum is not None:  # the second one: abort now
            if self.on_abort is not None:
                with contextlib.suppress(Exception):
                    self.on_abort(signum)
            os._exit(exit_status(signum))
        self.signum = signum
        if not self.in_loop:
            raise RunInterrupted(signum)
