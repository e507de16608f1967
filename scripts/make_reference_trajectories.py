"""Record reference trajectories of every scenario, for the equivalence test.

Runs each scenario at its default duration (arm scenarios on the UR5) and keeps the
pixels of every 50th tick in ``tests/data/reference_trajectories.npz``. The test
``tests/test_equivalence.py`` reruns them and compares to 1e-9 px. Regenerate only on
purpose (a change of a scenario's definition), from a tagged commit::

    git checkout issue7-reference && python scripts/make_reference_trajectories.py

``python scripts/make_reference_trajectories.py NAME ...`` records only those scenarios
again and keeps the others' references as they are.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from armservo.runner import run_built
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.record import load_signals

STRIDE = 50
OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "reference_trajectories.npz"


def record(name: str) -> np.ndarray:
    """Pixels of every ``STRIDE``-th tick of one default run."""
    kind = REGISTRY[name].kind
    built = REGISTRY[name].build(ScenarioOptions(robot="ur5" if kind == "arm" else None))
    out = Path("/tmp") / "armservo-reference" / name
    run_built(built, out=out, replay=False, progress=False)
    return load_signals(out)["p"][::STRIDE]


def main(argv: list[str] | None = None) -> int:
    names = sys.argv[1:] if argv is None else argv
    unknown = sorted(set(names) - set(REGISTRY))
    if unknown:
        print(f"unknown scenarios: {unknown}", file=sys.stderr)
        return 2
    data = {}
    if names:  # the others as they were
        with np.load(OUT) as old:
            data = {k: old[k] for k in old.files if k != "stride"}
    for name in names or sorted(REGISTRY):
        data[name] = record(name)
        print(f"{name}: {data[name].shape}", flush=True)
    np.savez_compressed(OUT, stride=STRIDE, **data)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
