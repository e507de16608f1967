"""Dissertation-style plots of a run (Figures 3-7 to 3-14).

Each PNG is written to a temporary name and renamed: a killed process leaves whole
plots or none.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["write_plots", "E_UNITS"]

_MAX_POINTS = 2000  # samples drawn per curve: a run of 10 s at 1 kHz is decimated by 5


# margins, inches: room for the y label and tick labels, the title, the x label (fixed,
# not a layout engine's: constrained layout cost 40 % of each plot)
_LEFT, _RIGHT, _TOP, _BOTTOM, _GAP = 1.0, 0.2, 0.35, 0.5, 0.15


def _figure(*args, **kwargs):
    """A figure and its axes, with the fixed margins above."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # matplotlib: only to plot
    from matplotlib.figure import Figure

    w, h = figsize = kwargs.pop("figsize")
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    axes = fig.subplots(*args, **kwargs)
    rows = args[0] if args else 1
    fig.subplots_adjust(left=_LEFT / w, right=1 - _RIGHT / w, top=1 - _TOP / h,
                        bottom=_BOTTOM / h,
                        hspace=_GAP * rows / max(h - _TOP - _BOTTOM - _GAP * (rows - 1), 0.1))
    return fig, axes


_STYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "v", "D", "x", "+", "*")


def _save(fig, path: Path) -> Path:
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        fig.savefig(tmp, dpi=100, format="png", pil_kwargs={"compress_level": 1})
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


def _stack(path: Path, t: np.ndarray, y: np.ndarray, labels: list[str], title: str,
           unit: str | tuple[str, ...]) -> Path:
    n = y.shape[1]
    units = unit if isinstance(unit, tuple) else (unit,) * n
    fig, axes = _figure(n, 1, figsize=(7, 1.6 * n + 0.8), sharex=True)
    axes = np.atleast_1d(axes)
    for k, ax in enumerate(axes):
        ax.plot(t, y[:, k], lw=1.2)
        ax.set_ylabel(labels[k] + (f" [{units[k]}]" if units[k] else ""))
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    return _save(fig, path)


def _lyapunov(path: Path, t: np.ndarray, V: np.ndarray) -> Path:
    """V(t) on a log scale (its tail spans decades), title and labels inside the figure."""
    fig, ax = _figure(figsize=(7, 3))
    pos = V > 0
    ax.semilogy(t[pos], V[pos], lw=1.2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("V (log scale)")
    ax.set_title("Lyapunov function V(t)")
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def _pixels(path: Path, t: np.ndarray, p: np.ndarray, pd: np.ndarray | None,
            title: str) -> Path:
    fig, axes = _figure(2, 1, figsize=(7, 5), sharex=True)
    for k in range(p.shape[1]):
        for ax, c in zip(axes, (0, 1), strict=True):
            (line,) = ax.plot(t, p[:, k, c], lw=1.2, label=f"point {k + 1}")
            if pd is not None:
                ax.plot(t, pd[:, k, c], "--", lw=1.0, color=line.get_color())
    axes[0].set_ylabel("u [px]")
    axes[1].set_ylabel("v [px]")
    axes[0].set_title(title)
    axes[0].legend(fontsize=7, ncol=4)
    axes[1].set_xlabel("time [s]")
    return _save(fig, path)


E_UNITS = {"pixels": ("px", "px", "1"), "normalized": ("1", "1", "1"),
           "metric": ("m", "m", "m")}
"""Units of the translation error's components: pixels and a log depth ratio (Chapters
3 and 7), normalized coordinates and a log depth ratio (Chapters 4-6, 2.5-D), metres
(PBVS); "1" is dimensionless."""


def write_plots(out: Path, log, groups: dict[str, tuple[int, int]] | None = None,
                z_star: float | None = None, e_units: tuple[str, str, str] | None = None,
                should_stop: Callable[[], int | None] | None = None,
                written: list[Path] | None = None) -> list[Path]:
    """Write the PNG plots of a run's log into ``out``; return their paths.

    Parameters
    ----------
    out : path
        The run folder.
    log : mapping
        The (sampled) signals.
    groups : dict, optional
        Names of row ranges of the pixel array plotted apart (e.g. Chapter 4's controlled
        patch and reference patch, Figures 4-4 and 4-5).
    z_star : float, optional
        The true depth drawn beside its estimate.
    e_units : tuple of str, optional
        Units of ``e1, e2, e3`` (default pixels, pixels, dimensionless: Chapter 3).
    should_stop : callable, optional
        Polled before each plot; a non-zero return (a signal number) raises
        :class:`~armservo.errors.RunInterrupted` (the plots written so far are whole).
    written : list, optional
        Appended with each plot as it is written (what was kept, if interrupted).
    """
    from armservo.errors import RunInterrupted

    out = Path(out)
    files: list[Path] = [] if written is None else written
    t = log["t"]
    if t.size == 0:
        return files
    step = max(1, len(t) // _MAX_POINTS)

    def sig(name: str) -> np.ndarray:
        return log[name][::step]

    def add(make: Callable[[], Path]) -> None:
        if should_stop is not None and (signum := should_stop()):
            raise RunInterrupted(signum)
        files.append(make())

    t = t[::step]
    eu = e_units or E_UNITS["pixels"]
    add(lambda: _stack(out / "translation_error.png", t, sig("e"), ["e1", "e2", "e3"],
                       "Translation error e(t) (3-6)", tuple(eu)))
    add(lambda: _stack(out / "rotation_error.png", t, sig("q_tilde"),
                       ["q~0", "q~v1", "q~v2", "q~v3"],
                       "Rotation quaternion error q~(t) (3-5), unit quaternion", ""))
    add(lambda: _stack(out / "linear_velocity.png", t, sig("twist")[:, :3],
                       ["v1", "v2", "v3"], "Linear velocity input v_c(t)", "m/s"))
    add(lambda: _stack(out / "angular_velocity.png", t, sig("twist")[:, 3:],
                       ["w1", "w2", "w3"], "Angular velocity input w_c(t)", "rad/s"))
    if np.isfinite(sig("z_hat")).any():  # a law with a depth estimate
        add(lambda: _depth(out / "depth_estimate.png", t, sig("z_hat"), z_star))
    p, pd = sig("p"), sig("p_d")
    for name, (a, b) in (groups or {"": (0, p.shape[1])}).items():
        fname = f"pixels_{name}.png" if name else "pixels.png"
        title = f"p(t) (solid) against p_d(t) (dashed){' - ' + name if name else ''}"
        add(lambda fname=fname, a=a, b=b, title=title:
            _pixels(out / fname, t, p[:, a:b], pd[:, a:b], title))
    if "p_rd" in log:  # Chapter 4: the desired video of the reference camera (Figure 4-3)
        add(lambda: _pixels(out / "desired_video_p_rd.png", t, sig("p_rd"), None,
                            "p_rd(t): desired video of the reference camera I_R"))
    add(lambda: _pixel_error(out / "pixel_error.png", t, np.linalg.norm(p - pd, axis=2)))
    if "V" in log and np.isfinite(log["V"]).any():
        add(lambda: _lyapunov(out / "lyapunov.png", t, sig("V")))
    return files


def _depth(path: Path, t: np.ndarray, z_hat: np.ndarray, z_star: float | None) -> Path:
    fig, ax = _figure(figsize=(7, 3))
    ax.plot(t, z_hat, lw=1.2, label="z*-hat (estimate)")
    if z_star is not None:
        ax.axhline(z_star, color="k", ls="--", lw=1.0, label=f"z* = {z_star:.4g} m (true)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[m]")
    ax.set_title("Adaptive estimate of z1*")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _pixel_error(path: Path, t: np.ndarray, err: np.ndarray) -> Path:
    fig, ax = _figure(figsize=(7, 3))
    n = err.shape[1]
    every = max(1, len(t) // 12)
    for k in range(n):  # a line style and a staggered marker per point: none hides another
        ax.semilogy(t, np.maximum(err[:, k], 1e-12), lw=1.0, ls=_STYLES[k % len(_STYLES)],
                    marker=_MARKERS[k % len(_MARKERS)], markevery=(k * every // n, every),
                    ms=4, mfc="none", label=f"point {k + 1}")
    ax.legend(fontsize=7, ncol=min(4, n))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|p_i - p_di| [px]")
    ax.set_title("Pixel tracking error")
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)
