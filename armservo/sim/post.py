"""After a run: the ground truth, chunk by chunk, written beside the log, folded into
the summary's numbers and sampled for the plots and the replay."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from armservo.sim.log import SignalLog
from armservo.sim.loop import RunResult, log_shapes
from armservo.sim.signals import ChunkWriter
from armservo.sim.stats import RunStats

__all__ = ["post_process", "joint_limit_margins", "PLOT_POINTS"]

PLOT_POINTS = 2000  # rows kept for the plots and the replay's path


class _Sampled:
    """Every ``stride``-th row of a run (and its last), for the plots and the replay."""

    def __init__(self, stride: int) -> None:
        self.stride = max(1, int(stride))
        self.parts: dict[str, list[np.ndarray]] = {}
        self.data: dict[str, np.ndarray] = {}

    def add(self, log, last: bool) -> None:
        k = np.flatnonzero((log.base + np.arange(log.n)) % self.stride == 0)
        if last and (k.size == 0 or k[-1] != log.n - 1):
            k = np.r_[k, log.n - 1]
        for name in log.names():
            self.parts.setdefault(name, []).append(log[name][k])

    def close(self) -> _Sampled:
        self.data = {k: np.concatenate(v) for k, v in self.parts.items()}
        return self

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def __contains__(self, name: str) -> bool:
        return name in self.data


def _sigma_min(arm, q: np.ndarray) -> np.ndarray:
    """The smallest singular value of the controlled frame's body Jacobian at each q
    (:func:`~armservo.robot.sigma_log.smallest_singular_values`)."""
    import pinocchio as pin

    from armservo.robot.sigma_log import smallest_singular_values

    robot, data, fid = arm
    model, frame_jacobian, LOCAL = robot.model, pin.computeFrameJacobian, pin.LOCAL
    J = np.empty((len(q), 6, robot.nv))
    for k, qk in enumerate(q):
        J[k] = frame_jacobian(model, data, qk, fid, LOCAL)
    return smallest_singular_values(J)


def joint_limit_margins(robot, q: np.ndarray) -> np.ndarray:
    """:func:`~armservo.robot.redundancy.joint_limit_margin` at every row of ``q``, as one
    numpy expression over the log (the same numbers, bit for bit, NaN rows included).

    Parameters
    ----------
    robot : Robot
    q : numpy.ndarray, shape (n, nq)

    Returns
    -------
    numpy.ndarray, shape (n,)
        The smallest distance of a limited joint to its nearest limit (inf without
        limited joints).
    """
    q = np.asarray(q, dtype=float)
    b = robot.bounded_q_idx
    if len(b) == 0:
        return np.full(len(q), math.inf)
    qb = q[:, b]
    lo = np.min(qb - robot.q_min[b], axis=1)
    hi = np.min(robot.q_max[b] - qb, axis=1)
    return np.where(hi < lo, hi, lo)  # Python's min(lo, hi): lo unless hi is smaller


def _closest(model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smallest signed distance between the robot and the obstacles (and its own
    links) at each q, and the index of the pair (``model.pairs``) that reached it."""
    d, idx = np.empty(len(q)), np.empty(len(q))
    for k, qk in enumerate(q):
        dist = model.distances(qk)
        i = int(np.argmin(dist))
        d[k], idx[k] = dist[i], i
    return d, idx


def post_process(built, result: RunResult, writer: ChunkWriter, stats: RunStats,
                 should_stop: Callable[[], int | None] | None = None
                 ) -> tuple[_Sampled, int, int | None]:
    """Ground truth, chunk by chunk, after the run: written beside the log, folded into
    the summary's numbers and sampled for the plots.

    ``should_stop`` is polled before each chunk; once it returns a signal number, the
    remaining chunks are folded into the numbers without their ground truth.

    Returns
    -------
    tuple
        The sampled rows, the ticks that got their ground truth, and the signal that
        stopped it (or None).

    Raises
    ------
    OutputError
        A truth chunk cannot be written.
    """
    meta = SignalLog(1, log_shapes(built.plant, built.controller, built.sensor)).columns_meta
    sampled = _Sampled(math.ceil(max(writer.rows, 1) / PLOT_POINTS))
    body = built.plant.body
    arm = (body.robot, body.robot.model.createData(), body.frame_id) \
        if hasattr(body, "robot") else None
    truth_writer, base, prev = None, 0, {}
    chunks = list(range(writer.chunks))
    signum, truth_ticks = None, 0
    for i, rows in zip(chunks, writer.written(), strict=False):
        log = SignalLog.of_rows(rows, meta, base)
        if signum is None and should_stop is not None:
            signum = should_stop()
        if signum:  # interrupted: the numbers still see every tick, without truth
            stats.add(log)
            sampled.add(log, last=i == writer.chunks - 1)
            base += log.n
            continue
        log.prev = prev
        for key, values in built.truth(log).items():  # ground truth, checks only
            log.add(key, values)
        if arm is not None:
            log.add("sigma_min", _sigma_min(arm, log["q"]))
            log.add("joint_limit_margin", joint_limit_margins(body.robot, log["q"]))
        if built.collision is not None:
            d, pair = _closest(built.collision, log["q"])
            log.add("collision_distance", d)
            log.add("collision_pair", pair)
        if log.extra:
            block = np.column_stack([v.reshape(log.n, -1) for v in log.extra.values()])
            if truth_writer is None:
                cols, c = {}, 0
                for k, v in log.extra.items():
                    cols[k] = (c, v.shape[1:])
                    c += math.prod(v.shape[1:])
                truth_writer = ChunkWriter(writer.folder, cols, c, prefix="truth")
            truth_writer.write(block, base)
            prev = {k: v[-1] for k, v in log.extra.items()}
        stats.add(log)
        sampled.add(log, last=i == writer.chunks - 1)
        base += log.n
        truth_ticks = base
    return sampled.close(), truth_ticks, signum or None
