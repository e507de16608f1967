"""The velocity damper's rows ``A qd <= b`` from the witness points of the pairs closer
than ``d_influence`` (Faverjon and Tournassoud, ICRA 1987; see
:mod:`armservo.robot.collision`)."""

from __future__ import annotations

import numpy as np

from armservo._jit import kernel

__all__ = ["RECOVERY_SPEED", "WITNESS_SIZE", "damper_rows"]

# m/s: the fastest a damper row asks a pair below d_min to move apart
RECOVERY_SPEED = 0.05
# witness rows: d, p1 (3), p2 (3), n (3), joint of p1, joint of p2
WITNESS_SIZE = 12


@kernel
def damper_rows(W: np.ndarray, m: int, J: np.ndarray, mask: np.ndarray, k: float,
                d_min: float, v_rec: float, A: np.ndarray, b: np.ndarray) -> None:
    """The velocity damper's rows ``A qd <= b`` of the first ``m`` witness rows ``W``.

    ``J`` (6, nv): ``data.J``, every joint's column in the world frame (``WORLD``: the
    velocity of the point at the world origin, then the angular velocity); ``mask[j]`` is
    1 on the columns that move joint ``j``. A point ``p`` of joint ``j``'s body moves at
    ``v = mask_j (Jv + Jw x p)``, so ``n . v = mask_j (n^T Jv + (p x n)^T Jw)``. Row:
    ``n^T (J_p1 - J_p2)``, bound ``max(k (d - d_min), -v_rec)`` with ``k = xi / dt``.
    """
    nv = J.shape[1]
    for i in range(m):
        w = W[i]
        nx, ny, nz = w[7], w[8], w[9]
        ja, jb = int(w[10]), int(w[11])
        # p x n of both witness points
        ax, ay, az = w[2] * nz - w[3] * ny, w[3] * nx - w[1] * nz, w[1] * ny - w[2] * nx
        bx, by, bz = w[5] * nz - w[6] * ny, w[6] * nx - w[4] * nz, w[4] * ny - w[5] * nx
        for c in range(nv):
            nJv = nx * J[0, c] + ny * J[1, c] + nz * J[2, c]
            va = mask[ja, c] * (nJv + ax * J[3, c] + ay * J[4, c] + az * J[5, c])
            vb = mask[jb, c] * (nJv + bx * J[3, c] + by * J[4, c] + bz * J[5, c])
            A[i, c] = va - vb
        b[i] = max(k * (w[0] - d_min), -v_rec)
