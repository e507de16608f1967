"""Sweep the calibration error of Chapter 6's controller and find where convergence is lost.

The controller's intrinsics are ``A_hat(k) = A + k (A_hat0 - A)``: ``k = 0`` is the
exact ``A``, ``k = 1`` the error of the scenario (the printed best guess of Section
6.7, or the arm scenario's wrong ``A_hat``), larger ``|k|`` scales that error
direction. Each factor is run with both signs of the quaternion estimate (or the
ones given), beside the same controller on the exact ``A``. The table reports the
status, the final pixel error, the time to 1e-3 px (0.1 px on an arm), the largest
increase of V (6-44) and the eigenvalues of ``(A~ + A~^T)/2`` of (6-42), (6-43).

Usage::

    python scripts/sweep_calibration.py                       # Section 6.7, ~2 min
    python scripts/sweep_calibration.py --factors 0 1 3 5 --signs 1
    python scripts/sweep_calibration.py --no-fov             # stability, not visibility
    python scripts/sweep_calibration.py --arm ur5 --duration 10 --factors 0 1 2 4 6
    python scripts/sweep_calibration.py --json sweep.json --plot sweep.png
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from armservo.errors import ArmservoError
from armservo.geometry.camera import PinholeCamera
from armservo.scenarios import ARM_CH6_GAINS, CH6_GAINS, laws, with_law, wrong_intrinsics
from armservo.scenarios.model import ScenarioOptions
from armservo.scenarios.presets import SECTION_6_7
from armservo.sim.loop import run_closed_loop

DEFAULT_FACTORS = [-8.0, -4.0, -2.0, 0.0, 1.0, 2.0, 3.0, 4.0, 4.5, 5.0, 5.2, 5.3, 5.4]


class UnboundedCamera(PinholeCamera):
    """A pinhole camera without image borders (points must still be in front)."""

    def project(self, points, check_bounds: bool = True, out=None):
        """Pixels of camera-frame points, never raising for leaving the image."""
        return super().project(points, check_bounds=False, out=out)


def _arm_error(A: np.ndarray) -> np.ndarray:
    """The arm scenario's error direction ``dA = A_hat0 - A``."""
    return wrong_intrinsics(A) - A


def run_case(k: float, sign: int, duration: float | None, dt: float, arm: str | None,
             solver: str, no_fov: bool = False) -> dict:
    """One closed-loop run with ``A_hat = A + k dA``; a summary dict.

    ``no_fov`` removes the image borders of the simulated camera (free-flying case).
    """
    opts = ScenarioOptions(robot=arm, duration=duration, dt=dt, solver=solver,
                           quaternion_sign=sign)
    row: dict = {"factor": k, "sign": sign}
    try:
        if arm is None:
            A = SECTION_6_7.A
            law = laws.calibration_error(CH6_GAINS, A + k * (SECTION_6_7.other["A_hat"] - A))
            built = with_law("ch6-calibration-error", law).build(opts)
            if no_fov:
                built.camera = UnboundedCamera(A, SECTION_6_7.resolution)
        else:
            law = laws.calibration_error(ARM_CH6_GAINS, lambda A: A + k * _arm_error(A))
            built = with_law("arm-calibration-error", law).build(opts)
    except ArmservoError as err:  # e.g. A_hat with a non-positive focal length
        row.update(status=f"invalid: {type(err).__name__}", final_px=None, t_conv=None,
                   dV=None, lam_min=None, lam_max=None)
        return row
    res = run_closed_loop(built.plant, built.camera, built.controller, built.duration, dt,
                          progress=False)
    log = res.log
    nf = built.feature_rows
    err = np.linalg.norm(log["p"][:, :nf] - log["p_d"][:, :nf], axis=2).max(axis=1)
    final = float(err[-1]) if err.size else math.nan
    below = np.flatnonzero(err <= built.converge_px)
    V = built.truth(log)["V"] if log.n else np.zeros(0)
    dV = float(max(0.0, np.diff(V).max()) / V[0]) if V.size > 1 and V[0] > 0 else 0.0
    if res.status != "finished":
        status = res.status.split(":")[0] + ": " + type(res.error).__name__
    elif final <= built.converge_px:
        status = "converged"
    elif final < 1e-2 * float(err.max()) and dV < 1e-6:
        status = "slow (still converging)"  # V falls, the error is 1 % of its peak
    else:
        status = "not converged"
    row.update(status=status, final_px=final if math.isfinite(final) else None,
               t_conv=float(log["t"][below[0]]) if below.size and status == "converged" else None,
               dV=dV, lam_min=built.extra_summary["lambda_min_sym_A_tilde"],
               lam_max=built.extra_summary["lambda_max_sym_A_tilde"],
               converge_px=built.converge_px)
    return row


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def print_table(rows: list[dict], exact: dict[int, dict]) -> None:
    """The sweep as a text table; the exact-A run of the same sign beside each row."""
    head = (f"{'k':>6} {'sign':>4} {'lam_min':>8} {'lam_max':>8} {'status':<28} "
            f"{'final px':>10} {'t_conv s':>8} {'dV/V0':>9} | {'exact A: final px':>17} "
            f"{'t_conv s':>8}")
    print(head)
    print("-" * len(head))
    for r in rows:
        e = exact.get(r["sign"], {})
        print(f"{r['factor']:>6.2f} {r['sign']:>4d} {_fmt(r['lam_min'], '8.3f')} "
              f"{_fmt(r['lam_max'], '8.3f')} {r['status']:<28.28} {_fmt(r['final_px'], '10.2e')} "
              f"{_fmt(r['t_conv'], '8.2f')} {_fmt(r['dV'], '9.1e')} | "
              f"{_fmt(e.get('final_px'), '17.2e')} {_fmt(e.get('t_conv'), '8.2f')}")


def where_lost(rows: list[dict]) -> dict:
    """For each sign and each direction of k, the smallest |k| that fails and the largest
    that converges ("slow" runs, still converging at the end, count as neither)."""
    out: dict = {}
    for sign in sorted({r["sign"] for r in rows}):
        for side, keep in (("k>0", lambda k: k > 0), ("k<0", lambda k: k < 0)):
            bad = [r["factor"] for r in rows
                   if r["sign"] == sign and keep(r["factor"])
                   and r["status"] not in ("converged", "slow (still converging)")]
            good = [r["factor"] for r in rows
                    if r["sign"] == sign and keep(r["factor"]) and r["status"] == "converged"]
            out[f"sign {sign:+d}, {side}"] = {
                "first_lost": min(bad, key=abs) if bad else None,
                "last_converged": max(good, key=abs) if good else None}
    return out


def plot(rows: list[dict], exact: dict[int, dict], path: Path, title: str) -> None:
    """Final pixel error and lambda_min against the factor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for sign, marker in ((1, "o"), (-1, "s")):
        rs = [r for r in rows if r["sign"] == sign and r["final_px"] is not None]
        if not rs:
            continue
        k = [r["factor"] for r in rs]
        ax.semilogy(k, [max(r["final_px"], 1e-12) for r in rs], marker + "-",
                    label=f"A_hat(k), sign {sign:+d}")
        bad = [r for r in rs if r["status"] not in ("converged", "slow (still converging)")]
        ax.semilogy([r["factor"] for r in bad], [max(r["final_px"], 1e-12) for r in bad], "rx",
                    ms=10)
        if sign in exact and exact[sign].get("final_px"):
            ax.axhline(exact[sign]["final_px"], ls=":", lw=1,
                       label=f"exact A, sign {sign:+d}")
    conv = rows[0].get("converge_px") if rows else None
    if conv:
        ax.axhline(conv, color="k", lw=0.8, ls="--", label="convergence threshold")
    ax.set_xlabel("calibration error factor k  (A_hat = A + k dA)")
    ax.set_ylabel("final pixel error [px]")
    ax.grid(alpha=0.3, which="both")
    ax2 = ax.twinx()
    kk = sorted({r["factor"] for r in rows if r["lam_min"] is not None})
    lm = [next(r["lam_min"] for r in rows if r["factor"] == k and r["lam_min"] is not None)
          for k in kk]
    ax2.plot(kk, lm, "g--", lw=1, label="lambda_min((A~ + A~^T)/2) (6-42)")
    ax2.axhline(0.0, color="g", lw=0.5)
    if lm:
        ax2.set_ylim(max(min(lm), -5.0) - 0.2, max(max(lm), 1.0) + 0.2)
    ax2.set_ylabel("lambda_min", color="g")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    ax.set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--factors", type=float, nargs="+", default=DEFAULT_FACTORS,
                    help="error factors k (A_hat = A + k dA)")
    ap.add_argument("--signs", type=int, nargs="+", default=[1, -1], choices=[1, -1],
                    help="quaternion_sign values to run")
    ap.add_argument("--arm", metavar="ROBOT", default=None,
                    help="sweep arm-calibration-error on this robot instead of Section 6.7")
    ap.add_argument("--duration", type=float, default=None, help="seconds per run")
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--solver", default="daqp", help="QP solver (arm runs)")
    ap.add_argument("--no-fov", action="store_true",
                    help="free-flying case: ignore the image borders (the dissertation's "
                         "simulation has none), to separate loss of view from instability")
    ap.add_argument("--json", type=Path, default=None, help="write the results as JSON")
    ap.add_argument("--plot", default="runs/calibration_sweep.png",
                    help="PNG file of the plot ('' for none)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)

    jobs = [(k, s) for k in args.factors for s in args.signs]
    exact_jobs = [(0.0, s) for s in args.signs]
    rows: list[dict] = []
    exact: dict[int, dict] = {}
    bar = tqdm(total=len(jobs) + len(exact_jobs), disable=args.no_progress, unit="run")
    for k, s in exact_jobs:
        bar.set_description(f"exact A, sign {s:+d}")
        exact[s] = run_case(k, s, args.duration, args.dt, args.arm, args.solver, args.no_fov)
        bar.update()
    for k, s in jobs:
        bar.set_description(f"k={k:g}, sign {s:+d}")
        rows.append(exact[s] if k == 0.0 else
                    run_case(k, s, args.duration, args.dt, args.arm, args.solver, args.no_fov))
        bar.update()
    bar.close()

    where = ("Section 6.7 (free-flying" + (", no image borders)" if args.no_fov else ")")
             if args.arm is None else f"arm-calibration-error on {args.arm}")
    print(f"Calibration-error sweep: {where}; A_hat = A + k dA")
    print_table(rows, exact)
    lost = where_lost(rows)
    print("\nwhere convergence is lost (smallest |k| that fails; largest |k| that converged;"
          " slow runs count as neither):")
    for key, v in lost.items():
        print(f"  {key}: first lost {v['first_lost']}, last converged {v['last_converged']}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"case": where, "rows": rows,
                                         "exact": {str(s): r for s, r in exact.items()},
                                         "where_lost": lost}, indent=2))
        print(f"json: {args.json}")
    if args.plot:
        plot(rows, exact, Path(args.plot), f"Chapter 6 controller under calibration error: {where}")
        print(f"plot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
