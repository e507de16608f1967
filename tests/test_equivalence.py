"""Every scenario's trajectory matches the reference recorded before the compiled tick.

The reference (``tests/data/reference_trajectories.npz``, every 50th tick of each
scenario at its default duration, arm scenarios on the UR5) was recorded by
``scripts/make_reference_trajectories.py`` at the tag ``issue7-reference``.
"""

from pathlib import Path

import numpy as np
import pytest

from armservo.scenarios import REGISTRY

DATA = np.load(Path(__file__).with_name("data") / "reference_trajectories.npz")


# scenarios added after the reference (issue 10's arm-obstacle has no pre-compiled twin;
# issue 12's failure cases are checked by tests/test_baselines.py)
LATER = {"arm-obstacle", "ch3-experiment", "ch3-experiment-regulation", "rotation-180",
         "large-rotation-offaxis"}


def test_every_earlier_scenario_has_a_reference():
    assert set(REGISTRY) - set(DATA.files) == LATER


@pytest.mark.parametrize("name", sorted(set(REGISTRY) - LATER))
def test_trajectory_matches_the_reference_to_1e_9_px(run_once, name):
    kwargs = {"robot": "ur5"} if REGISTRY[name].kind == "arm" else {}
    p = run_once(name, **kwargs).log["p"][:: int(DATA["stride"])]
    ref = DATA[name]
    assert p.shape == ref.shape
    assert np.abs(p - ref).max() <= 1e-9
