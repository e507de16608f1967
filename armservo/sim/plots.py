"""Dissertation-style plots of a run (Figures 3-7 to 3-14)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["write_plots"]


def _stack(path: Path, t: np.ndarray, y: np.ndarray, labels: list[str], title: str,
           unit: str) -> Path:
    n = y.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.6 * n + 0.8), sharex=True)
    axes = np.atleast_1d(axes)
    for k, ax in enumerate(axes):
        ax.plot(t, y[:, k], lw=1.2)
        ax.set_ylabel(labels[k] + (f" [{unit}]" if unit else ""))
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _pixels(path: Path, t: np.ndarray, p: np.ndarray, pd: np.ndarray | None,
            title: str) -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_plots(out: Path, log, groups: dict[str, tuple[int, int]] | None = None) -> list[Path]:
    """Write the PNG plots of a run's log into ``out``; return their paths.

    ``groups`` names row ranges of the pixel array plotted apart (e.g. Chapter 4's
    controlled patch and reference patch, Figures 4-4 and 4-5).
    """
    out = Path(out)
    t = log["t"]
    if t.size == 0:
        return []
    files = [
        _stack(out / "translation_error.png", t, log["e"], ["e1", "e2", "e3"],
               "Translation error e(t) (3-6)", ""),
        _stack(out / "rotation_error.png", t, log["q_tilde"],
               ["q~0", "q~v1", "q~v2", "q~v3"], "Rotation quaternion error q~(t) (3-5)", ""),
        _stack(out / "linear_velocity.png", t, log["twist"][:, :3], ["v1", "v2", "v3"],
               "Linear velocity input v_c(t)", "m/s"),
        _stack(out / "angular_velocity.png", t, log["twist"][:, 3:], ["w1", "w2", "w3"],
               "Angular velocity input w_c(t)", "rad/s"),
        _stack(out / "depth_estimate.png", t, log["z_hat"][:, None], ["z*-hat"],
               "Adaptive estimate of z1*", "m"),
    ]
    p, pd = log["p"], log["p_d"]
    for name, (a, b) in (groups or {"": (0, p.shape[1])}).items():
        fname = f"pixels_{name}.png" if name else "pixels.png"
        files.append(_pixels(out / fname, t, p[:, a:b], pd[:, a:b],
                             f"p(t) (solid) against p_d(t) (dashed){' - ' + name if name else ''}"))
    if "p_rd" in log:  # Chapter 4: the desired video of the reference camera (Figure 4-3)
        files.append(_pixels(out / "desired_video_p_rd.png", t, log["p_rd"], None,
                             "p_rd(t): desired video of the reference camera I_R"))
    err = np.linalg.norm(p - pd, axis=2)
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.semilogy(t, np.maximum(err, 1e-12))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|p_i - p_di| [px]")
    ax.set_title("Pixel tracking error")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(out / "pixel_error.png", dpi=110)
    plt.close(fig)
    files.append(out / "pixel_error.png")
    if "V" in log and np.isfinite(log["V"]).any():
        files.append(_stack(out / "lyapunov.png", t, log["V"][:, None], ["V"],
                            "Lyapunov function V(t)", ""))
    return files
