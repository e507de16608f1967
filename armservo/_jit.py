"""Compilation of armservo's numeric kernels with numba.

Every kernel is ``@kernel``: ``numba.njit(cache=True)``, compiled on its first call and
cached on disk in a user cache folder named by a hash of the sources that define
kernels (:func:`cache_location`; under ``NUMBA_CACHE_DIR`` when set). Numba keys its
cache on the modification time of the file that defines a kernel only, so a kernel would
keep an old copy of a kernel it calls from another file; the hash makes any change to a
kernel module start a fresh cache (a change elsewhere, e.g. to the loop or the runner
that only call kernels, keeps it: kernels call only kernels). The package folder may be
read-only. :func:`preload` compiles or loads a kernel for given argument types without
calling it (a run loads its kernels before its loop). :class:`CompileWatch` times the
compiles of a block of work (cache loads are not compiles) and says once that it is
compiling. ``ARMSERVO_NO_JIT=1`` runs the same functions as plain Python (for debugging
and coverage). Kernels take and return arrays and numbers only; an error is a status code
(:mod:`armservo.status`) that a Python wrapper turns into the typed error.
"""

from __future__ import annotations

import hashlib
import os
import re
import time
from collections.abc import Callable
from pathlib import Path

__all__ = ["kernel", "entry_point", "preload", "JIT_ENABLED", "CompileWatch", "cache_location"]

JIT_ENABLED = os.environ.get("ARMSERVO_NO_JIT", "") not in ("1", "true", "yes")


# "from armservo._jit import ... kernel ..." (parenthesized too): a module that defines kernels
_DEFINES_KERNELS = re.compile(rb"^\s*from armservo\._jit import \(?[\w\s,]*\bkernel\b", re.M)


def _source_hash(root: Path | None = None) -> str:
    """A hash of the kernel modules (those that import :func:`kernel`) and of every
    armservo module they import (their constants are compiled in), transitively, in the
    package folder ``root`` (default this one). A module that only calls kernels (the
    loop, the runner) is not in it."""
    root = Path(__file__).resolve().parent if root is None else Path(root)
    texts = {p: p.read_bytes() for p in root.rglob("*.py")}
    todo = [p for p, t in texts.items() if p.name == "_jit.py" or _DEFINES_KERNELS.search(t)]
    seen: set[Path] = set()
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        for name in re.findall(rb"^\s*(?:from|import) armservo((?:\.\w+)+)", texts[p], re.M):
            parts = name.decode().strip(".").split(".")
            for cand in (root.joinpath(*parts).with_suffix(".py"),
                         root.joinpath(*parts, "__init__.py")):
                if cand in texts:
                    todo.append(cand)
    h = hashlib.sha1()
    for p in sorted(seen):
        h.update(str(p.relative_to(root)).encode())
        h.update(texts[p])
    return h.hexdigest()[:12]


def _cache_root() -> str:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "armservo")


CACHE_DIR = os.path.join(_cache_root(), f"kernels-{_source_hash()}")
"""Where the compiled kernels of this exact source tree are cached."""


def _prune(days: float = 30.0) -> None:
    """Forget the caches of other source trees not written for ``days``."""
    import shutil

    root = Path(CACHE_DIR).parent
    if not root.is_dir():
        return
    old = time.time() - days * 86400.0
    for d in root.glob("kernels-*"):
        try:
            if str(d) != CACHE_DIR and d.stat().st_mtime < old:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass


_prune()

if JIT_ENABLED:
    import warnings

    import numpy as np
    from numba.core import config as _numba_config

    _numba_config.CACHE_DIR = CACHE_DIR  # before any kernel is defined

    from numba import njit as _njit
    from numba.core.errors import NumbaPerformanceWarning

    # '@' on non-contiguous slices: the kernels use mv/mm/dot of linalg3 where it counts
    warnings.simplefilter("ignore", NumbaPerformanceWarning)

    from numba.core.types import unliteral as _unliteral

    def _one_signature_per_type(dispatcher):
        """Calls from other kernels compile for the arguments' plain types: a constant
        ``True`` is a ``bool`` as from Python, not a ``Literal[bool](True)`` that numba
        would compile (and cache) a second specialization of the kernel for."""
        template = dispatcher.get_call_template

        def get_call_template(args, kws):
            return template(tuple(_unliteral(a) for a in args),
                            {k: _unliteral(v) for k, v in kws.items()})

        dispatcher.get_call_template = get_call_template
        return dispatcher

    def kernel(fn=None, **options):
        """``numba.njit(cache=True, ...)`` as a decorator, with or without options."""
        opts = {"cache": True, "nogil": True, **options}
        if fn is None:
            return lambda f: _one_signature_per_type(_njit(**opts)(f))
        return _one_signature_per_type(_njit(**opts)(fn))

    _INT64 = (-(2 ** 63), 2 ** 63)
    _LOADED: dict = {}  # (kernel, argument keys) -> its entry point, once loaded

    def _type_key(a):
        """What numba's ``typeof`` of ``a`` depends on, cheaply: an ndarray's dtype,
        dimensions, layout, writeability and alignment, a Python scalar's type; None for
        anything else (numba's own ``typeof`` decides)."""
        if type(a) is np.ndarray:
            f = a.flags
            return (a.dtype, a.ndim, "C" if f.c_contiguous else "F" if f.f_contiguous
                    else "A", f.writeable, f.aligned)
        if type(a) in (float, bool) or (type(a) is int and _INT64[0] <= a < _INT64[1]):
            return type(a)
        return None

    def _loaded(fn, args):
        """``fn``'s entry point for the types of ``args``, compiled or loaded from the
        disk cache once; later calls with arguments of the same types skip numba's
        ``typeof`` (about 8 us an array) and its dispatcher."""
        key = (fn, *(_type_key(a) for a in args))
        ep = _LOADED.get(key) if None not in key else None
        if ep is None:
            types = tuple(fn.typeof_pyval(a) for a in args)
            fn.compile(types)  # from the disk cache when it can
            ep = fn.overloads[types].entry_point
            if None not in key:
                _LOADED[key] = ep
        return ep

    def preload(fn, *args) -> None:
        """Compile ``fn`` for the types of ``args``, or load it from the disk cache,
        without calling it (nothing is done when it is already loaded)."""
        _loaded(fn, args)

    def entry_point(fn, *args):
        """``fn`` compiled for the types of ``args``, called without numba's type dispatch
        (about 25 ns an argument). Nothing is checked on a call: use it only where every
        call passes arguments of those exact types, dimensions and layouts (C-contiguous
        float64 buffers owned by the caller)."""
        return _loaded(fn, args)

else:  # pragma: no cover - exercised with ARMSERVO_NO_JIT=1

    def preload(fn, *args) -> None:
        """Nothing to compile (``ARMSERVO_NO_JIT=1``)."""

    def entry_point(fn, *args):
        """``fn`` itself (``ARMSERVO_NO_JIT=1``)."""
        return fn

    def kernel(fn=None, **options):
        """No-op stand-in for :func:`numba.njit` (``ARMSERVO_NO_JIT=1``)."""
        if fn is None:
            return lambda f: f
        return fn


def cache_location() -> str:
    """Where the compiled kernels are cached.

    Returns
    -------
    str
        ``<cache>/kernels-<hash of the sources>``, ``<cache>`` being ``NUMBA_CACHE_DIR``
        when set, else ``$XDG_CACHE_HOME/armservo`` or ``~/.cache/armservo``.
    """
    return CACHE_DIR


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
                self.announce("compiling armservo's kernels not in the cache yet (kept for "
                              f"later runs in {cache_location()}) ...")
            self._t0 = time.perf_counter()

    def _end(self) -> None:
        self._depth -= 1
        if self._depth == 0:
            self.seconds += time.perf_counter() - self._t0
            self.count += 1
