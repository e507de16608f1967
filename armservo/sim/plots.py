"""Dissertation-style plots of a run (Figures 3-7 to 3-14)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["write_plots"]

_MAX_POINTS = 2000  # samples drawn per curve: a run of 10 s at 1 kHz is decimated by 5


def _figure(*args, **kwargs):
    fig = Figure(figsize=kwargs.pop("figsize"))
    FigureCanvasAgg(fig)
    axes = fig.subplots(*args, **kwargs)
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=100, pil_kwargs={"compress_level": 1})
    return path


def _stack(path: Path, t: np.ndarray, y: np.ndarray, labels: list[str], title: str,
           unit: str) -> Path:
    n = y.shape[1]
    fig, axes = _figure(n, 1, figsize=(7, 1.6 * n + 0.8), sharex=True)
    axes = np.atleast_1d(axes)
    for k, ax in enumerate(axes):
        ax.plot(t, y[:, k], lw=1.2)
        ax.set_ylabel(labels[k] + (f" [{unit}]" if unit else ""))
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    fig.subplots_adjust(left=0.14, right=0.97, top=0.93, bottom=0.08, hspace=0.15)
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
    fig.subplots_adjust(left=0.12, right=0.97, top=0.93, bottom=0.1, hspace=0.1)
    return _save(fig, path)


def write_plots(out: Path, log, groups: dict[str, tuple[int, int]] | None = None,
                z_star: float | None = None) -> list[Path]:
    """Write the PNG plots of a run's log into ``out``; return their paths.

    ``groups`` names row ranges of the pixel array plotted apart (e.g. Chapter 4's
    controlled patch and reference patch, Figures 4-4 and 4-5); ``z_star``: the true
    depth drawn beside its estimate.
    """
    out = Path(out)
    t = log["t"]
    if t.size == 0:
        return []
    step = max(1, len(t) // _MAX_POINTS)

    def sig(name: str) -> np.ndarray:
        return log[name][::step]

    t = t[::step]
    files = [
        _stack(out / "translation_error.png", t, sig("e"), ["e1", "e2", "e3"],
               "Translation error e(t) (3-6)", ""),
        _stack(out / "rotation_error.png", t, sig("q_tilde"),
               ["q~0", "q~v1", "q~v2", "q~v3"], "Rotation quaternion error q~(t) (3-5)", ""),
        _stack(out / "linear_velocity.png", t, sig("twist")[:, :3], ["v1", "v2", "v3"],
               "Linear velocity input v_c(t)", "m/s"),
        _stack(out / "angular_velocity.png", t, sig("twist")[:, 3:], ["w1", "w2", "w3"],
               "Angular velocity input w_c(t)", "rad/s"),
    ]
    if np.isfinite(sig("z_hat")).any():  # a law with a depth estimate
        fig, ax = _figure(figsize=(7, 3))
        ax.plot(t, sig("z_hat"), lw=1.2, label="z*-hat (estimate)")
        if z_star is not None:
            ax.axhline(z_star, color="k", ls="--", lw=1.0, label=f"z* = {z_star:.4g} m (true)")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("[m]")
        ax.set_title("Adaptive estimate of z1*")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.subplots_adjust(left=0.12, right=0.97, top=0.9, bottom=0.16)
        files.append(_save(fig, out / "depth_estimate.png"))
    p, pd = sig("p"), sig("p_d")
    for name, (a, b) in (groups or {"": (0, p.shape[1])}).items():
        fname = f"pixels_{name}.png" if name else "pixels.png"
        files.append(_pixels(out / fname, t, p[:, a:b], pd[:, a:b],
                             f"p(t) (solid) against p_d(t) (dashed){' - ' + name if name else ''}"))
    if "p_rd" in log:  # Chapter 4: the desired video of the reference camera (Figure 4-3)
        files.append(_pixels(out / "desired_video_p_rd.png", t, sig("p_rd"), None,
                             "p_rd(t): desired video of the reference camera I_R"))
    err = np.linalg.norm(p - pd, axis=2)
    fig, ax = _figure(figsize=(7, 3))
    for k in range(err.shape[1]):
        ax.semilogy(t, np.maximum(err[:, k], 1e-12), lw=1.0, label=f"point {k + 1}")
    ax.legend(fontsize=7, ncol=min(4, err.shape[1]))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|p_i - p_di| [px]")
    ax.set_title("Pixel tracking error")
    ax.grid(alpha=0.3, which="both")
    fig.subplots_adjust(left=0.12, right=0.97, top=0.9, bottom=0.16)
    files.append(_save(fig, out / "pixel_error.png"))
    if "V" in log and np.isfinite(log["V"]).any():
        files.append(_stack(out / "lyapunov.png", t, sig("V")[:, None], ["V"],
                            "Lyapunov function V(t)", ""))
    return files
