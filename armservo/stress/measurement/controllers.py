"""The controllers under the measurement fuzzer: a bad sample into ``update``, then valid
samples that must match, bit for bit, those of a twin that never saw the bad one."""

from __future__ import annotations

import copy

import numpy as np

from armservo.errors import ArmservoError
from armservo.stress.measurement.mutations import mutate, mutations_of
from armservo.stress.measurement.outcomes import Counts, same_output, servo_non_finite

__all__ = ["ControllerPair", "controller_case"]

_RESET_EVERY = 200  # valid updates of a controller before it is rebuilt (no drift)


class ControllerPair:
    """A controller and its twin, kept in lockstep on the accepted samples."""

    def __init__(self, name: str, pristine, p: np.ndarray, has_depth: bool):
        self.name, self.pristine, self.p, self.has_depth = name, pristine, p, has_depth
        self.k = 0
        self.rebuild()

    def rebuild(self) -> None:
        self.ctrl = copy.deepcopy(self.pristine)
        self.twin = copy.deepcopy(self.pristine)
        self.valid_updates = 0

    def next_time(self) -> float:
        self.k += 1
        return 0.01 * (self.k % 290)  # inside the desired span [0, 3] s

    def check(self, out) -> str | None:
        return servo_non_finite(out, self.has_depth)


def controller_case(pair: ControllerPair, counts: Counts, rng: np.random.Generator) -> None:
    slot = int(rng.integers(4))  # 0: pixels, 1: t, 2: dt, 3: a valid sample
    t, dt = pair.next_time(), 1e-3
    args = [pair.p.copy(), t, dt]
    what = f"{pair.name}.update"
    if slot < 3:
        kind = ("pixels", "time", "dt")[slot]
        hows = mutations_of(kind)
        how = hows[int(rng.integers(len(hows)))]
        args[slot] = mutate(args[slot], kind, how, rng)
        what = f"{what}[{('p', 't', 'dt')[slot]}={how}]"
    ok, _ = counts.call(what, pair.ctrl.update, *args, check=pair.check)
    if ok:  # accepted: the twin sees it too
        try:
            pair.twin.update(*args)
        except Exception as exc:  # noqa: BLE001 - a twin that disagrees is a finding
            counts.poisoned += 1
            counts.example(what, f"the twin rejected an accepted sample: {exc}")
            pair.rebuild()
            return
    # the next valid samples: bit-identical to the twin's
    for _ in range(1 if ok else 2):
        t_next = pair.next_time()
        ok_c, out_c = counts.call(f"{pair.name}.update[valid after {what}]", pair.ctrl.update,
                                  pair.p, t_next, dt, check=pair.check)
        try:
            out_t = pair.twin.update(pair.p, t_next, dt)
        except ArmservoError:
            out_t = None
        if (out_c is None) != (out_t is None) or (out_c is not None
                                                 and not same_output(out_c, out_t)):
            counts.poisoned += 1
            counts.example(what, "the next valid update differs from the twin's")
            pair.rebuild()
            return
        pair.valid_updates += 1
    if pair.valid_updates >= _RESET_EVERY:
        pair.rebuild()

