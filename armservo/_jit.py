"""Compilation of armservo's numeric kernels with numba.

Every kernel is ``@kernel``: ``numba.njit(cache=True)``, compiled on its first call and
cached on disk (numba falls back on a user cache folder when the package folder is
read-only). ``ARMSERVO_NO_JIT=1`` runs the same functions as plain Python (for
debugging and coverage). Kernels take and return arrays and numbers only; an error
is a status code (:mod:`armservo.status`) that a Python wrapper turns into the typed
error.
"""

from __future__ import annotations

import os

__all__ = ["kernel", "entry_point", "JIT_ENABLED"]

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
