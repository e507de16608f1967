"""Plain transcriptions and random draws shared by the kernel and law tests (imported as
``transcriptions``: ``tests/`` is on the path through its ``conftest.py``)."""

from __future__ import annotations

import numpy as np


def skew(k):
    return np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])


def R_2_15(q):  # (2-15), literally
    q0, qv = q[0], q[1:]
    return (q0 ** 2 - qv @ qv) * np.eye(3) + 2 * np.outer(qv, qv) - 2 * q0 * skew(qv)


def unit(v):
    return v / np.linalg.norm(v)


def unit_q(rng):
    return unit(rng.normal(size=4))


def rotation(rng):
    return R_2_15(unit_q(rng))


def A_matrix(rng):
    return np.array([[rng.uniform(300, 1500), rng.uniform(-5, 5), rng.uniform(100, 700)],
                     [0.0, rng.uniform(300, 1500), rng.uniform(100, 500)], [0.0, 0.0, 1.0]])


class PythonOnly:
    """The controller without its kernel: the loop runs the Python tick."""

    def __init__(self, ctrl):
        self.ctrl = ctrl

    def update(self, p, t, dt):
        return self.ctrl.update(p, t, dt)

    def reset(self):
        self.ctrl.reset()

    def log_shapes(self):
        return self.ctrl.log_shapes()
