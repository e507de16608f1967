"""The physical candidate of a decomposition (2-4): the plane in front of the reference
camera, then the normal prior, then continuity with the previous rotation; and the normal
``n*`` that several views share."""

from __future__ import annotations

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo.geometry.checks import as_matrix3, as_vector
from armservo.geometry.homography.decomposition import HomographySolution
from armservo.geometry.linalg3 import dot

__all__ = ["select_candidate", "select_solution", "shared_normal"]


@kernel
def select_candidate(n: np.ndarray, R: np.ndarray, visible: np.ndarray,
                     normal_prior: np.ndarray, has_prior: bool, previous_R: np.ndarray,
                     has_previous: bool) -> tuple[int, int]:
    """The physical candidate: visible, then the normal closest to the prior, then the
    rotation closest to the previous one.

    Returns
    -------
    status : int
        ``OK``, ``NOT_VISIBLE`` or ``AMBIGUOUS``.
    index : int
    """
    best, count = -1, 0
    for k in range(4):
        if visible[k]:
            count += 1
            if best < 0:
                best = k
    if count == 0:
        return st.NOT_VISIBLE, -1
    if count == 1:
        return st.OK, best
    if not (has_prior or has_previous):
        return st.AMBIGUOUS, -1
    score = -np.inf
    for k in range(4):
        if visible[k]:
            s = dot(n[k], normal_prior) if has_prior else np.sum(R[k] * previous_R)
            if s > score:
                best, score = k, s
    return st.OK, best


def select_solution(solutions: list[HomographySolution], normal_prior: np.ndarray | None = None,
                    previous_R: np.ndarray | None = None) -> HomographySolution:
    """Pick the physical solution: visible, then the normal prior, then continuity.

    Raises
    ------
    InvalidMeasurementError
        A malformed or zero prior.
    DecompositionError
        No visible candidate, or two remain and no prior decides.
    """
    if normal_prior is not None:
        normal_prior = as_vector(normal_prior, 3, "normal prior", unit=True)
    if previous_R is not None:
        previous_R = as_matrix3(previous_R, "previous rotation")
    return _select_solution(solutions, normal_prior, previous_R)


def _select_solution(solutions: list[HomographySolution], normal_prior: np.ndarray | None,
                     previous_R: np.ndarray | None) -> HomographySolution:
    """:func:`select_solution` with checked priors."""
    cands = [s for s in solutions if s.visible]
    if not cands:
        st.raise_for(st.NOT_VISIBLE, "decomposition")
    if len(cands) == 1:
        return cands[0]
    if normal_prior is not None:
        return max(cands, key=lambda s: float(s.n @ normal_prior))
    if previous_R is not None:
        return max(cands, key=lambda s: float(np.sum(s.R * previous_R)))
    st.raise_for(st.AMBIGUOUS, "decomposition")
    raise AssertionError  # unreachable


def shared_normal(sets: list[list[np.ndarray]]) -> np.ndarray:
    """The candidate normal of the first view closest to one candidate of every other view.

    Raises
    ------
    DecompositionError
        Fewer than two views.
    """
    if len(sets) < 2:
        st.raise_for(st.AMBIGUOUS, "plane normal",
                     "the plane normal is ambiguous: fewer than two views with translation; "
                     "give a normal prior")
    best, best_score = None, -np.inf
    for n in sets[0]:
        score = sum(max(float(n @ m) for m in others) for others in sets[1:])
        if score > best_score:
            best, best_score = n, score
    return np.asarray(best) / np.linalg.norm(best)
