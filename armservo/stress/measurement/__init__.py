"""Fuzzing of the measurement path: randomized bad and good inputs into every public entry
point of :mod:`armservo.geometry` and :mod:`armservo.control` that takes pixels, points, a
homography, intrinsics, a normal, ``t`` or ``dt``.

Each case calls one entry point with one argument replaced by a mutation of a valid value
(a list, a string, a ragged list, complex or boolean numbers, a wrong shape, NaN or inf at
a random position, huge or tiny values, duplicate, collinear or mirrored points, a
singular or non-triangular ``A``, a zero normal, NaN, inf, negative ``t`` or ``dt``, times
far outside the desired sequence, ...) and classifies what happens:

- an exception that is not an :class:`~armservo.errors.ArmservoError` is *untyped*;
- a returned array (or number) with NaN or inf is a *NaN output* (documented NaN
  sentinels excepted: the normal of a pure rotation, ``z_hat`` of the laws without a
  depth estimate);
- a controller that rejected a sample and then answers the next valid sample differently
  from its twin, which never saw the bad sample, is *poisoned* (bit-identical outputs are
  required).

The fixtures are synthetic scenes built from :mod:`armservo.geometry` and
:mod:`armservo.control` only (no simulator). Everything is deterministic per seed.

Modules: :mod:`~.scenes` (the synthetic scenes and valid values), :mod:`~.entry_points`
(what is called), :mod:`~.mutations` (how an argument is spoiled), :mod:`~.controllers`
(the controller cases and their twins), :mod:`~.outcomes` (the classification) and
:mod:`~.fuzz` (the driver).
"""

from armservo.stress.measurement.entry_points import ENTRY_POINTS
from armservo.stress.measurement.fuzz import fuzz_measurement

__all__ = ["fuzz_measurement", "ENTRY_POINTS"]
