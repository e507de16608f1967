"""Joint position limits: the violation of a configuration and the clamp into them.

``q_lim`` (3, nq): the lower and upper limits, then 1 for a joint with position limits
(0 for one without, whose limits are ignored).
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel

__all__ = ["limit_violation", "clamp"]


@kernel
def limit_violation(q: np.ndarray, q_lim: np.ndarray) -> float:
    """How far ``q`` is outside its limits: 0 inside, inf for NaN."""
    worst = 0.0
    for j in range(q.shape[0]):
        x = q[j]
        if q_lim[2, j] > 0.0 and not (q_lim[0, j] <= x <= q_lim[1, j]):
            worst = max(worst, q_lim[0, j] - x, x - q_lim[1, j]) if x == x else math.inf
    return worst


@kernel
def clamp(q_next: np.ndarray, q: np.ndarray, q_lim: np.ndarray) -> None:
    """``q = q_next`` with its bounded joints clamped into their limits (``q_next`` may be
    ``q``)."""
    for j in range(q.shape[0]):
        x = q_next[j]
        q[j] = min(max(x, q_lim[0, j]), q_lim[1, j]) if q_lim[2, j] > 0.0 else x
