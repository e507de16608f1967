"""Compiled kernels: compile time watched and announced once, disk cache reused."""

import json
import subprocess
import sys

import numba
import numpy as np

from armservo._jit import JIT_ENABLED, CompileWatch, cache_location, kernel


def test_the_watch_announces_once_and_times_only_real_compiles():
    said = []

    @numba.njit  # a fresh function: a real compile, no cache
    def f(x):
        return x * 2.0

    @numba.njit
    def g(x):
        return f(x) + 1.0  # compiles f inside g: one outermost compile

    with CompileWatch(said.append) as w:
        assert g(1.0) == 3.0
        n, secs = w.count, w.seconds
        assert g(2.0) == 5.0  # compiled already: nothing new
    assert n == 1 and w.count == 1 and w.seconds == secs > 0.0
    assert len(said) == 1 and "compiling" in said[0] and cache_location() in said[0]
    with CompileWatch(said.append) as w2:
        f(np.zeros(3))  # a new signature of f
    assert w2.count == 1 and len(said) == 2


def test_a_constant_argument_from_a_kernel_compiles_no_second_specialization():
    """numba compiles a kernel called from another with a constant True for
    Literal[bool](True), beside the bool that Python calls give; armservo's kernels
    compile once for both (a cold start compiled 12 such twins)."""
    if not JIT_ENABLED:
        return

    def inner_py(x, flag):
        return x + 1.0 if flag else x

    def outer_py(x):
        return inner(x, True) + inner(x, False)

    for make in (numba.njit, kernel(cache=False)):
        inner = make(inner_py)
        outer = make(outer_py)
        assert inner(1.0, True) == 2.0  # from Python: (float64, bool)
        assert outer(1.0) == 3.0
        n = len(inner.signatures)
        if make is numba.njit:
            assert n >= 2, inner.signatures  # what plain numba does
        else:
            assert n == 1, inner.signatures


def test_a_cached_run_compiles_nothing_and_says_nothing(tmp_path):
    cmd = [sys.executable, "-m", "armservo.cli", "run", "ch3-tracking", "--headless",
           "--no-replay", "--quiet", "--duration", "0.05"]
    first = subprocess.run([*cmd, "--out", str(tmp_path / "a")], capture_output=True,
                           text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    s1 = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s1["compile_s"] >= 0.0
    assert first.stderr.count("compiling armservo's kernels") == (1 if s1["compile_s"] else 0)
    second = subprocess.run([*cmd, "--out", str(tmp_path / "b")], capture_output=True,
                            text=True, timeout=600)
    s2 = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert s2["compile_s"] == 0.0 and "compiling" not in second.stderr


def test_entry_points_are_those_of_numba_typeof_for_every_layout():
    """The cached entry point of a kernel (no typeof on a second call) is the overload
    numba's own typeof picks: C, F and any-layout arrays, read-only ones, other dtypes and
    scalars each get theirs; an argument it cannot key (a tuple) takes numba's path."""
    if not JIT_ENABLED:
        return
    from armservo._jit import entry_point, preload

    @kernel(cache=False)
    def total(a, b):
        return len(a) + b

    def frozen():
        a = np.arange(12.0).reshape(3, 4)
        a.flags.writeable = False
        return a

    cases = [lambda: np.arange(12.0).reshape(3, 4),
             lambda: np.asfortranarray(np.arange(12.0).reshape(3, 4)),
             lambda: np.arange(12.0).reshape(3, 4)[:, ::2], frozen,
             lambda: np.arange(12.0, dtype=np.float32).reshape(3, 4),
             lambda: np.arange(12).reshape(3, 4)]
    for make in cases:
        for b in (1.5, 2, True):
            a = make()
            ep = entry_point(total, a, b)
            assert ep is entry_point(total, make(), b)  # another array of the same type
            assert ep is total.overloads[(numba.typeof(a), numba.typeof(b))].entry_point
            assert ep(a, b) == len(a) + b
    assert len(total.overloads) == len(cases) * 3
    preload(total, (1.0, 2.0), 1.0)  # a tuple: numba's typeof
    assert len(total.overloads) == len(cases) * 3 + 1
