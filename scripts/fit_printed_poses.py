"""Fit Section 7.5's rotations to its printed pixels (the dissertation prints no poses).

The translations are those of Section 6.7 ([0.5, 0.5, 2.5] and [1.0, 1.0, 3.5]); the
rotations ``R1`` (F) and ``R2`` (F*), written ``Rx(a) Ry(b) Rz(c)`` and computed as
``Rx @ Rz @ Ry`` (the reading guide), are fitted by least squares to all the printed
pixels: ``p_i(0)``, ``p_i*`` and ``p_vi(0)`` (``p_vi*`` does not depend on the poses).
The result is stored in ``armservo/scenarios/printed.toml``.

Usage::

    python scripts/fit_printed_poses.py
"""

from __future__ import annotations

import json

import numpy as np

from armservo.scenarios.presets import PRINTED_ORDER, SECTION_7_5, printed_rotation
from armservo.sim.scene import square_patch


def _pixels_7_5(R1: np.ndarray, R2: np.ndarray) -> dict:
    S = SECTION_7_5
    A, O = S.A, square_patch(S.half_side).points
    x1, x2 = S.poses["F"]["x"], S.poses["F*"]["x"]

    def proj(P):
        q = P @ A.T
        return q[:, :2] / q[:, 2:]

    o, m_v = PRINTED_ORDER, S.other["m_v"]
    return {"p": proj(O @ R1.T + np.asarray(x1))[o], "p_star": proj(O @ R2.T + np.asarray(x2))[o],
            "p_v": proj(m_v @ (R1 @ R2.T).T)[o], "p_v_star": proj(m_v)[o]}


def fit_printed_poses() -> dict:
    """Fit Section 7.5's ``R1``, ``R2`` (deg, Rx Rz Ry) to the printed pixels.

    The six angles minimize the squared residuals of ``p_i(0)``, ``p_i*`` and
    ``p_vi(0)`` together, translations fixed to Section 6.7's.

    Returns
    -------
    dict
        ``R1``, ``R2``, ``residual_px`` (largest per list), and ``features_only``: the
        same for a fit to the feature pixels alone.
    """
    from scipy.optimize import least_squares

    printed = {k: np.array(v) for k, v in SECTION_7_5.printed.items()}

    def px(x):
        return _pixels_7_5(printed_rotation(*x[:3]), printed_rotation(*x[3:]))

    def residuals(x, keys):
        p = px(x)
        return np.concatenate([(p[k] - printed[k]).ravel() for k in keys])

    def worst(x):
        return {k: float(np.abs(v - printed[k]).max()) for k, v in px(x).items()}

    x0 = np.array([0.0, 0.0, 0.0, 10.0, 5.0, 5.0])
    feat = least_squares(residuals, x0, args=(("p", "p_star"),), xtol=1e-14, ftol=1e-14)
    joint = least_squares(residuals, feat.x, args=(("p", "p_star", "p_v"),), xtol=1e-14,
                          ftol=1e-14)
    return {"R1": joint.x[:3].tolist(), "R2": joint.x[3:].tolist(),
            "residual_px": worst(joint.x),
            "features_only": {"R1": feat.x[:3].tolist(), "R2": feat.x[3:].tolist(),
                              "residual_px": worst(feat.x)}}


if __name__ == "__main__":
    print(json.dumps(fit_printed_poses(), indent=2))
