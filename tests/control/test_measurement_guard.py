"""The guarded measurement path: every entry point converts its input once and raises a
typed error; a rejected sample leaves a controller exactly as it was; the desired
trajectory is held outside its samples."""

import copy
import dataclasses

import numpy as np
import pytest

from armservo.errors import (
    ArmservoError,
    CameraParameterError,
    DecompositionError,
    DegenerateFeaturesError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
)
from armservo.geometry import catadioptric as cat
from armservo.geometry import homography as hg
from armservo.geometry import vanishing as vp
from armservo.geometry.camera import (
    COORDINATE_LIMIT,
    PinholeCamera,
    as_pixels,
    as_scalar,
    validate_intrinsics,
)
from armservo.geometry.rotations import project_to_so3
from armservo.stress.measurement import fuzz_measurement
from armservo.stress.measurement.scenes import fixtures

CONTROLLERS = ["CameraInHandTracker", "CameraToHandTracker", "DaisyChainTracker",
               "CatadioptricTracker", "CalibrationErrorController", "UncalibratedServo"]
ADAPTIVE = ["CameraInHandTracker", "CameraToHandTracker", "CatadioptricTracker",
            "UncalibratedServo"]  # a state that integrates dt
DT = 1e-3


@pytest.fixture(scope="module")
def fx():
    return fixtures()


def pair(fx, name):
    """A fresh controller, its twin (never shown the bad samples) and valid pixels."""
    c, p, _ = fx.controllers[name]
    return copy.deepcopy(c), copy.deepcopy(c), p.copy()


def same(a, b) -> bool:
    def eq(x, y):
        if isinstance(x, dict):
            return x.keys() == y.keys() and all(eq(x[k], y[k]) for k in x)
        return np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)

    return all(eq(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))


def with_value(p, i, j, v):
    q = np.array(p, dtype=float)
    q[i, j] = v
    return q


# --- the conversion: one policy for every pixel entry point -----------------------------------
BAD_PIXELS = {
    "string": lambda p: "abc",
    "strings": lambda p: p.astype(str),
    "ragged": lambda p: [p[0].tolist(), p[1, :1].tolist(), *p[2:].tolist()],
    "complex": lambda p: p + 1j,
    "complex, zero imaginary part": lambda p: p.astype(complex),
    "booleans": lambda p: p > 100.0,
    "objects": lambda p: p.astype(object),
    "None": lambda p: None,
    "one dimension": lambda p: p.ravel(),
    "three dimensions": lambda p: p[None],
    "third column not 1": lambda p: np.hstack((p, np.full((len(p), 1), 2.0))),
    "five columns": lambda p: np.hstack((p, p, p[:, :1])),
    "NaN": lambda p: with_value(p, 1, 0, np.nan),
    "inf": lambda p: with_value(p, 2, 1, np.inf),
    "-inf": lambda p: with_value(p, 0, 1, -np.inf),
    "huge": lambda p: with_value(p, 3, 0, 1e300),
    "beyond the limit": lambda p: with_value(p, 3, 0, 2.0 * COORDINATE_LIMIT),
    "masked point": lambda p: np.ma.masked_array(p, mask=np.arange(p.size).reshape(p.shape)
                                                 // 2 == 1),  # np.asarray drops the mask
}


@pytest.mark.parametrize("bad", sorted(BAD_PIXELS))
def test_every_pixel_entry_point_refuses_malformed_pixels(fx, bad):
    v = fx.values
    p = BAD_PIXELS[bad](v["p"])
    calls = {
        "check_features": lambda: hg.check_features(p),
        "projective_homography": lambda: hg.projective_homography(v["p_star"], p),
        "EuclideanReconstructor": lambda: hg.EuclideanReconstructor(v["A"], p),
        "reconstruct": lambda: copy.deepcopy(v["rec"]).reconstruct(p),
        "normalize": lambda: v["rec"].normalize(p),
        "PinholeCamera.normalize": lambda: v["camera"].normalize(p),
        "PinholeCamera.check_in_image": lambda: v["camera"].check_in_image(p),
        "CatadioptricCamera.lift": lambda: v["catadioptric"].lift(p),
        "estimated_rotation": lambda: vp.estimated_rotation(v["p_v_star"], p, v["A_hat"]),
        "VanishingRotation": lambda: v["vanishing_rotation"](p),
        "normalized_estimates": lambda: vp.normalized_estimates(v["A_hat_inv"], p),
    }
    accepted = []
    for name, call in calls.items():
        try:
            call()
        except InvalidMeasurementError:
            continue
        accepted.append(name)  # any other exception fails the test by itself
    assert accepted == []


@pytest.mark.parametrize("name", CONTROLLERS)
@pytest.mark.parametrize("bad", sorted(BAD_PIXELS))
def test_every_controller_refuses_malformed_pixels_and_is_unchanged(fx, name, bad):
    c, twin, p = pair(fx, name)
    c.update(p, 0.0, DT)
    twin.update(p, 0.0, DT)
    with pytest.raises(InvalidMeasurementError):
        c.update(BAD_PIXELS[bad](p), 0.01, DT)
    assert same(c.update(p, 0.02, DT), twin.update(p, 0.02, DT))


def test_masked_pixels_name_the_masked_points_and_an_empty_mask_is_plain_data(fx):
    p = fx.values["p"]
    mask = np.zeros(p.shape, bool)
    mask[1, 0] = mask[3, :] = True
    with pytest.raises(InvalidMeasurementError, match=r"points \[2, 4\] .* masked"):
        as_pixels(np.ma.masked_array(p, mask=mask))
    with pytest.raises(InvalidMeasurementError, match="masked"):
        as_scalar(np.ma.masked, "t")
    np.testing.assert_array_equal(as_pixels(np.ma.masked_array(p)), p)
    c, twin, _ = pair(fx, "CameraInHandTracker")
    assert same(c.update(np.ma.masked_array(p, mask=False), 0.0, DT), twin.update(p, 0.0, DT))


def test_lists_and_homogeneous_rows_are_the_same_pixels(fx):
    v = fx.values
    p = v["p"]
    h = np.hstack((p, np.ones((len(p), 1))))
    np.testing.assert_array_equal(hg.check_features(h), p)
    np.testing.assert_array_equal(hg.check_features(p.tolist()), p)
    np.testing.assert_array_equal(as_pixels(p.astype(np.int64)), p.astype(np.int64) * 1.0)
    G = hg.projective_homography(v["p_star"], p)
    np.testing.assert_array_equal(hg.projective_homography(v["p_star"].tolist(), h), G)
    for name in CONTROLLERS:
        c, twin, q = pair(fx, name)
        rows = np.hstack((q, np.ones((len(q), 1))))
        assert same(c.update(rows.tolist(), 0.1, DT), twin.update(q, 0.1, DT))


def test_pixel_counts_and_degenerate_pixels(fx):
    v = fx.values
    p = v["p"]
    with pytest.raises(InsufficientFeaturesError):
        hg.check_features(p[:3])
    with pytest.raises(InsufficientFeaturesError):
        hg.projective_homography(p[:3], p[:3])
    with pytest.raises(InvalidMeasurementError):  # four reference points, five current
        copy.deepcopy(v["rec"]).reconstruct(np.vstack((p, [[10.0, 20.0]])))
    dup = p.copy()
    dup[2] = dup[0]
    line = np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0], [5.0, 40.0]])
    for q in (dup, line):
        with pytest.raises(DegenerateFeaturesError):
            hg.check_features(q)
        with pytest.raises(DegenerateFeaturesError):
            hg.projective_homography(v["p_star"], q)
    hg.check_features(p * 1e-300)  # the test is scale-free ...
    with pytest.raises(DegenerateFeaturesError):  # ... the homography overflows: refused
        hg.projective_homography(v["p_star"], p * 1e-300)
    for name in CONTROLLERS:
        c, twin, q = pair(fx, name)
        with pytest.raises(InvalidMeasurementError):  # a row missing
            c.update(q[:-1], 0.0, DT)
        bad = q.copy()
        bad[1] = bad[0]  # rejected late: by the reconstruction, after the conversion
        with pytest.raises(DegenerateFeaturesError):
            c.update(bad, 0.0, DT)
        assert same(c.update(q, 0.0, DT), twin.update(q, 0.0, DT))


# --- t and dt ---------------------------------------------------------------------------------
BAD_TIMES = [np.nan, np.inf, -np.inf, "1.0", None, True, np.array([0.5]), 1j, [0.5]]
BAD_STEPS = [np.nan, np.inf, -np.inf, -DT, 0.0, "0.001", None, True, np.array([DT])]


@pytest.mark.parametrize("name", CONTROLLERS)
def test_bad_t_or_dt_raises_and_leaves_the_controller_unchanged(fx, name):
    c, twin, p = pair(fx, name)
    assert same(c.update(p, 0.0, DT), twin.update(p, 0.0, DT))
    for k, t in enumerate(BAD_TIMES):
        with pytest.raises(InvalidMeasurementError):
            c.update(p, t, DT)
        assert same(c.update(p, 0.01 * k, DT), twin.update(p, 0.01 * k, DT))
    for k, dt in enumerate(BAD_STEPS):
        with pytest.raises(InvalidMeasurementError):
            c.update(p, 0.5, dt)
        assert same(c.update(p, 0.5 + 0.01 * k, DT), twin.update(p, 0.5 + 0.01 * k, DT))
    # numpy scalars and 0-d arrays are numbers
    assert same(c.update(p, np.float32(1.0), np.array(DT)), twin.update(p, 1.0, DT))


@pytest.mark.parametrize("name", ADAPTIVE)
def test_a_huge_dt_that_would_blow_up_an_estimate_is_rejected(fx, name):
    c, twin, p = pair(fx, name)
    c.update(p, 0.0, DT)
    twin.update(p, 0.0, DT)
    with pytest.raises(InvalidMeasurementError, match="estimate"):
        c.update(p, 0.01, 1e300)
    assert same(c.update(p, 0.02, DT), twin.update(p, 0.02, DT))


def test_check_time_and_as_scalar():
    assert as_scalar(np.float32(0.5), "x") == 0.5
    assert as_scalar(np.array(3), "x") == 3.0
    for bad in ("1", True, np.array([1.0]), None, 1j, np.nan):
        with pytest.raises(InvalidMeasurementError):
            as_scalar(bad, "x")
    with pytest.raises(InvalidMeasurementError):
        as_scalar(0.0, "dt", positive=True)


# --- homographies, intrinsics and normals ------------------------------------------------------
def test_decompose_homography_refuses_nan_huge_and_unnormalized_H(fx):
    H, m_ref = fx.values["H"], fx.values["m_ref"]
    sols = hg.decompose_homography(H, m_ref)
    assert len(sols) == 4 and all(np.all(np.isfinite(s.R)) for s in sols)
    for bad in (with_value(H, 1, 1, np.nan), with_value(H, 0, 2, np.inf), H * 1e300,
                np.full((3, 3), 1e200), H[:2], H.astype(complex), "H", [[1, 2, 3]]):
        with pytest.raises(InvalidMeasurementError):
            hg.decompose_homography(bad, m_ref)
    for scale in (1e6, 1e-6, 3.0):  # well formed, but not normalized
        with pytest.raises(DecompositionError, match="normalized"):
            hg.decompose_homography(H * scale, m_ref)
    with pytest.raises(InvalidMeasurementError):
        hg.decompose_homography(H, m_ref[:0])


@pytest.mark.parametrize("prior", [np.zeros(3), [np.nan, 0.0, 1.0], [0.0, 1.0], "n", [1e300] * 3])
def test_a_bad_normal_prior_raises(fx, prior):
    v = fx.values
    with pytest.raises(InvalidMeasurementError):
        hg.decompose_homography(v["H"], v["m_ref"], prior)
    with pytest.raises(InvalidMeasurementError):
        hg.EuclideanReconstructor(v["A"], v["p_star"], prior)
    with pytest.raises(InvalidMeasurementError):
        hg.plane_basis(prior)
    with pytest.raises(InvalidMeasurementError):
        cat.SphereReconstructor(v["catadioptric"], v["c_star"], prior)


@pytest.mark.parametrize("A", [
    [[1e-300, 0.0, 320.0], [0.0, 790.0, 240.0], [0.0, 0.0, 1.0]],  # singular
    [[800.0, 0.0, 320.0], [0.0, 0.0, 240.0], [0.0, 0.0, 1.0]],  # zero focal length
    [[800.0, 0.0, 320.0], [1.0, 790.0, 240.0], [0.0, 0.0, 1.0]],  # not triangular
    [[800.0, 0.0, 320.0], [0.0, 790.0, 240.0], [0.0, 0.0, 2.0]],
    [[800.0, 0.0, np.nan], [0.0, 790.0, 240.0], [0.0, 0.0, 1.0]],
    [[800.0, 0.0], [0.0, 790.0]],
    "A",
    [[800j, 0.0, 320.0], [0.0, 790.0, 240.0], [0.0, 0.0, 1.0]],
])
def test_bad_intrinsics_raise_camera_parameter_errors(fx, A):
    v = fx.values
    with pytest.raises(CameraParameterError):
        validate_intrinsics(A)
    with pytest.raises(CameraParameterError):
        PinholeCamera(A, (640, 480))
    with pytest.raises(CameraParameterError):
        hg.EuclideanReconstructor(A, v["p_star"])
    with pytest.raises(CameraParameterError):
        hg.euclidean_homography(v["G"], A)
    with pytest.raises(CameraParameterError):
        cat.CatadioptricCamera(A, 0.8, (640, 480))


def test_camera_parameters_and_3d_points(fx):
    A = fx.values["A"]
    for res in ((640.5, 480), (0, 480), ("640", "480"), (np.nan, 1), (640,), None):
        with pytest.raises(CameraParameterError):
            PinholeCamera(A, res)
    cam = PinholeCamera(A.tolist(), [640.0, 480.0])
    assert cam.resolution == (640, 480)
    X = fx.values["X"]
    np.testing.assert_array_equal(cam.project(X.tolist(), check_bounds=False),
                                  cam.project(X, check_bounds=False))
    for bad in (with_value(X, 0, 2, np.nan), X[:, :2], X + 1j, "X"):
        with pytest.raises(InvalidMeasurementError):
            cam.project(bad)


def test_any_scale_homographies_refuse_nan_and_malformed_input(fx):
    v = fx.values
    R_hat = v["R_hat"]
    np.testing.assert_allclose(vp.rotation_from_homography(R_hat * 1e50), R_hat, atol=1e-12)
    for bad in (with_value(R_hat, 0, 0, np.nan), R_hat[:2], "H", R_hat * 1e101):
        for fn in (vp.rotation_from_homography, vp.quaternion_estimate, project_to_so3):
            with pytest.raises(InvalidMeasurementError):
                fn(bad)
    with pytest.raises(InvalidMeasurementError):
        cat.normalize_sphere_homography(with_value(v["G_s"], 2, 2, np.inf), v["s_ref"],
                                        v["s_cur"])
    with pytest.raises(InvalidMeasurementError):
        hg.euclidean_homography(with_value(v["G"], 0, 0, np.nan), v["A"])


# --- the held desired trajectory -------------------------------------------------------------
@pytest.mark.parametrize("which", ["desired", "c_desired"])
def test_desired_trajectory_holds_its_ends_with_zero_feedforward(fx, which):
    d = fx.values[which]
    t0, t1 = float(d.times[0]), float(d.times[-1])
    end, start = d.sample(t1), d.sample(t0)
    rate = "p_ed_dot" if which == "desired" else "rho_d_dot"
    rates = {rate, "w_cd"}
    for t in (t1 + 1e-9, t1 + 1.0, 1e3, 1e12):  # strictly past the last knot: held
        s = d.sample(t)
        assert np.all(getattr(s, rate) == 0.0) and np.all(s.w_cd == 0.0)
        for f in dataclasses.fields(s):
            if f.name not in rates:  # the knot itself keeps the spline's rate
                np.testing.assert_array_equal(getattr(s, f.name), getattr(end, f.name))
    assert np.abs(getattr(end, rate)).max() > 0 or np.abs(end.w_cd).max() > 0
    np.testing.assert_allclose(end.p_d, d.images[-1], atol=1e-9)  # the last sample
    for t in (t0 - 1e-9, -1e3):
        s = d.sample(t)
        assert np.all(getattr(s, rate) == 0.0) and np.all(s.w_cd == 0.0)
        np.testing.assert_array_equal(s.p_d, start.p_d)
    np.testing.assert_array_equal(start.p_d, d.images[0])  # the first sample, exactly
    for bad in (np.nan, np.inf, "1", None):
        with pytest.raises(InvalidMeasurementError):
            d.sample(bad)


@pytest.mark.parametrize("name", ["CameraInHandTracker", "CameraToHandTracker",
                                  "CatadioptricTracker", "DaisyChainTracker"])
def test_a_controller_past_the_end_of_the_desired_sequence_holds_its_last_sample(fx, name):
    c, twin, p = pair(fx, name)
    end = float(c.desired.times[-1])
    late = c.update(p, 1e3, DT)
    past_end = twin.update(p, end + 1.0, DT)  # the last knot itself keeps its rate
    assert same(late, past_end)  # the same desired signals: held, no extrapolation
    assert np.all(np.isfinite(late.twist)) and np.abs(late.twist).max() < 1e3


# --- state: changed only by accepted samples ----------------------------------------------------
def test_reconstructors_learn_only_from_accepted_views(fx):
    v = fx.values
    rec = hg.EuclideanReconstructor(v["A"], v["p_star"])
    with pytest.raises(ArmservoError):
        rec.reconstruct(with_value(v["p"], 0, 0, np.nan))
    assert rec.normal is None and rec.previous_R is None
    sph = copy.deepcopy(v["sphere_rec"])
    bad = v["c_p"].copy()
    bad[1] = bad[0]
    with pytest.raises(DegenerateFeaturesError):
        sph.reconstruct(bad)
    assert sph.previous_R is None
    sph.reconstruct(v["c_p"])
    state = sph.state()
    with pytest.raises(DegenerateFeaturesError):
        sph.reconstruct(bad)
    assert sph.normal is state[1] and np.array_equal(sph.previous_R, state[0])


# --- the fuzzer -------------------------------------------------------------------------------
def test_fuzzing_finds_no_untyped_error_no_nan_and_no_poisoning():
    result = fuzz_measurement(600)
    assert result["cases"] == 600
    assert result["untyped_errors"] == 0, result["examples"]
    assert result["nan_outputs"] == 0, result["examples"]
    assert result["poisoned_controllers"] == 0, result["examples"]
    assert fuzz_measurement(50, seed=3) == fuzz_measurement(50, seed=3)
