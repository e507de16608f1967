"""The plots of ``armservo compare``: several controllers on one rig, one colour each."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["MAX_POINTS", "downsample", "write_compare_plots"]

MAX_POINTS = 2000
"""Samples drawn per line at most."""

_FLOOR_PX = 1e-6  # the log axis's floor for an error of exactly zero


def downsample(x: np.ndarray, max_points: int = MAX_POINTS) -> np.ndarray:
    """Every k-th row of ``x`` and its last, at most ``max_points`` rows.

    Parameters
    ----------
    x : numpy.ndarray
        Rows are ticks.
    max_points : int
        Rows kept at most (>= 2).

    Returns
    -------
    numpy.ndarray
        The kept rows, first and last included.
    """
    n = len(x)
    if n <= max_points:
        return x
    stride = -(-(n - 1) // (max_points - 1))  # ceil: the last row still fits
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.r_[idx, n - 1]
    return x[idx]


def _figure(figsize, projection: str | None = None):
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection=projection)
    return fig, ax


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=100, pil_kwargs={"compress_level": 1})
    return path


def _legend(ax, **kw) -> None:
    if ax.get_legend_handles_labels()[0]:  # not on a plot with nothing drawn
        ax.legend(fontsize=8, **kw)


def _colours(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(k % 10) for k in range(n)]


_STYLES = ("-", "--", "-.", ":")  # one per controller: curves that coincide stay visible


def _style(k: int) -> str:
    return _STYLES[k % len(_STYLES)]


def _image_trajectories(path: Path, runs: dict[str, dict], image_size, title: str) -> Path:
    fig, ax = _figure((7.5, 6.2))
    desired = None
    for j, ((name, r), c) in enumerate(zip(runs.items(), _colours(len(runs)), strict=True)):
        p = r.get("p")
        if p is None or len(p) == 0:
            continue
        for k in range(p.shape[1]):
            ax.plot(p[:, k, 0], p[:, k, 1], _style(j), color=c, lw=1.2, zorder=2,
                    label=name if k == 0 else None)
        ax.plot(p[0, :, 0], p[0, :, 1], "o", color=c, mfc="none", ms=7 + 2 * j, zorder=3)
        ax.plot(p[-1, :, 0], p[-1, :, 1], "x", color=c, ms=8, mew=2, zorder=4)
        if desired is None and r.get("p_d_final") is not None:
            desired = r["p_d_final"]
    if desired is not None:  # under the end markers
        ax.plot(desired[:, 0], desired[:, 1], "*", color="0.45", ms=16, mfc="none",
                zorder=1, label="desired (final)")
    if image_size:
        w, h = image_size
        ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], "k-", lw=1.0)
        ax.set_xlim(-0.03 * w, 1.03 * w)
        ax.set_ylim(1.03 * h, -0.03 * h)  # v grows downwards
    else:
        ax.invert_yaxis()
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title(f"{title}: image trajectories (o start, x end)")
    _legend(ax, loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def _error_norm(path: Path, runs: dict[str, dict], title: str, settle_px: float) -> Path:
    fig, ax = _figure((7.5, 4.5))
    for j, ((name, r), c) in enumerate(zip(runs.items(), _colours(len(runs)), strict=True)):
        if r.get("err") is None or len(r["err"]) == 0:
            continue
        err = np.maximum(r["err"], _FLOOR_PX)
        ax.semilogy(r["t"], err, _style(j), color=c, lw=1.4,
                    label=name + (" (stopped)" if r.get("stopped") else ""))
        if r.get("stopped"):
            ax.plot(r["t"][-1], err[-1], "x", color=c, ms=10, mew=2)
    ax.axhline(settle_px, color="k", ls="--", lw=0.8, label=f"{settle_px:g} px")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("largest pixel error [px]")
    ax.set_title(f"{title}: pixel error (true, largest over the points)")
    _legend(ax)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return _save(fig, path)


def _camera_paths(path: Path, runs: dict[str, dict], target, title: str) -> Path:
    fig, ax = _figure((7.5, 6.5), projection="3d")
    pts = []
    for (name, r), c in zip(runs.items(), _colours(len(runs)), strict=True):
        x = r.get("cam")
        if x is None or len(x) == 0:
            continue
        ax.plot(x[:, 0], x[:, 1], x[:, 2], color=c, lw=1.4, label=name)
        ax.scatter(*x[0], color=c, marker="o", s=30)
        ax.scatter(*x[-1], color=c, marker="x", s=40)
        pts.append(x)
    if target is not None:
        T = np.asarray(target, dtype=float)
        ax.scatter(T[:, 0], T[:, 1], T[:, 2], color="k", marker="s", s=25, label="target")
        pts.append(T)
    if pts:
        allp = np.concatenate(pts)
        lo, hi = np.nanmin(allp, 0), np.nanmax(allp, 0)
        mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-3) * 1.05
        ax.set_xlim(mid[0] - half, mid[0] + half)  # a cube: equal scales
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(mid[2] - half, mid[2] + half)
        ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"{title}: camera paths (o start, x end)")
    _legend(ax)
    return _save(fig, path)


def write_compare_plots(folder: Path, runs: dict[str, dict], image_size=None, target=None,
                        title: str = "", settle_px: float = 1.0) -> dict[str, Path]:
    """Write ``image_trajectories.png``, ``error_norm.png`` and ``camera_paths.png``.

    Parameters
    ----------
    folder : pathlib.Path
        The comparison folder.
    runs : dict of str to dict
        Per controller, downsampled: ``t`` (n,), ``err`` (n,) the largest pixel error,
        ``p`` (n, points, 2) the true feature pixels, ``p_d_final`` (points, 2), ``cam``
        (n, 3) the camera positions. Missing or empty entries are left out.
    image_size : sequence of two numbers, optional
        ``(w, h)``: the border drawn on the image plane.
    target : array_like, optional
        The target's world points, drawn with the camera paths.
    title : str
        Prefix of the titles (the scenario).
    settle_px : float
        The error drawn as a dashed line.

    Returns
    -------
    dict of str to pathlib.Path
        The written files, by name without ``.png``.
    """
    folder = Path(folder)
    return {"image_trajectories": _image_trajectories(folder / "image_trajectories.png", runs,
                                                      image_size, title),
            "error_norm": _error_norm(folder / "error_norm.png", runs, title, settle_px),
            "camera_paths": _camera_paths(folder / "camera_paths.png", runs, target, title)}
