"""The summary's numbers of a run, folded chunk by chunk over its log
(:class:`RunStats`): pixel errors and their steady state, joint limits and bounds,
sigma(J), the resolver's shortfall, collision distances, the image margin, the
camera-to-target distance and the Lyapunov function's increases.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["RunStats", "STEADY_S"]

STEADY_S = 3.0  # the steady-state window of the summary: the run's last 3 s


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


class RunStats:
    """The summary's numbers, accumulated chunk by chunk over a run's log."""

    def __init__(self, feature_rows: int, dt: float = 0.0, pairs: list | None = None,
                 target: np.ndarray | None = None, image_size=None,
                 ramp_ticks: int = 0) -> None:
        self.ramp_ticks = int(ramp_ticks)  # the resolver's ramp-in: it asks r(k) twist
        self.nf, self.dt, self.pairs = feature_rows, dt, pairs
        self.target, self.image_size = target, image_size  # camera-in-hand geometry
        self.d0, self.d_max, self.d_min, self.d_last = None, 0.0, math.inf, None
        self.image_margin = math.inf
        k = max(1, round(STEADY_S / dt)) if dt else 1
        self.tail_ms, self.tail_max = np.zeros(0), np.zeros(0)  # the last STEADY_S
        self.tail_n = k
        self.margin, self.dist, self.dist_tick, self.dist_pair = math.inf, math.inf, None, None
        self.tw_max, self.tw_sum, self.tw_ticks, self.tw_norm = 0.0, 0.0, 0, 0.0
        self.ticks, self.t_last = 0, 0.0
        self.max_px = -math.inf
        self.last: dict = {}
        self.viol = 0.0
        self.V0: float | None = None
        self.V_prev: float | None = None
        self.act_prev: bool | None = None
        self.max_dV, self.inc, self.inc_act, self.act = -math.inf, 0, 0, 0
        self.last_act = False
        self.has_V = self.has_act = False
        self.sigma_min, self.sigma_tick, self.singular = math.inf, None, 0
        self.dynamics: tuple[np.ndarray, np.ndarray] | None = None  # a_max, j_max
        self.rows = -1  # the log's rows (its last one holds no command)
        self.qd_tail = np.zeros((0, 0))  # the last two commands before this chunk
        self.acc_ratio = self.jerk_ratio = 0.0

    def add(self, log) -> None:
        """Fold in one chunk (a log with its ground truth added)."""
        n = log.n
        if n == 0:
            return
        self.ticks += n
        self.t_last = float(log["t"][-1])
        p = log["p_true"] if "p_true" in log else log["p"]  # true pixels, not the measured
        d = np.linalg.norm(p[:, :self.nf] - log["p_d"][:, :self.nf], axis=2)  # (n, points)
        err = d.max(1)
        self.tail_ms = np.r_[self.tail_ms, (d * d).mean(1)][-self.tail_n:]
        self.tail_max = np.r_[self.tail_max, err][-self.tail_n:]
        self.max_px = max(self.max_px, float(np.nanmax(err)) if np.isfinite(err).any()
                          else -math.inf)
        self.last = {"px": err[-1], "q_tilde": log["q_tilde"][-1], "e": log["e"][-1],
                     "z_hat": log["z_hat"][-1]}
        if self.image_size is not None and min(self.image_size) > 0:
            W, H = self.image_size
            f = p[:, :self.nf]
            m = np.minimum(np.minimum(f[..., 0], W - f[..., 0]),
                           np.minimum(f[..., 1], H - f[..., 1]))
            if np.isfinite(m).any():
                self.image_margin = min(self.image_margin, max(0.0, float(np.nanmin(m))))
        if self.target is not None:  # the camera's distance to the target's centroid
            d = np.linalg.norm(log["camera_pose"][:, :3] - self.target, axis=1)
            self.d0 = float(d[0]) if self.d0 is None else self.d0
            self.d_max, self.d_last = max(self.d_max, float(d.max())), float(d[-1])
            self.d_min = min(self.d_min, float(d.min()))
        if "joint_limit_violation" in log:
            v = log["joint_limit_violation"]
            v = v[np.isfinite(v)]
            if v.size:
                self.viol = max(self.viol, float(v.max()))
        if "sigma_min" in log:
            sig = log["sigma_min"]
            k = int(np.argmin(sig))
            if sig[k] < self.sigma_min:
                self.sigma_min, self.sigma_tick = float(sig[k]), log.base + k
        if "achieved_twist" in log:  # what the resolver gave up of the twist it was asked
            twist = self._ramped(log["twist"], log.base)
            gap = np.linalg.norm(log["achieved_twist"] - twist, axis=1)
            gap = gap[np.isfinite(gap)]
            if gap.size:
                self.tw_max = max(self.tw_max, float(gap.max()))
                self.tw_sum += float(gap.sum())
                self.tw_ticks += int((gap > 1e-6).sum())
                self.tw_norm += float(np.nansum(np.linalg.norm(twist, axis=1)))
        if "joint_limit_margin" in log and n:
            self.margin = min(self.margin, float(np.min(log["joint_limit_margin"])))
        if "collision_distance" in log:
            d = log["collision_distance"]
            k = int(np.argmin(d))
            if d[k] < self.dist:
                self.dist, self.dist_tick = float(d[k]), log.base + k
                self.dist_pair = int(log["collision_pair"][k])
        if self.dynamics is not None and "qd" in log:
            self._dynamics(log["qd"], log.base + n == self.rows)
        if "below_singular_threshold" in log:
            self.singular += int(np.nansum(log["below_singular_threshold"]))
        act = np.nan_to_num(log["active_bounds"]) > 0 if "active_bounds" in log else None
        if act is not None:
            self.has_act = True
            self.act += int(act.sum())
            self.last_act = bool(act[-1])
        if "V" in log:
            self.has_V = True
            V = log["V"]
            if self.V0 is None:
                self.V0 = float(V[0])
            steps = np.diff(V if self.V_prev is None else np.r_[self.V_prev, V])
            if steps.size:
                self.max_dV = max(self.max_dV, float(np.nanmax(steps)))
                inc = steps > 1e-9 * self.V0
                self.inc += int(inc.sum())
                if act is not None:
                    before = act[:-1] if self.act_prev is None else np.r_[self.act_prev, act[:-1]]
                    self.inc_act += int((inc & before).sum())
            self.V_prev = float(V[-1])
            if act is not None:
                self.act_prev = bool(act[-1])

    def _ramped(self, twist: np.ndarray, base: int) -> np.ndarray:
        """The law's twists of ticks ``base, base + 1, ...`` scaled by the ramp-in, as the
        resolver was asked them (:func:`~armservo.robot.command_limits.ramp_at`)."""
        n_ramp = min(max(self.ramp_ticks - base, 0), len(twist))
        if n_ramp == 0:
            return twist
        r = np.ones(len(twist))
        s = np.minimum((np.arange(base, base + n_ramp) + 1.0) / float(self.ramp_ticks), 1.0)
        r[:n_ramp] = s * s * (3.0 - 2.0 * s)  # ramp_at, vectorized
        return twist * r[:, None]

    def _dynamics(self, qd: np.ndarray, last: bool) -> None:
        """Fold in the commands' largest acceleration and jerk over their limits (first
        and second differences over dt, from rest before tick 0). The log's last row
        (``last``) holds no command: its zero is the log's convention, and the stop after
        it is the loop's controlled stop, so it is not counted."""
        if not self.dt or not qd.size:
            return
        if last:
            qd = qd[:-1]
        prev = np.zeros((2, qd.shape[1])) if self.qd_tail.size == 0 else self.qd_tail
        x = np.vstack((prev, qd))
        self.qd_tail = x[-2:]
        acc = np.diff(x, axis=0) / self.dt
        jerk = np.diff(acc, axis=0) / self.dt
        a_max, j_max = self.dynamics
        if acc.size:
            self.acc_ratio = max(self.acc_ratio, float(np.nanmax(np.abs(acc) / a_max)))
        if jerk.size:
            self.jerk_ratio = max(self.jerk_ratio, float(np.nanmax(np.abs(jerk) / j_max)))

    def summary(self) -> dict:
        """The summary keys documented in the README."""
        s: dict = {"duration_s": self.t_last, "ticks": self.ticks,
                   "final_pixel_error_px": None, "max_pixel_error_px": None,
                   "final_rotation_error": None, "final_translation_error": None,
                   "final_z_star_hat": None, "max_joint_limit_violation_rad": self.viol}
        if self.ticks:
            s.update(final_pixel_error_px=_f(self.last["px"]),
                     max_pixel_error_px=_f(self.max_px),
                     final_rotation_error=_f(np.linalg.norm(self.last["q_tilde"][1:])),
                     final_translation_error=_f(np.linalg.norm(self.last["e"])),
                     final_z_star_hat=_f(self.last["z_hat"]))
        if self.sigma_tick is not None:
            s["min_sigma_min"] = self.sigma_min  # of the controlled frame's J
            s["min_sigma_min_t_s"] = float(self.sigma_tick * self.dt) if self.dt else None
            s["singular_ticks"] = self.singular  # ticks below the damping threshold
        if math.isfinite(self.margin):
            s["min_joint_limit_margin_rad"] = self.margin
            s["max_twist_shortfall"] = self.tw_max  # max |J qd - twist|
            s["twist_shortfall_ratio"] = self.tw_sum / self.tw_norm if self.tw_norm else 0.0
            s["twist_shortfall_ticks"] = self.tw_ticks  # |J qd - twist| > 1e-6
        if self.dist_tick is not None:
            s["min_collision_distance_m"] = self.dist
            s["min_collision_distance_t_s"] = float(self.dist_tick * self.dt)
            s["min_collision_pair"] = list(self.pairs[self.dist_pair]) if self.pairs else None
        if self.has_V and self.ticks > 1:
            V0 = self.V0
            s["lyapunov_V0"] = _f(V0)
            s["lyapunov_final"] = _f(self.V_prev)
            s["lyapunov_max_increase"] = _f(max(0.0, self.max_dV) / V0) if V0 > 0 else 0.0
            if self.has_act:  # on an arm: did a joint bound make V increase?
                s["lyapunov_increase_ticks"] = self.inc
                s["lyapunov_increase_with_active_bound_ticks"] = self.inc_act
                s["joint_limit_made_lyapunov_increase"] = self.inc_act > 0
        if self.dynamics is not None:  # of the commands, over the arm's limits
            s["max_joint_acceleration_ratio"] = self.acc_ratio
            s["max_joint_jerk_ratio"] = self.jerk_ratio
        if self.has_act:
            s["joint_limit_active_ticks"] = self.act - int(self.last_act)
        if self.tail_ms.size and self.nf:  # sqrt(mean |p - p_d|^2) over points and ticks
            s["steady_state_rms_px"] = _f(np.sqrt(np.mean(self.tail_ms)))
            s["steady_state_max_px"] = _f(np.max(self.tail_max))
            s["steady_state_window_s"] = (self.tail_ms.size - 1) * self.dt
        if math.isfinite(self.image_margin):
            s["min_image_margin_px"] = self.image_margin  # of the true feature pixels
        if self.d0:
            s["camera_target_distance_growth"] = self.d_max / self.d0  # peak over start
            s["camera_target_distance_min_ratio"] = self.d_min / self.d0
            s["final_camera_target_distance_ratio"] = self.d_last / self.d0
        return s
