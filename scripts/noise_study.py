"""Robustness of the arm controllers to a realistic camera: pixel noise, frame rate, latency.

Runs ``arm-tracking`` (Chapter 3), ``arm-calibration-error`` (Chapter 6) and
``arm-uncalibrated`` (Chapter 7) on the UR5 over a grid of pixel noise sigma, frame rate
and latency. The features are exact projections plus Gaussian noise (the Chapter 6/7
features include vanishing points, which cannot be rendered from a patch);
``--features detect`` renders the frames and detects the corners instead, for
``arm-tracking`` only, on a smaller grid.

Per run: the true final pixel error (largest over the points, as in the summary), the
steady-state RMS true error ``sqrt(mean |p_true - p_d|^2)`` over the points and the ticks
of the last 3 s, the largest true error (whole run, last 3 s), the status and
``measurement_rms_px``. Each run has its folder under ``--out``
(``<features>/<scenario>/s<sigma>_f<fps>_l<ms>``); beside them go
``noise_study[_detect].csv``, ``.md``, a plot per scenario and ``noise_study.png``.

Usage::

    python scripts/noise_study.py --quick                  # smoke test, 12 runs
    python scripts/noise_study.py --jobs 2                 # 135 runs
    python scripts/noise_study.py --features detect --jobs 2
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from itertools import product
from pathlib import Path

import numpy as np
from tqdm import tqdm

SCENARIOS = ("arm-tracking", "arm-calibration-error", "arm-uncalibrated")
GRID = {"sigma": (0.0, 0.25, 0.5, 1.0, 2.0), "fps": (15.0, 30.0, 60.0),
        "latency": (0.0, 33.0, 66.0)}  # px, 1/s, ms
QUICK = {"sigma": (0.0, 1.0), "fps": (30.0,), "latency": (0.0, 66.0)}
DETECT = {"sigma": (0.0, 0.5, 2.0), "fps": (15.0, 30.0), "latency": (0.0, 66.0)}
STEADY_S = 3.0  # the steady-state window: the last 3 s
COLUMNS = ("scenario", "features", "sigma_px", "fps", "latency_ms", "duration_s", "status",
           "stop_t_s", "final_px", "rms_px", "max_px", "ss_max_px", "measurement_rms_px",
           "z_hat_min", "z_hat_max", "frames", "seed", "wall_s", "folder")


def run_one(scenario: str, features: str, sigma: float, fps: float, latency_ms: float,
            duration: float | None, out: str, seed: int) -> dict:
    """One run and its row of the study (a crash of the run is recorded, not raised).

    Parameters
    ----------
    scenario, features : str
    sigma, fps, latency_ms : float
        Pixel noise (px), frame rate (1/s), latency (ms).
    duration : float or None
        s; the scenario's default when None.
    out : str
        The study folder.
    seed : int

    Returns
    -------
    dict
        The keys of :data:`COLUMNS`.
    """
    from armservo import load_signals
    from armservo.runner import run_scenario
    from armservo.scenarios import REGISTRY
    from armservo.sim.sensor import SensorOptions

    T = float(duration or REGISTRY[scenario].default_duration)
    folder = Path(out) / features / scenario / f"s{sigma:g}_f{fps:g}_l{latency_ms:g}"
    sensor = SensorOptions(features=features, fps=fps, latency=latency_ms / 1e3,
                           pixel_noise=sigma, seed=seed)
    t0 = time.perf_counter()
    try:
        s = run_scenario(scenario, robot="ur5", duration=duration, out=folder, progress=False,
                         replay=False, overwrite=True, sensor=sensor)
    except Exception as err:  # e.g. the runner failing on an empty log: recorded
        s = {"status": f"error: {type(err).__name__}: {err}"}
    row = dict.fromkeys(COLUMNS) | {
        "scenario": scenario, "features": features, "sigma_px": sigma, "fps": fps,
        "latency_ms": latency_ms, "duration_s": T, "status": s["status"], "seed": seed,
        "measurement_rms_px": s.get("measurement_rms_px"), "frames": s.get("frames"),
        "wall_s": round(time.perf_counter() - t0, 2), "folder": str(folder)}
    sig = load_signals(folder) if (folder / "signals").is_dir() else {}
    if "p_true" not in sig or not len(sig["t"]):  # nothing logged: stopped at tick 0
        row["stop_t_s"] = 0.0 if row["status"].startswith(("stopped", "error")) else None
        return row
    nf = len(s.get("initial_pixels", {}).get("p", [])) or sig["p_true"].shape[1]
    t = sig["t"]
    err = np.linalg.norm(sig["p_true"][:, :nf] - sig["p_d"][:, :nf], axis=2)  # (ticks, nf)
    steady = t >= T - STEADY_S - 1e-9
    row.update(final_px=float(err[-1].max()), max_px=float(np.nanmax(err)))
    if np.isfinite(sig["z_hat"]).any():  # the adaptive depth estimate wanders with noise
        row.update(z_hat_min=float(np.nanmin(sig["z_hat"])),
                   z_hat_max=float(np.nanmax(sig["z_hat"])))
    if row["status"] in ("finished", "converged"):
        row.update(rms_px=float(np.sqrt(np.mean(err[steady] ** 2))),
                   ss_max_px=float(err[steady].max()))
    else:
        row["stop_t_s"] = float(t[-1])
    return row


def cell(r: dict) -> str:
    """``final / RMS px``, or where the run stopped."""
    if r["rms_px"] is not None:
        return f"{r['final_px']:.3g} / {r['rms_px']:.3g}"
    kind = "crash" if r["status"].startswith("error") else "stopped"
    return f"{kind} @ {r['stop_t_s']:.2f} s" if r["stop_t_s"] is not None else r["status"]


def markdown(rows: list[dict], title: str) -> str:
    """One table per scenario: rows sigma x fps, columns latency."""
    lines = [f"# {title}", "", "Cells: final true pixel error (largest over the points) / "
             f"steady-state RMS true pixel error (points and ticks of the last {STEADY_S:g} "
             "s), px; or when the run stopped.", ""]
    for scen in dict.fromkeys(r["scenario"] for r in rows):
        sel = [r for r in rows if r["scenario"] == scen]
        lats = sorted({r["latency_ms"] for r in sel})
        lines += [f"## {scen} ({sel[0]['features']} features, {sel[0]['duration_s']:g} s)",
                  "", "| sigma px | fps | " + " | ".join(f"{x:g} ms" for x in lats) + " |",
                  "|---:|---:|" + "---:|" * len(lats)]
        for sigma, fps in dict.fromkeys((r["sigma_px"], r["fps"]) for r in sel):
            by = {r["latency_ms"]: r for r in sel if (r["sigma_px"], r["fps"]) == (sigma, fps)}
            lines.append(f"| {sigma:g} | {fps:g} | "
                         + " | ".join(cell(by[x]) if x in by else "" for x in lats) + " |")
        stops = Counter(r["status"] for r in sel if r["rms_px"] is None)
        lines += [""] + [f"- {n} x `{st}`" for st, n in stops.items()] + [""]
    return "\n".join(lines)


def _panel(ax, rows: list[dict], key: str, label) -> None:
    """RMS vs sigma, one line per value of ``key``; stopped runs as x at the top."""
    vals = sorted({r[key] for r in rows})
    for i, v in enumerate(vals):
        sel = sorted((r for r in rows if r[key] == v), key=lambda r: r["sigma_px"])
        x = np.array([r["sigma_px"] for r in sel])
        y = np.array([math.nan if r["rms_px"] is None else r["rms_px"] for r in sel])
        (line,) = ax.plot(x, y, "o-", label=label(v))
        dx = 0.02 * (i - (len(vals) - 1) / 2) * (np.ptp(x) or 1.0)  # apart
        if np.isnan(y).any():
            ax.plot(x[np.isnan(y)] + dx, np.full(np.isnan(y).sum(), 0.95), "x", ms=7,
                    color=line.get_color(), transform=ax.get_xaxis_transform())
    if any(r["rms_px"] for r in rows):
        ax.set_yscale("log")
        ax.margins(y=0.15)  # room for the x marks
    ax.set_xlabel("pixel noise sigma (px)")
    ax.grid(True, which="both", alpha=0.3)


def plots(rows: list[dict], out: Path, suffix: str) -> list[Path]:
    """Per scenario RMS vs sigma (a line per fps, a panel per latency), and the summary."""
    import matplotlib.pyplot as plt

    paths, scens = [], list(dict.fromkeys(r["scenario"] for r in rows))
    for scen in scens:
        sel = [r for r in rows if r["scenario"] == scen]
        lats = sorted({r["latency_ms"] for r in sel})
        fig, axes = plt.subplots(1, len(lats), figsize=(4.2 * len(lats), 3.8), sharey=True,
                                 squeeze=False, layout="constrained")
        for ax, lat in zip(axes[0], lats, strict=True):
            _panel(ax, [r for r in sel if r["latency_ms"] == lat], "fps", lambda v: f"{v:g} fps")
            ax.set_title(f"latency {lat:g} ms")
        axes[0, 0].set_ylabel("steady-state RMS true error (px)")
        axes[0, -1].legend(title="x: stopped", fontsize=8)
        fig.suptitle(f"{scen} ({sel[0]['features']} features)")
        paths.append(_save(fig, out / f"{scen}{suffix}.png"))
    fps = 30.0 if any(r["fps"] == 30.0 for r in rows) else rows[0]["fps"]
    fig, axes = plt.subplots(1, len(scens), figsize=(4.2 * len(scens), 3.8), squeeze=False,
                             layout="constrained")
    for ax, scen in zip(axes[0], scens, strict=True):
        sel = [r for r in rows if r["scenario"] == scen and r["fps"] == fps]
        _panel(ax, sel, "latency_ms", lambda v: f"{v:g} ms")
        s = np.array(sorted({r["sigma_px"] for r in sel}))
        ax.plot(s[s > 0], np.sqrt(2) * s[s > 0], "k--", lw=0.8, label="noise sqrt(2) sigma")
        ax.set_title(scen)
    axes[0, 0].set_ylabel("steady-state RMS true error (px)")
    axes[0, -1].legend(title="latency (x: stopped)", fontsize=8)
    fig.suptitle(f"UR5, {fps:g} fps camera: closed-loop pixel error vs pixel noise")
    return paths + [_save(fig, out / f"noise_study{suffix}.png")]


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run_grid(jobs: list[tuple], n_jobs: int) -> list[dict]:
    """The rows of ``jobs`` (arguments of :func:`run_one`), in their order."""
    rows = []
    with tqdm(total=len(jobs), unit="run", desc="noise study") as bar, \
            ProcessPoolExecutor(max_workers=max(1, n_jobs)) as pool:
        for fut in as_completed([pool.submit(run_one, *j) for j in jobs]):
            rows.append(fut.result())
            bar.update()
    order = {j[:5]: i for i, j in enumerate(jobs)}
    return sorted(rows, key=lambda r: order[tuple(r[k] for k in COLUMNS[:5])])


def read_csv(path: Path) -> list[dict]:
    """The rows of a study's CSV (empty cells: None)."""
    with open(path, newline="") as fh:
        return [{k: v if k in ("scenario", "features", "status", "folder") else
                 float(v) if v else None for k, v in r.items()} for r in csv.DictReader(fh)]


def main(argv: list[str] | None = None) -> int:
    """Run the grid and write the CSV, the markdown tables and the plots."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/noise_study", help="study folder")
    ap.add_argument("--duration", type=float, help="s (default: the scenario's)")
    ap.add_argument("--quick", action="store_true", help="sigma {0, 1}, 30 fps, 0/66 ms")
    ap.add_argument("--jobs", type=int, default=1, help="parallel processes")
    ap.add_argument("--features", choices=("exact", "detect"), default="exact",
                    help="detect: rendered frames, arm-tracking only, a smaller grid")
    ap.add_argument("--scenarios", nargs="+", choices=SCENARIOS, default=list(SCENARIOS))
    ap.add_argument("--sigmas", nargs="+", type=float, help="override the noise levels, px")
    ap.add_argument("--seed", type=int, default=0, help="noise seed (the same for every run)")
    ap.add_argument("--replot", action="store_true",
                    help="only rewrite the tables and plots from the study's CSV")
    args = ap.parse_args(argv)
    grid = QUICK if args.quick else DETECT if args.features == "detect" else GRID
    scens = ["arm-tracking"] if args.features == "detect" else args.scenarios
    out, suffix = Path(args.out), "" if args.features == "exact" else f"_{args.features}"
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if args.replot:
        rows, foot = read_csv(out / f"noise_study{suffix}.csv"), "replotted from the CSV"
    else:
        jobs = [(scen, args.features, s, f, lat, args.duration, str(out), args.seed)
                for scen, s, f, lat in product(scens, args.sigmas or grid["sigma"],
                                               grid["fps"], grid["latency"])]
        rows = run_grid(jobs, args.jobs)
        with open(out / f"noise_study{suffix}.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, COLUMNS)
            w.writeheader()
            w.writerows({k: format(v, ".6g") if isinstance(v, float) else v
                         for k, v in r.items()} for r in rows)  # None: empty
        foot = f"{args.jobs} processes, {(time.perf_counter() - t0) / 60:.1f} min, seed " \
            f"{args.seed}"
    md = markdown(rows, f"Noise study ({args.features} features, UR5)")
    (out / f"noise_study{suffix}.md").write_text(md + f"\n{len(rows)} runs, {foot}.\n")
    paths = plots(rows, out, suffix)
    print(f"{len(rows)} runs in {time.perf_counter() - t0:.0f} s; wrote "
          f"noise_study{suffix}.csv, .md and {len(paths)} plots in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
