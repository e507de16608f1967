"""SIGINT and SIGTERM during a run: stop cleanly, lose nothing.

Two modes. While a run folder exists (:attr:`Interrupts.in_loop` set by the runner, from
the folder's creation to the final summary) the first signal is only recorded: the loop
stops the arm after the tick it is in, the post-processing stops at its next step, and
the summary says ``"interrupted"``. Otherwise (start-up, imports, teaching: nothing
written yet) it raises :class:`~armservo.errors.RunInterrupted` where the program is, and
the command exits 128 + signal with one line. A second signal aborts at once (exit status
128 + signal), after a last word to ``on_abort``.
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
        Set while a run folder exists (the loop, the post-processing): the signal is
        then only recorded, and the loop and the post-processing poll :meth:`pending`.
    """

    def __init__(self, on_abort: Callable[[int], None] | None = None) -> None:
        self.on_abort = on_abort
        self.signum: int | None = None
        self.in_loop = False
        self._old: dict = {}

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._old[s] = old = signal.signal(s, self._handle)
                outer = getattr(old, "__self__", None)
                if isinstance(outer, Interrupts) and self.signum is None:
                    self.signum = outer.signum  # one a library swallowed: still ours
        return self

    def __exit__(self, *exc) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old.clear()

    def pending(self) -> int | None:
        """The signal received so far, if any."""
        return self.signum

    def check(self) -> None:
        """Raise :class:`~armservo.errors.RunInterrupted` for a signal received outside
        the loop whose exception some library caught (a bare ``except``), so that no
        signal is lost before the folder exists.

        Raises
        ------
        RunInterrupted
            A signal is pending and no run folder exists yet.
        """
        if self.signum is not None and not self.in_loop:
            raise RunInterrupted(self.signum)

    def _handle(self, signum: int, frame) -> None:
        if self.signum is not None:  # the second one: abort now
            if self.on_abort is not None:
                with contextlib.suppress(Exception):
                    self.on_abort(signum)
            os._exit(exit_status(signum))
        self.signum = signum
        if not self.in_loop:
            raise RunInterrupted(signum)
