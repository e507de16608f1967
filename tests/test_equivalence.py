"""Every scenario's trajectory matches the reference recorded before the compiled tick.

The reference (``tests/data/reference_trajectories.npz``, every 50th tick of each
scenario at its default duration, arm scenarios on the UR5) was recorded by
``scripts/make_reference_trajectories.py`` at the tag ``issue7-reference``, and recorded
again after the first knot's rate was fixed (issue 17: the first tick now has its
feedforward; ch3-tracking moved by up to 0.98 px at t = 0.1 s, ch3-eye-to-hand 1.35 px,
ch5-catadioptric 0.05 px, the arm scenarios below 4e-7 px, the regulation ones not at all).
``rotation-180`` alone was recorded again with the resolver's closed form (issue 19): its
turn of exactly pi about the optical axis has q0 = 0 at the start, so the direction of
the turn is decided by the last bits of the start pose that the IK solves (the closed
form and daqp differ there by about 1e-13), and it turned the other way.
"""

from pathlib import Path

import numpy as np
import pytest

from armservo.scenarios import REGISTRY

DATA = np.load(Path(__file__).with_name("data") / "reference_trajectories.npz")


# the test-bed scenarios (30 s of rendered frames each) are checked by
# tests/scenarios/test_experiment.py
LATER = {"ch3-experiment", "ch3-experiment-regulation"}
# arm-occluded's camera is the 3-D render (MuJoCo through EGL's software rasterizer): its
# pixels are not bit-reproducible across CPUs; tests/scenarios/test_camera_model.py
# checks its run against its own geometry instead
RENDERED_3D = {"arm-occluded"}


def test_every_scenario_has_a_reference():
    assert set(REGISTRY) - RENDERED_3D <= set(DATA.files)


@pytest.mark.parametrize("name", sorted(set(REGISTRY) - LATER - RENDERED_3D))
def test_trajectory_matches_the_reference_to_1e_9_px(run_once, name):
    # the references are the kinematic setting: no acceleration or jerk limits (issue 20)
    kwargs = {"robot": "ur5", "dynamics_limits": False} if REGISTRY[name].kind == "arm" \
        else {}
    p = run_once(name, **kwargs).log["p"][:: int(DATA["stride"])]
    ref = DATA[name]
    assert p.shape == ref.shape
    assert np.abs(p - ref).max() <= 1e-9
