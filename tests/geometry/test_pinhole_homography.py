"""Pinhole camera (2-6)/(2-7) and homography estimation, decomposition and selection (2-4)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from armservo.errors import (
    CameraParameterError,
    DecompositionError,
    DegenerateFeaturesError,
    FeaturesOutOfViewError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.camera import PinholeCamera, intrinsics_from_angles
from armservo.geometry.homography import (
    EuclideanReconstructor,
    check_features,
    decompose_homography,
    estimate_reference_normal,
    euclidean_homography,
    projective_homography,
)

A_SKEW = intrinsics_from_angles(800.0, 780.0, np.radians(88.0), 330.0, 250.0)


def _scene(seed, n_points=4):
    """A random plane seen from a reference and a current camera (both in front)."""
    rng = np.random.default_rng(seed)
    R_star = Rotation.from_rotvec(rng.normal(size=3) * 0.3).as_matrix()
    pts = np.c_[rng.uniform(-0.2, 0.2, size=(n_points, 2)), np.zeros(n_points)]
    pts[:4, :2] = [[0.15, 0.1], [0.12, -0.14], [-0.13, -0.11], [-0.1, 0.16]]
    m_star = pts @ R_star.T + np.array([0.05, -0.03, 1.5])  # F* coordinates
    while True:  # a current view that sees the points (all in front of the camera)
        R = Rotation.from_rotvec(rng.normal(size=3) * 0.4).as_matrix()  # F* relative to F
        x_f = rng.normal(size=3) * 0.2
        m = m_star @ R.T + x_f
        if m[:, 2].min() > 0.2:
            break
    n_star = R_star @ np.array([0.0, 0.0, -1.0])
    d_star = n_star @ m_star[0]
    if d_star < 0:
        n_star, d_star = -n_star, -d_star
    return m_star, m, R, x_f, n_star, d_star


def test_projection_and_normalization_round_trip_with_skew():
    cam = PinholeCamera(A_SKEW, (640, 480))
    pts = np.array([[0.1, -0.05, 1.0], [-0.2, 0.1, 2.0], [0.0, 0.0, 0.5]])
    uv = cam.project(pts)
    np.testing.assert_allclose(uv, (pts @ A_SKEW.T)[:, :2] / pts[:, 2:], atol=1e-12)
    np.testing.assert_allclose(cam.normalize(uv), pts / pts[:, 2:], atol=1e-14)
    assert A_SKEW[0, 1] != 0.0


def test_points_behind_camera_and_out_of_view_raise():
    cam = PinholeCamera(A_SKEW, (640, 480))
    with pytest.raises(PointsBehindCameraError, match=r"\[2\]"):
        cam.project(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    with pytest.raises(FeaturesOutOfViewError, match=r"\[2\]"):
        cam.project(np.array([[0.0, 0.0, 1.0], [5.0, 0.0, 1.0]]))
    with pytest.raises(InvalidMeasurementError):
        cam.project(np.array([[np.nan, 0.0, 1.0]]))
    assert cam.project(np.array([[5.0, 0.0, 1.0]]), check_bounds=False)[0, 0] > 640


@pytest.mark.parametrize(
    "A",
    [
        [[800, 0, 320], [1, 800, 240], [0, 0, 1]],  # not upper triangular
        [[-800, 0, 320], [0, 800, 240], [0, 0, 1]],  # negative focal
        [[800, 0, 320], [0, 0, 240], [0, 0, 1]],  # zero focal
        [[800, 0, 320], [0, 800, 240], [0, 0, 2]],  # A33 != 1
        [[800, 0], [0, 800]],
    ],
)
def test_bad_intrinsics_raise(A):
    with pytest.raises(CameraParameterError):
        PinholeCamera(np.array(A, float), (640, 480))


@pytest.mark.parametrize("seed", range(20))
def test_decomposition_recovers_R_n_alpha_and_selects_the_true_solution(seed):
    m_star, m, R, x_f, n_star, d_star = _scene(seed)
    p_star = (m_star / m_star[:, 2:]) @ A_SKEW.T
    p = (m / m[:, 2:]) @ A_SKEW.T
    G = projective_homography(p_star[:, :2], p[:, :2])
    rec = EuclideanReconstructor(A_SKEW, p_star[:, :2], normal=n_star)
    H = euclidean_homography(G, A_SKEW, m_ref=rec.m_ref)
    np.testing.assert_allclose(H, R + np.outer(x_f / d_star, n_star), atol=1e-9)
    cands = decompose_homography(H, rec.m_ref)
    assert len(cands) == 4
    for c in cands:  # every candidate reproduces H
        np.testing.assert_allclose(c.R + np.outer(c.t, c.n), H, atol=1e-9)
    true = [c for c in cands if np.abs(c.R - R).max() < 1e-9 and np.abs(c.n - n_star).max() < 1e-9]
    assert len(true) == 1 and true[0].visible
    assert 1 <= sum(c.visible for c in cands) <= 2
    r = rec.reconstruct(p[:, :2])
    assert np.abs(r.R - R).max() < 1e-9
    assert np.abs(r.n - n_star).max() < 1e-9
    assert np.abs(r.t - x_f / d_star).max() < 1e-9
    assert np.abs(r.alpha - m_star[:, 2] / m[:, 2]).max() < 1e-9


def test_normal_from_several_views_and_more_than_four_points():
    m_star, m, R, x_f, n_star, _ = _scene(7, n_points=9)
    p_star = ((m_star / m_star[:, 2:]) @ A_SKEW.T)[:, :2]
    views = []
    for seed in (8, 9, 10):
        rng = np.random.default_rng(seed)
        Rk = Rotation.from_rotvec(rng.normal(size=3) * 0.3).as_matrix()
        mk = m_star @ Rk.T + rng.normal(size=3) * 0.2
        views.append(((mk / mk[:, 2:]) @ A_SKEW.T)[:, :2])
    n = estimate_reference_normal(A_SKEW, p_star, views)
    assert np.abs(n - n_star).max() < 1e-8
    rec = EuclideanReconstructor(A_SKEW, p_star, n)  # 9 points: normalized DLT
    r = rec.reconstruct(((m / m[:, 2:]) @ A_SKEW.T)[:, :2])
    assert np.abs(r.R - R).max() < 1e-8


def test_ambiguity_without_prior_is_an_error_not_a_guess():
    m_star, m, *_ = _scene(3)
    p_star = ((m_star / m_star[:, 2:]) @ A_SKEW.T)[:, :2]
    rec = EuclideanReconstructor(A_SKEW, p_star)
    with pytest.raises(DecompositionError, match="normal prior"):
        rec.reconstruct(((m / m[:, 2:]) @ A_SKEW.T)[:, :2])
    with pytest.raises(DecompositionError):
        estimate_reference_normal(A_SKEW, p_star, [((m / m[:, 2:]) @ A_SKEW.T)[:, :2]])


def test_pure_rotation_keeps_the_prior_normal():
    m_star, _, R, _, n_star, _ = _scene(4)
    p_star = ((m_star / m_star[:, 2:]) @ A_SKEW.T)[:, :2]
    m = m_star @ R.T
    rec = EuclideanReconstructor(A_SKEW, p_star, n_star)
    r = rec.reconstruct(((m / m[:, 2:]) @ A_SKEW.T)[:, :2])
    assert np.abs(r.R - R).max() < 1e-9
    assert np.linalg.norm(r.t) < 1e-9


SQUARE = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]])


@pytest.mark.parametrize(
    "bad, error",
    [
        (SQUARE[:3], InsufficientFeaturesError),
        (np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0], [0.0, 100.0]]), DegenerateFeaturesError),
        (np.array([[0.0, 0.0], [0.0, 0.0], [100.0, 100.0], [0.0, 100.0]]), DegenerateFeaturesError),
        (
            np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, 4.0]]),
            DegenerateFeaturesError,
        ),
        (
            np.array([[np.nan, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]]),
            InvalidMeasurementError,
        ),
        (
            np.array([[np.inf, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]]),
            InvalidMeasurementError,
        ),
        (np.zeros((4, 5)), InvalidMeasurementError),
    ],
)
def test_degenerate_input_raises_typed_errors(bad, error):
    with pytest.raises(error):
        check_features(bad)
    with pytest.raises(error):
        projective_homography(
            SQUARE[: len(bad)] if len(bad) <= 4 else np.r_[SQUARE, [[50, 20]]], bad
        )
    rec = EuclideanReconstructor(
        np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]]), SQUARE + 200
    )
    with pytest.raises(error):
        rec.reconstruct(bad)


def test_mismatched_point_counts_raise():
    with pytest.raises(InvalidMeasurementError):
        projective_homography(SQUARE, np.r_[SQUARE, [[50.0, 20.0]]])


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_reconstruction_exact_on_random_scenes(seed):
    m_star, m, R, x_f, n_star, d_star = _scene(seed)
    p_star = ((m_star / m_star[:, 2:]) @ A_SKEW.T)[:, :2]
    r = EuclideanReconstructor(A_SKEW, p_star, n_star).reconstruct(
        ((m / m[:, 2:]) @ A_SKEW.T)[:, :2]
    )
    assert np.abs(r.R - R).max() < 1e-8
    assert np.abs(r.alpha - m_star[:, 2] / m[:, 2]).max() < 1e-8


def test_nan_anywhere_in_the_points_is_an_error():
    cam = PinholeCamera(A_SKEW, (640, 480))
    for k in range(3):
        pts = np.array([[0.0, 0.0, 1.0], [0.01, 0.0, 1.0], [0.0, 0.01, 1.0]])
        pts[k, 0] = np.nan
        with pytest.raises(InvalidMeasurementError):
            cam.project(pts)
        pts[k, 0], pts[k, 2] = 0.0, np.nan
        with pytest.raises(InvalidMeasurementError):
            cam.project(pts)
