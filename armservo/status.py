"""Status codes returned by the compiled kernels, and their typed errors.

A kernel never raises: it returns one of the codes below, and its Python wrapper
calls :func:`raise_for` with what it knows of the context. ``OK`` is 0.
"""

from __future__ import annotations

from armservo import errors

__all__ = ["OK", "NONFINITE", "DEGENERATE", "BEHIND", "OUT_OF_VIEW", "SINGULAR",
           "NOT_VISIBLE", "AMBIGUOUS", "NEGATIVE_DEPTH", "NOT_ROTATION", "INCONSISTENT",
           "UNBOUNDED", "raise_for"]

OK = 0
NONFINITE = 1  # NaN or inf in the input
DEGENERATE = 2  # collinear or coincident points, rank-deficient system
BEHIND = 3  # a point at or behind the image plane (or outside a mirror's model region)
OUT_OF_VIEW = 4  # a feature outside the image (or beyond a mirror's rim)
SINGULAR = 5  # a singular homography
NOT_VISIBLE = 6  # no decomposition puts the plane in front of the reference camera
AMBIGUOUS = 7  # two physical decompositions and no prior to choose
NEGATIVE_DEPTH = 8  # a non-positive depth ratio
NOT_ROTATION = 9  # a matrix that should be similar to a rotation is not
INCONSISTENT = 10  # two homographies that disagree (no double eigenvalue)
UNBOUNDED = 11  # a law's twist or estimate NaN, inf or beyond its limit (a huge dt)

_ERRORS = {
    NONFINITE: (errors.InvalidMeasurementError, "NaN or inf in the measurements"),
    DEGENERATE: (errors.DegenerateFeaturesError,
                 "degenerate points (coincident, or three of them collinear)"),
    BEHIND: (errors.PointsBehindCameraError, "a feature point is behind the camera"),
    OUT_OF_VIEW: (errors.FeaturesOutOfViewError, "a feature point left the image"),
    SINGULAR: (errors.DecompositionError, "singular homography"),
    NOT_VISIBLE: (errors.DecompositionError,
                  "no solution puts the plane in front of the reference camera"),
    AMBIGUOUS: (errors.DecompositionError,
                "two physically valid decompositions; give a normal prior or a second view"),
    NEGATIVE_DEPTH: (errors.DecompositionError, "non-positive depth ratio"),
    NOT_ROTATION: (errors.DecompositionError, "the matrix is not similar to a rotation"),
    INCONSISTENT: (errors.DecompositionError,
                   "the homographies are inconsistent (no double eigenvalue)"),
    UNBOUNDED: (errors.InvalidMeasurementError,
                "the sample drives the twist or an estimate to NaN, inf or beyond the limit"),
}


def raise_for(status: int, where: str = "", detail: str = "") -> None:
    """Raise the typed error of a kernel status (nothing for ``OK``).

    Parameters
    ----------
    status : int
        A code of this module.
    where : str
        What was being computed, prefixed to the message.
    detail : str
        Replaces the default description of the code.
    """
    if status == OK:
        return
    cls, text = _ERRORS.get(status, (errors.GeometryError, f"kernel status {status}"))
    msg = detail or text
    raise cls(f"{where}: {msg}" if where else msg)
