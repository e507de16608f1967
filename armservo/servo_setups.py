"""The set-ups a :class:`~armservo.servo.Servo`'s law needs beside its images: Section
3.4's fixed camera watching a patch on the hand (:class:`FixedCamera`) and Chapter 4's
daisy chain (:class:`DaisyChain`), and which robot frame the law controls."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from armservo.errors import ConfigError

if TYPE_CHECKING:
    import numpy as np

__all__ = ["FixedCamera", "DaisyChain", "PLANE_TOL", "hand_frame", "check_chain"]


@dataclass(frozen=True)
class FixedCamera:
    """Section 3.4's set-up: a fixed camera I watches a planar patch on the hand.

    Attributes
    ----------
    frame : str
        The name of the robot frame the patch is fixed in (the patch frame F,
        controlled: the law's twist is its body twist), e.g. ``"tool0"``.
    R_star : array_like, shape (3, 3)
        The orientation of the reference patch frame F* relative to the camera,
        ``R_cam^T R_patch`` at the reference image, known a priori (Section 3.4.1): from
        the camera's extrinsic calibration and the arm's kinematics at the pose where the
        reference image was taken (:meth:`SyntheticCamera.rotation_to` for a synthetic
        one).
    s_hat0 : array_like, shape (3,)
        Initial estimate of the controlled feature's position in F, m (3-40).
    Gamma : float or array_like, shape (3,)
        Adaptation gain of that estimate (3-40); default ``arm-eye-to-hand``'s.
    """

    frame: str
    R_star: object
    s_hat0: object = (0.0, 0.0, 0.0)
    Gamma: object = 4e-4

    def __post_init__(self) -> None:
        """Checked up front: a typed error here, not at the servo's first step.

        Raises
        ------
        ConfigError
            ``frame`` not a string, ``R_star`` not a rotation matrix, ``s_hat0`` not 3
            finite numbers.
        GainConditionError
            ``Gamma`` not positive.
        """
        from armservo.control.base import positive_gains
        from armservo.control.camera_to_hand import check_rotation
        from armservo.geometry.camera import as_vector

        if not isinstance(self.frame, str) or not self.frame:
            raise ConfigError(f"FixedCamera.frame must be a robot frame's name, got "
                              f"{self.frame!r}")
        object.__setattr__(self, "R_star", check_rotation(self.R_star, "R*"))
        object.__setattr__(self, "s_hat0", as_vector(self.s_hat0, 3, "s_hat0",
                                                     error=ConfigError).copy())
        positive_gains(self.Gamma, 3, "Gamma")


@dataclass(frozen=True)
class DaisyChain:
    """Chapter 4's set-up: the servo's camera I moves on its own (unknown) path and films
    the patch pi on the hand and a stationary patch pi* of the same shape; a fixed
    reference camera I_R recorded the desired images of pi and sees pi*.

    Attributes
    ----------
    frame : str
        The name of the robot frame pi is fixed in (F, controlled: the law's twist is its
        body twist).
    reference_camera : array_like, shape (3, 3), or PinholeCamera
        I_R's intrinsic matrix ``A2`` (4-32), or I_R itself: its lens, if any, is undone
        on the desired images and ``p_r*``.
    R_r_star : array_like, shape (3, 3)
        The orientation of pi*'s frame F* relative to I_R, known a priori (Section 4.3);
        pi* lies in the x-y plane of F*, so its normal in I_R is ``R_r* e3``.
    s : array_like, shape (N, 3)
        The feature points of pi in F, m (pi* has the same); (4-54) takes ``s_0``, and
        ``z_star_hat0`` defaults to the depths of pi* in I_R this shape and ``p_r*`` give.
    """

    frame: str
    reference_camera: object
    R_r_star: object
    s: object

    def __post_init__(self) -> None:
        """Checked up front.

        Raises
        ------
        ConfigError
            ``frame`` not a string, ``R_r_star`` not a rotation matrix, ``s`` not (N, 3)
            finite numbers with N >= 4, not coplanar, or with coincident or 3 collinear
            points.
        CameraParameterError
            ``reference_camera`` not an intrinsic matrix or a pinhole camera.
        """
        import numpy as np

        from armservo.control.camera_to_hand import check_rotation
        from armservo.geometry.camera import PinholeCamera, validate_intrinsics

        if not isinstance(self.frame, str) or not self.frame:
            raise ConfigError(f"DaisyChain.frame must be a robot frame's name, got "
                              f"{self.frame!r}")
        if not isinstance(self.reference_camera, PinholeCamera):
            object.__setattr__(self, "reference_camera",
                               validate_intrinsics(self.reference_camera))
        object.__setattr__(self, "R_r_star", check_rotation(self.R_r_star, "R_r*"))
        try:
            s = np.array(self.s, dtype=float)
        except (TypeError, ValueError):
            s = np.zeros(0)
        if s.ndim != 2 or s.shape[1] != 3 or len(s) < 4 or not np.isfinite(s).all():
            raise ConfigError(f"DaisyChain.s must be (N, 3) finite feature points in F with "
                              f"N >= 4, got {self.s!r}")
        _check_patch(s)
        object.__setattr__(self, "s", s)

    @property
    def A2(self) -> np.ndarray:
        """I_R's intrinsic matrix."""
        cam = self.reference_camera
        return cam if not hasattr(cam, "A") else cam.A

    @property
    def lens(self):
        """I_R's lens, or None."""
        return getattr(self.reference_camera, "lens", None)


PLANE_TOL = 1e-6
"""pi's points are coplanar when their spread off the best plane is at most ``PLANE_TOL``
times their spread in it (singular values of the centred points)."""


def _check_patch(s: np.ndarray) -> None:
    """pi is a planar patch: its points coplanar, none coincident, no 3 collinear (its
    homographies are Chapter 4's measurements).

    Raises
    ------
    ConfigError
    """
    import numpy as np

    from armservo.errors import DegenerateFeaturesError
    from armservo.geometry.homography.estimation import check_features

    c = s - s.mean(axis=0)
    _, sv, Vt = np.linalg.svd(c)
    if not sv[1] > 0 or sv[2] > PLANE_TOL * sv[0]:
        raise ConfigError(f"DaisyChain.s: pi's points must span a plane (Chapter 4's patches "
                          f"are planar); singular values of the centred points {sv}")
    try:  # the points in the plane's own coordinates
        check_features(c @ Vt[:2].T, "DaisyChain.s")
    except DegenerateFeaturesError as err:
        raise ConfigError(str(err)) from None


def hand_frame(law: str, hand, robot, chain=None) -> int:
    """The frame the law controls: the camera's, Section 3.4's patch frame (``hand``) or
    Chapter 4's (``chain``).

    Raises
    ------
    ConfigError
        ``camera-to-hand`` without ``hand=`` a :class:`FixedCamera`, ``daisy-chain``
        without ``chain=`` a :class:`DaisyChain`, or either for another law.
    UnknownFrameError
        Its frame not in the robot's model.
    """
    setups = {"camera-to-hand": ("hand", hand, FixedCamera, "Section 3.4",
                                 "FixedCamera(frame, R_star): the patch frame and its "
                                 "reference orientation"),
              "daisy-chain": ("chain", chain, DaisyChain, "Chapter 4",
                              "DaisyChain(frame, reference_camera, R_r_star, s): the patch "
                              "frame, I_R and the patches' shape")}
    for owner, (name, value, _, where, _) in setups.items():
        if law != owner and value is not None:
            raise ConfigError(f"{name}= is {where}'s set-up; law {law!r} does not use it")
    if law not in setups:
        return robot.camera_frame_id
    name, value, kind, _, what = setups[law]
    if not isinstance(value, kind):
        raise ConfigError(f"law {law!r} needs {name}={what}; got {value!r}")
    return robot.frame_id(value.frame)


def check_chain(chain, reference, normal, views, n: int) -> None:
    """Chapter 4 takes ``p_r*`` as its reference, and pi*'s normal from ``R_r*``; ``n``:
    the desired images' features, one per point of ``chain.s``.

    Raises
    ------
    ConfigError
        No ``reference``, a ``normal`` or ``views`` it does not use, or ``chain.s`` not of
        ``n`` points.
    """
    if reference is None:
        raise ConfigError("law 'daisy-chain' needs reference= p_r*: the stationary patch "
                          "pi* seen by the reference camera I_R")
    if normal is not None or len(views):
        raise ConfigError("law 'daisy-chain' takes pi*'s normal from DaisyChain.R_r_star "
                          "(n_r* = R_r* e3); it does not use normal= or views=")
    if isinstance(chain, DaisyChain) and len(chain.s) != n:  # else hand_frame's error
        raise ConfigError(f"DaisyChain.s has {len(chain.s)} points, the desired images {n} "
                          f"features: one point of pi per feature")
