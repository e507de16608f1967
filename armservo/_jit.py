"""Compilation of armservo's numeric kernels with numba.

Every kernel is ``@kernel``: ``numba.njit(cache=True)``, compiled on its first call and
cached on disk: beside the sources, or in numba's user cache folder when the package
folder is read-only, or in ``NUMBA_CACHE_DIR`` when set (:func:`cache_location`).
:class:`CompileWatch` times the compiles of a block of work (cache loads are not
compiles) and says once that it is compiling. ``ARMSERVO_NO_JIT=1`` runs the same
functions as plain Python (for debugging and coverage). Kernels take and return arrays
and numbers only; an error is a status code (:mod:`armservo.status`) that a Python
wrapper turns into the typed error.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

__all__ = ["kernel", "entry_point", "JIT_ENABLED", "CompileWatch", "cache_location"]

JIT_ENABLED = os.environ.get("ARMSERVO_NO_JIT", "") not in ("1", "true", "yes")

if JIT_ENABLED:
    import warnings

    from numba import njit as _njit
    from numba.core.errors import NumbaPerformanceWarning

    # '@' on non-contiguous slices: the kernels use mv/mm/dot of linalg3 where it counts
    warnings.simplefilter("ignore", NumbaPerformanceWarning)

    def kernel(fn=None, **options):
        """``numba.njit(cache=True, ...)`` as a decorator, with or without options."""
        opts = {"cache": True, "nogil": True, **options}
        if fn is None:
            return lambda f: _njit(**opts)(f)
        return _njit(**opts)(fn)

    def entry_point(fn, *args):
        """``fn`` compiled for the types of ``args``, called without numba's type dispatch
        (about 25 ns an argument). Nothing is checked on a call: use it only where every
        call passes arguments of those exact types, dimensions and layouts (C-contiguous
        float64 buffers owned by the caller)."""
        from numba import typeof

        types = tuple(typeof(a) for a in args)
        fn.compile(types)  # from the disk cache when it can
        return fn.overloads[types].entry_point

else:  # pragma: no cover - exercised with ARMSERVO_NO_JIT=1

    def entry_point(fn, *args):
        """``fn`` itself (``ARMSERVO_NO_JIT=1``)."""
        return fn

    def kernel(fn=None, **options):
        """No-op stand-in for :func:`numba.njit` (``ARMSERVO_NO_JIT=1``)."""
        if fn is None:
            return lambda f: f
        return fn


def cache_location() -> str:
    """Where the compiled kernels are cached, as numba chooses it.

    Returns
    -------
    str
        ``NUMBA_CACHE_DIR`` when set; else the ``__pycache__`` folders beside the sources
        when the package folder is writable; else numba's user cache folder.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    pkg = os.path.dirname(os.path.abspath(__file__))
    if os.access(pkg, os.W_OK):
        return os.path.join(pkg, "*", "__pycache__")
    from numba.misc.appdirs import AppDirs

    return AppDirs(appname="numba", appauthor=False).user_cache_dir


class CompileWatch:
    """Time numba's compiles inside a ``with`` block; announce the first one.

    Parameters
    ----------
    announce : callable, optional
        ``announce(message)`` once, when the first kernel starts compiling (not on cache
        loads).

    Attributes
    ----------
    seconds : float
        Wall time spent compiling (outermost compiles only).
    count : int
        Kernels compiled (outermost).
    """

    def __init__(self, announce: Callable[[str], None] | None = None) -> None:
        self.announce = announce
        self.seconds = 0.0
        self.count = 0
        self._depth = 0
        self._t0 = 0.0
        self._listener = None

    def __enter__(self) -> CompileWatch:
        if JIT_ENABLED:
            from numba.core import event

            watch = self

            class _Listener(event.Listener):
                def on_start(self, ev):
                    watch._start()

                def on_end(self, ev):
                    watch._end()

            self._listener = _Listener()
            event.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc) -> None:
        if self._listener is not None:
            from numba.core import event

            event.unregister("numba:compile", self._listener)
            self._listener = None

    def _start(self) -> None:
        self._depth += 1
        if self._depth == 1:
            if self.count == 0 and self.announce is not None:
                self.announce("compiling armservo's kernels (first run; cached for the next"
                              f" ones in {cache_location()}) ...")
            self._t0 = time.perf_counter()

    def _end(self) -> None:
        self._depth -= 1
        if self._depth == 0:
            self.seconds += time.perf_counter() - self._t0
            self.count += 1
