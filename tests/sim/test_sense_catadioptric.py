"""The compiled sense of a central catadioptric camera (:func:`armservo.sim.tick.sense_5_17`)
projects as ``CatadioptricCamera.project`` does (1e-12 px) and fails with the status of
the same typed error: a point outside the model's region, beyond the rim, off the sensor.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from armservo import status as st
from armservo.errors import (
    ArmservoError,
    FeaturesOutOfViewError,
    PointsBehindCameraError,
)
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim import tick as K
from armservo.sim.log import SignalLog
from armservo.sim.loop import CompiledTick, log_shapes, measure


def _fast(name: str):
    kwargs = {"robot": "ur5"} if name == "arm-catadioptric" else {}
    built = REGISTRY[name].build(ScenarioOptions(duration=0.1, **kwargs))
    log = SignalLog(2, log_shapes(built.plant, built.controller))
    fast = CompiledTick(built.plant, built.camera, built.controller, log)
    assert fast.sense is K.sense_5_17
    return built, fast, log


def _sense(fast, log, M_body, pts):
    """The compiled sense of tick 0 at the body pose ``M_body``: status, pixels, the
    camera pose and the world points and directions it saw."""
    s = K.sense_5_17(log.buffer, 0, 0.0, fast.lay, M_body, fast.M_cam, pts, fast.cam,
                     fast.p, fast.q, fast.q_lim)
    nb, nw = fast.lay[K._NB], fast.lay[K._NW]
    Mc = M_body @ fast.M_cam if fast.lay[K._ON_BODY] else fast.M_cam
    X = np.vstack((pts[:nb] @ M_body[:3, :3].T + M_body[:3, 3], pts[nb:nb + nw]))
    D = pts[nb + nw:]
    return s, fast.p.copy(), pin.SE3(Mc), X, (D if D.shape[0] else None)


@pytest.mark.parametrize("name", ["ch5-catadioptric", "arm-catadioptric"])
def test_the_compiled_projection_is_the_camera_s(name):
    built, fast, log = _fast(name)
    T_wc, _, _ = built.plant.sense(0.0)
    M0 = built.plant.body_pose().homogeneous.copy()
    rng = np.random.default_rng(5)
    worst, seen = 0.0, 0
    for _ in range(200):
        M = (pin.SE3(M0) * pin.exp6(rng.normal(scale=0.05, size=6))).homogeneous
        s, p, T, X, D = _sense(fast, log, M, fast.pts)
        try:
            want = measure(built.camera, T, X, D)
        except ArmservoError as err:
            assert s != st.OK
            with pytest.raises(type(err)):
                st.raise_for(s)
            continue
        assert s == st.OK
        seen += 1
        worst = max(worst, float(np.abs(p - want).max()))
        np.testing.assert_array_equal(log.buffer[0, log.columns["p"]:][:p.size], p.ravel())
    assert seen > 100
    assert worst <= 1e-12, worst


@pytest.mark.parametrize("where, error", [("behind", PointsBehindCameraError),
                                          ("rim", FeaturesOutOfViewError),
                                          ("sensor", FeaturesOutOfViewError)])
def test_the_compiled_projection_fails_as_the_camera(where, error):
    # ch5's rim lies inside its sensor; the arm's sensor inside its rim
    built, fast, log = _fast("arm-catadioptric" if where == "sensor" else "ch5-catadioptric")
    cam = built.camera
    M = built.plant.body_pose().homogeneous.copy()
    _, _, T, _, _ = _sense(fast, log, M, fast.pts)
    # a world point at an angle off the optical axis (in the camera's x-z plane)
    angle = {"behind": math.pi,
             "rim": 0.5 * (cam.rim_angle + cam.max_angle),
             "sensor": None}[where]
    if angle is None:  # inside the rim, off the rectangle: the sensor's corner direction
        w, h = cam.resolution
        ray = cam.lift(np.array([[w + 50.0, 0.5 * h]]))[0]
        assert ray[2] >= math.cos(cam.rim_angle)
    else:
        ray = np.array([math.sin(angle), 0.0, math.cos(angle)])
    X_world = T.act(2.0 * ray)
    nb = fast.lay[K._NB]
    pts = fast.pts.copy()
    j = nb if fast.lay[K._NW] else 0  # a world point (or the first body point)
    pts[j] = X_world if j == nb else np.linalg.solve(M[:3, :3], X_world - M[:3, 3])
    s, _, T, X, D = _sense(fast, log, M, pts)
    with pytest.raises(error):
        measure(cam, T, X, D)
    with pytest.raises(error):
        st.raise_for(s)
