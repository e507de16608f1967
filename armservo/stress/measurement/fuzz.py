"""The measurement fuzzer's driver: random cases over the entry points and the
controllers, deterministic per seed (see :mod:`armservo.stress.measurement`)."""

from __future__ import annotations

import copy
import warnings

import numpy as np

from armservo.stress.measurement.controllers import ControllerPair, controller_case
from armservo.stress.measurement.entry_points import ENTRY_POINTS
from armservo.stress.measurement.mutations import mutate, mutations_of
from armservo.stress.measurement.outcomes import Counts
from armservo.stress.measurement.scenes import fixtures

__all__ = ["fuzz_measurement"]

_CONTROLLER_SHARE = 0.3  # of the cases: a controller update and its follow-up


def _fuzz(n_cases: int, seed: int) -> Counts:
    fx = fixtures()
    rng = np.random.default_rng(seed)
    counts = Counts()
    pairs = [ControllerPair(name, c, p, depth) for name, (c, p, depth)
             in fx.controllers.items()]
    values = {k: copy.deepcopy(v) for k, v in fx.values.items()}
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        # a silently discarded imaginary part is a finding: it raises, counted untyped
        warnings.simplefilter("error", np.exceptions.ComplexWarning)
        for _ in range(int(n_cases)):
            counts.cases += 1
            if rng.random() < _CONTROLLER_SHARE:
                controller_case(pairs[int(rng.integers(len(pairs)))], counts, rng)
                continue
            entry = ENTRY_POINTS[int(rng.integers(len(ENTRY_POINTS)))]
            args = [values[a] for a in entry.args]
            slots = [k for k, kind in enumerate(entry.kinds) if kind is not None]
            k = slots[int(rng.integers(len(slots)))]
            hows = mutations_of(entry.kinds[k])
            how = hows[int(rng.integers(len(hows)))]
            args[k] = mutate(args[k], entry.kinds[k], how, rng)
            counts.call(f"{entry.name}[{entry.args[k]}={how}]", entry.call, *args)
    return counts


def fuzz_measurement(n_cases: int, seed: int = 0) -> dict:
    """Randomized bad and good inputs into every measurement entry point.

    Parameters
    ----------
    n_cases : int
        Number of cases (one call each, a controller case also its follow-up valid
        samples).
    seed : int
        The cases are a deterministic function of the seed.

    Returns
    -------
    dict
        ``cases``; ``untyped_errors`` (exceptions that are not an
        :class:`~armservo.errors.ArmservoError`); ``nan_outputs`` (returned values with NaN
        or inf, documented sentinels excepted); ``poisoned_controllers`` (a rejected
        sample changed the next valid update); ``examples`` (short descriptions of the
        first failures).
    """
    counts = _fuzz(n_cases, seed)
    return {"cases": counts.cases, "untyped_errors": counts.untyped,
            "nan_outputs": counts.nan, "poisoned_controllers": counts.poisoned,
            "examples": counts.examples}
