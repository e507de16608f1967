"""The result of one resolver tick: views of one buffer ``R``."""

from __future__ import annotations

import numpy as np

from armservo.errors import ResolverError
from armservo.robot.qp_kernels import ACTIVE_TOLERANCE, R_EXTRA

__all__ = ["ResolverResult"]


def _slot(offset: int, cast: type, doc: str) -> property:
    """A read-only property: ``cast(R[3 nv + offset])``."""
    return property(lambda self: cast(self.R[3 * self.nv + offset]), doc=doc)


class ResolverResult:
    """Result of one :meth:`VelocityResolver.solve`: views of one buffer ``R``.

    ``R`` (3 nv + 11, see :meth:`size`): qd, lb, ub, the achieved twist (6), the twist
    error, the number of active bounds, the singularity damping added, 1 if the tick was
    below the singularity threshold (else 0), ``sigma_min(J)`` (NaN when not computed).

    Attributes
    ----------
    qd : numpy.ndarray
        Joint velocity, length nv, within ``[lb, ub]``.
    achieved_twist : numpy.ndarray
        ``J qd``, the body twist (v, w) it produces, length 6.
    twist_error : float
        ``|achieved_twist - desired twist|`` (unweighted).
    active_lower, active_upper : numpy.ndarray
        Boolean, length nv: ``qd`` within ``ACTIVE_TOLERANCE`` of ``lb`` / ``ub``.
    lb, ub : numpy.ndarray
        The velocity bounds of this tick, length nv.
    n_active : int
        The number of active bounds.
    singularity_damping : float
        ``lambda^2`` added to the damping on this tick (0 away from singularities).
    below_threshold : bool
        ``sigma_min(J) < eps`` on this tick (the singularity damping was computed).
    sigma_min : float
        ``sigma_min(J)`` when below the threshold, else NaN (not computed). The square
        root of an eigenvalue of ``J J^T``: about 1e-8 absolute at best (1e-8 where J is
        exactly singular).
    """

    __slots__ = ("R", "nv", "qd", "lb", "ub", "achieved_twist")

    def __init__(self, R: np.ndarray) -> None:
        R = np.ascontiguousarray(R, dtype=float)
        if R.ndim != 1 or R.shape[0] < R_EXTRA or (R.shape[0] - R_EXTRA) % 3:
            raise ResolverError(
                f"a result buffer has length 3 nv + {R_EXTRA}, got shape {R.shape}")
        nv = (R.shape[0] - R_EXTRA) // 3
        self.R, self.nv = R, nv
        self.qd, self.lb, self.ub = R[:nv], R[nv:2 * nv], R[2 * nv:3 * nv]
        self.achieved_twist = R[3 * nv:3 * nv + 6]

    @staticmethod
    def size(nv: int) -> int:
        """The length of a result buffer: ``3 nv + 11``.

        Parameters
        ----------
        nv : int
            Number of joint velocities.

        Returns
        -------
        int
        """
        return 3 * int(nv) + R_EXTRA

    @classmethod
    def empty(cls, nv: int) -> ResolverResult:
        """Return a zeroed result, to pass as ``out`` to :meth:`VelocityResolver.solve`.

        Parameters
        ----------
        nv : int
            Number of joint velocities.

        Returns
        -------
        ResolverResult
        """
        R = np.zeros(cls.size(nv))
        R[-1] = np.nan  # sigma_min not computed
        return cls(R)

    twist_error = _slot(6, float, "``|J qd - twist|``.")
    n_active = _slot(7, int, "The number of active bounds.")
    singularity_damping = _slot(
        8, float, "``lambda^2`` added to the damping on this tick (0 unless below the"
        " threshold).")
    below_threshold = _slot(9, bool, "Whether ``sigma_min(J) < eps`` on this tick.")
    sigma_min = _slot(
        10, float, "``sigma_min(J)`` (the 6th singular value for more than 6 joints) when"
        " below the threshold; NaN when it was not computed (above it).")

    @property
    def active_lower(self) -> np.ndarray:
        """Boolean array: the lower bound is active (``qd <= lb + ACTIVE_TOLERANCE``)."""
        return self.qd <= self.lb + ACTIVE_TOLERANCE

    @property
    def active_upper(self) -> np.ndarray:
        """Boolean array: the upper bound is active (``qd >= ub - ACTIVE_TOLERANCE``)."""
        return self.qd >= self.ub - ACTIVE_TOLERANCE

    def __repr__(self) -> str:
        return (
            f"ResolverResult(qd={self.qd!r}, twist_error={self.twist_error:.3g},"
            f" active_lower={self.active_lower!r}, active_upper={self.active_upper!r},"
            f" singularity_damping={self.singularity_damping:.3g})"
        )
