"""Position-based visual servoing (PBVS) on the pose from the known patch: the baseline.

Each image gives the target's pose in the camera, ``(R_co, t_co)``, from the known
patch (:mod:`armservo.geometry.planar_pose`); each desired image gives ``(R_do, t_do)``.
The pose of the camera F in the desired camera F_d is ``E = (R_E, t_E)`` with
``R_E = R_do R_co^T``, ``t_E = t_do - R_E t_co``, and ``theta u`` is the rotation vector of
``R_E``. The regulation laws (Chaumette and Hutchinson 2006, Section V), with
``e_dot = -lambda e``::

    camera frame:  v = -lambda R_E^T t_E,                      w = -lambda theta u
    target frame:  v = -lambda ((t_do - t_co) + [t_co]x theta u), w = -lambda theta u

For tracking, the desired camera's own twist ``xi_d = (v_d, w_d)`` (in F_d) is added,
moved into F: ``xi = xi_fb + Ad(E^-1) xi_d``, with, from the fitted desired poses
(the target at rest)::

    R_do_dot = -[w_d]x R_do  (w_d by (3-14)),    v_d = -t_do_dot - w_d x t_do

With the feedforward, ``E`` moves as if the desired camera stood still, so the
regulation law's convergence carries over.
"""

from __future__ import annotations

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo.control.base import KernelController, positive_scalars
from armservo.control.desired import continuous_quaternions, desired_rotation_3_14
from armservo.control.spline import SmoothSignal, sample_cubic
from armservo.errors import ConfigError
from armservo.geometry.camera import normalize_2_6
from armservo.geometry.checks import as_array
from armservo.geometry.linalg3 import all_finite, cross, mm, mv
from armservo.geometry.planar_pose import planar_pose, planar_pose_kernel
from armservo.geometry.rotations import quaternion_2_20, rotation_2_15, theta_u

__all__ = ["TRANSLATION", "pbvs_velocity", "feedforward_twist", "step_pbvs", "PBVSController"]

TRANSLATION = {"camera": 0, "target": 1}
"""The translation error: of the camera in F_d, or of the target origin in F."""


@kernel
def pbvs_velocity(R_E: np.ndarray, t_E: np.ndarray, t_co: np.ndarray, t_do: np.ndarray,
                  lam: float, target: bool) -> tuple[np.ndarray, np.ndarray]:
    """The regulation twist ``(v, w)`` of the module's two laws, in F."""
    tu = theta_u(quaternion_2_20(R_E.T))  # the rotation vector of R_E
    w = -lam * tu
    if target:
        v = -lam * ((t_do - t_co) + cross(t_co, tu))
    else:
        v = -lam * mv(R_E.T, t_E)
    return v, w


@kernel
def feedforward_twist(R_E: np.ndarray, t_E: np.ndarray, v_d: np.ndarray,
                      w_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Ad(E^-1) xi_d``: the desired camera's twist, expressed in F."""
    w = mv(R_E.T, w_d)
    return mv(R_E.T, v_d) + cross(-mv(R_E.T, t_E), w), w


@kernel
def step_pbvs(p: np.ndarray, t: float, dt: float, geo: np.ndarray, model: np.ndarray,
              times: np.ndarray, coef: np.ndarray, par: np.ndarray, out: np.ndarray) -> int:
    """One PBVS tick from the pixels ``p`` (N, 2).

    ``geo`` (2, 3, 3): ``A, A^-1``; ``model`` (N, 3): the patch's ``(X, Y, 1)``; the
    desired channels ``u (N), v (N), t_do (3), q_do (4)``; ``par``: ``h, lambda,
    translation``. ``out``: the twist, the translation error, ``q~`` of ``R_E^T``, NaN,
    ``p_d``. Returns a status.
    """
    n = p.shape[0]
    status, R_co, t_co = planar_pose_kernel(model, normalize_2_6(geo[1], p))
    if status != st.OK:
        return status
    h, lam, target = par[0], par[1], par[2] > 0.5
    y, yd = sample_cubic(times, coef, h, t)
    t_do, t_do_dot = y[2 * n:2 * n + 3], yd[2 * n:2 * n + 3]
    q_do, w_d = desired_rotation_3_14(y[2 * n + 3:2 * n + 7], yd[2 * n + 3:2 * n + 7])
    R_do = rotation_2_15(q_do)
    v_d = -t_do_dot - cross(w_d, t_do)
    R_E = mm(R_do, R_co.T)
    t_E = t_do - mv(R_E, t_co)
    v, w = pbvs_velocity(R_E, t_E, t_co, t_do, lam, target)
    v_ff, w_ff = feedforward_twist(R_E, t_E, v_d, w_d)
    if not (all_finite(v) and all_finite(w) and all_finite(v_ff)):
        return st.NONFINITE
    out[0:3], out[3:6] = v + v_ff, w + w_ff
    out[6:9] = t_co - t_do if target else t_E
    out[9:13] = quaternion_2_20(R_E.T)  # R~ = R_co R_do^T, q~0 >= 0
    out[13] = np.nan
    for j in range(n):
        out[14 + 2 * j], out[15 + 2 * j] = y[j], y[n + j]
    return st.OK


class PBVSController(KernelController):
    """PBVS with the tracking feedforward (see the module).

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
        Intrinsics.
    model : numpy.ndarray, shape (N, 2)
        The patch's plane coordinates (:func:`~armservo.geometry.planar_pose.target_frame`):
        the known target.
    times, images : numpy.ndarray
        The desired image sequence (K,), (K, N, 2).
    lam : float
        Gain ``lambda``, 1/s.
    translation : str
        ``"camera"`` (the camera's straight line) or ``"target"`` (the target origin's
        straight line in the image).

    Raises
    ------
    GainConditionError
        ``lam`` not positive.
    ConfigError
        An unknown ``translation``.
    GeometryError
        A desired image whose pose cannot be found.
    """

    where = "PBVS"

    def __init__(self, A, model, times, images, lam: float, translation: str = "camera"):
        (lam,) = self.check_gains(lam)
        if translation not in TRANSLATION:
            raise ConfigError(f"unknown translation error {translation!r}; known: "
                              f"{', '.join(TRANSLATION)}")
        images = as_array(images, "desired images")
        self.A = np.asarray(A, float)
        self.model = np.asarray(model, float)
        n = self.model.shape[0]
        poses = [planar_pose(self.A, self.model, im) for im in images]
        q = continuous_quaternions([R for R, _ in poses])
        t = np.array([x for _, x in poses])
        sig = SmoothSignal(times, np.concatenate((images[:, :, 0], images[:, :, 1], t, q), 1))
        self.n_rows, self.i, self.lam, self.translation = n, 0, lam, translation
        self.z_hat0 = float("nan")
        self.out = np.zeros(14 + 2 * n)
        mod = np.column_stack((self.model, np.ones(n)))
        self.kernel_args = (np.stack((self.A, np.linalg.inv(self.A))), mod, sig.times,
                            sig.coef, np.array([sig.h, lam, TRANSLATION[translation]]),
                            self.out)

    kernel = staticmethod(step_pbvs)

    @staticmethod
    def check_gains(lam: float) -> tuple[float]:
        """``(lambda,)`` as a positive float.

        Raises
        ------
        GainConditionError
            Not a positive finite number.
        """
        return positive_scalars((lam, "lambda"))

    def _explain(self, p: np.ndarray, status: int) -> None:
        planar_pose(self.A, self.model, p)

    def reset(self) -> None:
        """Nothing to reset: PBVS has no estimates."""
