"""A sweep's report: ``summary.md`` (success-rate tables) and the plots.

Plots (``plots/``): ``success_<param>.png``, the success rate against each varied
parameter (a line per scenario/robot/controller combination; numeric values with more
than 15 distinct values are binned); ``errors.png``, the distributions of the recorded
error metrics; ``heatmap.png``, the success rate over a two-parameter grid.
"""

from __future__ import annotations

import math
import re
from collections import Counter, defaultdict
from pathlib import Path

from armservo.sweep.results import param_columns

__all__ = ["write_summary", "write_plots", "series_of", "success_table"]

_MAX_LEVELS = 15
_BINS = 10
_RUNS_TABLE = 200


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _series_keys(spec) -> list[str]:
    return [k for k in ("scenario", "robot", "controller") if k in spec.varied]


def series_of(spec, row: dict) -> str:
    """The row's scenario/robot/controller combination (those that vary), as a label."""
    keys = _series_keys(spec)
    return " / ".join(str(row[k]) for k in keys) if keys else "all"


def _numeric(values: list) -> bool:
    vals = [v for v in values if v is not None]
    return bool(vals) and all(isinstance(v, int | float) and not isinstance(v, bool)
                              for v in vals)


def _levels(rows: list[dict], p: str) -> tuple[list, dict]:
    """Levels of parameter ``p`` (its values, or bins) and each row's level."""
    values = [r[p] for r in rows]
    if _numeric(values) and len(set(values)) > _MAX_LEVELS:
        lo, hi = min(values), max(values)
        w = (hi - lo) / _BINS or 1.0
        centers = [lo + (i + 0.5) * w for i in range(_BINS)]
        of = {r["run_id"]: centers[min(_BINS - 1, int((r[p] - lo) / w))] for r in rows}
        return centers, of
    if _numeric(values):
        levels = sorted(set(values))
    else:
        levels = list(dict.fromkeys(str(v) if isinstance(v, list) else v for v in values))
    of = {r["run_id"]: str(r[p]) if isinstance(r[p], list) else r[p] for r in rows}
    return levels, of


def success_table(spec, rows: list[dict], p: str) -> dict:
    """``{series: {level: (successes, runs)}}`` for parameter ``p``."""
    levels, of = _levels(rows, p)
    out: dict = defaultdict(lambda: {lv: [0, 0] for lv in levels})
    for r in rows:
        cell = out[series_of(spec, r)][of[r["run_id"]]]
        cell[0] += bool(r["success"])
        cell[1] += 1
    return {s: {lv: tuple(c) for lv, c in d.items()} for s, d in out.items()}


def _rate(k: int, n: int) -> str:
    return f"{k / n:.0%} ({k}/{n})" if n else "-"


def write_summary(spec, rows: list[dict], out: Path, total: int, note: str = "") -> Path:
    """Write ``summary.md``: outcomes, success rates by parameter (and over a
    two-parameter grid), the runs (small sweeps) and the errors.

    Parameters
    ----------
    spec : SweepSpec
    rows : list of dict
        The table's rows.
    out : Path
        The sweep folder.
    total : int
        Runs in the sweep.
    note : str
        A line saying why the sweep is incomplete.
    """
    params = param_columns(spec)
    lines = [f"# Sweep `{spec.name}`", "",
             f"- scenario{'s' * (len(spec.scenarios) > 1)}: "
             + ", ".join(f"`{s}`" for s in spec.scenarios),
             f"- runs: {len(rows)} of {total} recorded" + (f" ({note})" if note else ""),
             f"- success: `{spec.success.text}` (runs that stopped, were infeasible or "
             "raised never succeed)",
             "- varied: " + (", ".join(f"`{p}`" for p in spec.varied) or "nothing"),
             "- versions: " + ", ".join(sorted({str(r['version']) for r in rows})),
             "- outcomes: " + ", ".join(f"{k} {n}" for k, n in
                                        Counter(r["outcome"] for r in rows).most_common()),
             ""]
    series = list(dict.fromkeys(series_of(spec, r) for r in rows))
    by_series = Counter(series_of(spec, r) for r in rows)
    ok_series = Counter(series_of(spec, r) for r in rows if r["success"])
    lines += ["## Success rate", "", "| series | success |", "|---|---:|"]
    lines += [f"| {s} | {_rate(ok_series[s], by_series[s])} |" for s in series] + [""]
    for p in params:
        table = success_table(spec, rows, p)
        levels = list(next(iter(table.values()))) if table else []
        lines += [f"## Success rate by `{p}`", "", f"| {p} | " + " | ".join(series) + " |",
                  "|---:|" + "---:|" * len(series)]
        for lv in levels:
            lines.append(f"| {_fmt(lv)} | " + " | ".join(_rate(*table[s][lv]) for s in series)
                         + " |")
        lines.append("")
    grid = [p for p in spec.grid_params if p in params]
    if len(grid) == 2 and not spec.random:
        a, b = grid
        va, vb = spec.axes[a], spec.axes[b]
        for s in series:
            cells: dict = defaultdict(lambda: [0, 0])
            for r in rows:
                if series_of(spec, r) == s:
                    c = cells[(_key(r[a]), _key(r[b]))]
                    c[0] += bool(r["success"])
                    c[1] += 1
            lines += [f"## Success: `{a}` x `{b}`" + (f" ({s})" if s != "all" else ""), "",
                      f"| {a} \\ {b} | " + " | ".join(_fmt(x) for x in vb) + " |",
                      "|---:|" + "---:|" * len(vb)]
            for x in va:
                lines.append(f"| {_fmt(x)} | " + " | ".join(
                    _rate(*cells[(_key(x), _key(y))]) for y in vb) + " |")
            lines.append("")
    if rows and len(rows) <= _RUNS_TABLE:
        keys = _series_keys(spec) + params
        metrics = list(spec.record)
        lines += ["## Runs", "", "| # | " + " | ".join(keys) + " | status | "
                  + " | ".join(metrics) + " |",
                  "|---:|" + "---|" * len(keys) + "---|" + "---:|" * len(metrics)]
        for r in rows:
            st = r["status"] if len(r["status"]) <= 90 else r["status"][:87] + "..."
            lines.append(f"| {r['index']} | " + " | ".join(_fmt(r[k]) for k in keys)
                         + f" | {st.replace('|', '/')} | "
                         + " | ".join(_fmt(r.get(k)) for k in metrics) + " |")
        lines.append("")
    errors = [r for r in rows if r["outcome"] == "error"]
    if errors:
        lines += ["## Errors", ""]
        lines += [f"- `{r['run_id']}` (run {r['index']}): {r['error']}" for r in errors[:50]]
        if len(errors) > 50:
            lines.append(f"- ... and {len(errors) - 50} more (results.parquet, `error`)")
        lines.append("")
    lines += ["## Reproduce a row", "",
              "Each row's `command` column is the `armservo run` command of that run; add "
              "`--out DIR` (and `--json` for the summary). Its `options` column is the "
              "canonical JSON whose sha256 is the `run_id`.", ""]
    if rows:
        lines += [f"    {rows[0]['command']} --out runs/reproduce", ""]
    path = out / "summary.md"
    path.write_text("\n".join(lines))
    return path


def _key(v):
    return str(v) if isinstance(v, list) else v


def _file(p: str) -> str:
    return re.sub(r"[^\w]+", "_", p)


def write_plots(spec, rows: list[dict], out: Path) -> list[Path]:
    """The success-rate, error-distribution and heat-map plots in ``out/plots``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    folder = out / "plots"
    folder.mkdir(exist_ok=True)
    paths: list[Path] = []
    series = list(dict.fromkeys(series_of(spec, r) for r in rows))
    params = param_columns(spec)
    for p in params:
        table = success_table(spec, rows, p)
        levels = list(next(iter(table.values())))
        numeric = _numeric(levels)
        fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
        for i, s in enumerate(series):
            ks = [lv for lv in levels if table[s][lv][1]]
            y = [table[s][lv][0] / table[s][lv][1] for lv in ks]
            if numeric:
                ax.plot(ks, y, "o-", label=s)
            else:
                x = [levels.index(lv) + 0.8 * (i - (len(series) - 1) / 2) / len(series)
                     for lv in ks]
                ax.bar(x, y, width=0.8 / len(series), label=s)
        if not numeric:
            ax.set_xticks(range(len(levels)), [str(v) for v in levels])
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(p)
        ax.set_ylabel(f"success rate ({spec.success.text})")
        ax.grid(alpha=0.3)
        if len(series) > 1:
            ax.legend(fontsize=8)
        ax.set_title(f"{spec.name}: success rate against {p}")
        paths.append(_save(fig, folder / f"success_{_file(p)}.png"))
    if not params:
        fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
        ax.bar(series, [sum(r["success"] for r in rows if series_of(spec, r) == s)
                        / max(1, sum(series_of(spec, r) == s for r in rows)) for s in series])
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("success rate")
        paths.append(_save(fig, folder / "success.png"))
    metrics = [k for k in spec.record if ("error" in k or k.endswith("_px"))
               and _numeric([r.get(k) for r in rows])][:4]
    if metrics:
        fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6),
                                 squeeze=False, layout="constrained")
        for ax, k in zip(axes[0], metrics, strict=True):
            vals = [r[k] for r in rows if isinstance(r.get(k), int | float)
                    and math.isfinite(r[k])]
            pos = [v for v in vals if v > 0]
            log = bool(pos) and len(pos) == len(vals) and max(pos) > 100 * min(pos)
            if log:
                bins = np.geomspace(min(pos), max(pos), 21)
                ax.set_xscale("log")
            else:
                lo, hi = (min(vals), max(vals)) if vals else (0.0, 1.0)
                bins = np.linspace(lo, hi if hi > lo else lo + 1.0, 21)  # shared by series
            for s in series:
                v = [r[k] for r in rows if series_of(spec, r) == s
                     and isinstance(r.get(k), int | float) and math.isfinite(r[k])]
                if v:
                    ax.hist(v, bins=bins, alpha=0.6, label=s)
            ax.set_xlabel(k)
            ax.set_ylabel("runs")
            ax.grid(alpha=0.3)
        if len(series) > 1:
            axes[0, -1].legend(fontsize=8)
        fig.suptitle(f"{spec.name}: error distributions")
        paths.append(_save(fig, folder / "errors.png"))
    grid = [p for p in spec.grid_params if p in params]
    if len(grid) == 2 and not spec.random:
        paths.append(_heatmap(spec, rows, grid, series, folder / "heatmap.png"))
    return paths


def _heatmap(spec, rows, grid, series, path: Path) -> Path:
    import matplotlib.pyplot as plt
    import numpy as np

    a, b = grid
    va, vb = spec.axes[a], spec.axes[b]
    fig, axes = plt.subplots(1, len(series), figsize=(1.5 + max(3.0, 0.7 * len(vb)) * len(series),
                                                      1.6 + 0.35 * max(len(va), 6)),
                             squeeze=False, layout="constrained")
    for ax, s in zip(axes[0], series, strict=True):
        k, n = np.zeros((len(va), len(vb))), np.zeros((len(va), len(vb)))
        ia = {_key(x): i for i, x in enumerate(va)}
        ib = {_key(x): i for i, x in enumerate(vb)}
        for r in rows:
            if series_of(spec, r) == s:
                i, j = ia[_key(r[a])], ib[_key(r[b])]
                k[i, j] += bool(r["success"])
                n[i, j] += 1
        rate = np.where(n > 0, k / np.maximum(n, 1), np.nan)
        im = ax.imshow(rate, vmin=0, vmax=1, cmap="RdYlGn", aspect="auto", origin="lower")
        for i in range(len(va)):
            for j in range(len(vb)):
                if n[i, j]:
                    ax.text(j, i, f"{int(k[i, j])}/{int(n[i, j])}", ha="center", va="center",
                            fontsize=7)
        ax.set_xticks(range(len(vb)), [_fmt(x) for x in vb], fontsize=7)
        ax.set_yticks(range(len(va)), [_fmt(x) for x in va], fontsize=7)
        ax.set_xlabel(b)
        ax.set_ylabel(a)
        ax.set_title(s if s != "all" else spec.name, fontsize=9)
    fig.colorbar(im, ax=axes[0, -1], label="success rate")
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
