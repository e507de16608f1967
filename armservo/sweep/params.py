"""The checks of a sweep spec's parameters: the run options of
:data:`armservo.options.RUN_OPTIONS` that a sweep accepts, and ``gains.NAME``; each value
of its type and inside its option's domain, each ``[random]`` distribution well formed.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from armservo.options import SWEEP, options_for
from armservo.sweep.limits import SweepSpecError, count_runs

__all__ = ["OPTIONS", "META", "KEY", "unknown", "taken", "flat_gains", "check_gain",
           "check_param", "check_value", "parse_random"]

OPTIONS = {o.name: o for o in options_for(SWEEP) if o.type != "gains"}
"""The run options a spec may fix or vary (``armservo run`` flags); gains are
``gains.NAME``."""

META = {"name", "scenario", "scenarios", "robots", "controllers", "record", "keep_runs",
        "success"}
"""The keys of ``[sweep]`` that are not run options."""
KEY = re.compile(r"^[A-Za-z_]\w*$")
_DISTS = ("uniform", "loguniform", "int", "choice")


def unknown(k: str, where: str) -> str:
    """The message for an unknown parameter ``k`` of table ``where`` (with a guess)."""
    import difflib

    close = difflib.get_close_matches(k, list(OPTIONS) + sorted(META), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return (f"{where}: unknown parameter {k!r}{hint}; run options: "
            f"{', '.join(OPTIONS)}, gains.NAME")


def taken(k: str, fixed: dict, axes: dict) -> None:
    """Refuse a parameter given a second time (:class:`SweepSpecError`)."""
    if k in fixed or k in axes or (k.startswith("gains.") and k[6:] in fixed["gains"]):
        raise SweepSpecError(f"{k} is given twice (fixed in [sweep], or varied in [grid] "
                             "or [random], or as robots/controllers); give it once")


def flat_gains(table: dict, where: str) -> dict:
    """``gains = {K_v = [...]}`` (a TOML dotted key) as ``gains.K_v``."""
    out = {}
    for k, v in table.items():
        if k == "gains" and isinstance(v, dict):
            out.update({f"gains.{g}": x for g, x in v.items()})
        else:
            out[k] = v
    for k in out:
        if not (k in OPTIONS or (k.startswith("gains.") and KEY.match(k[6:]))):
            raise SweepSpecError(unknown(k, where))
    return out


def check_gain(name: str, v):
    """A gain's value: a finite number (as float) or a non-empty list of them."""
    if not KEY.match(name):
        raise SweepSpecError(f"gains: {name!r} is not a gain name")
    vals = v if isinstance(v, list) else [v]
    if not vals or not all(isinstance(x, int | float) and not isinstance(x, bool)
                           and math.isfinite(x) for x in vals):
        raise SweepSpecError(f"gains.{name}: give a finite number or a list of them, got {v!r}")
    return [float(x) for x in vals] if isinstance(v, list) else float(v)


def check_param(k: str, v, base: Path):
    """:func:`check_gain` for ``gains.NAME``, else :func:`check_value`."""
    return check_gain(k[6:], v) if k.startswith("gains.") else check_value(k, v, base)


def check_value(k: str, v, base: Path):
    """``v`` as option ``k``'s type, in its domain (ints as floats for float options).

    Raises
    ------
    SweepSpecError
        Another type, a value outside the domain, a missing scene or desired video.
    """
    opt = OPTIONS[k]
    bad = SweepSpecError(f"{k} must be {opt.describe()}, got {v!r}")
    if opt.type == "bool":
        if not isinstance(v, bool):
            raise bad
        return v
    if opt.type == "str":
        if not isinstance(v, str) or not v:
            raise bad
        if opt.choices is not None and v not in opt.choices:
            raise bad
        if opt.path or k == "robot":
            p = Path(v).expanduser()
            p = p if p.is_absolute() else base / p
            if opt.path:
                if not (p.is_file() or (k == "desired_video" and p.is_dir())):
                    what = "file" if k == "scene" else "video file or folder of frames"
                    raise SweepSpecError(f"{k}: no such {what}: {p} (relative paths are "
                                         "relative to the spec's folder)")
                return str(p)
            return str(p) if p.suffix == ".toml" else v
        return v
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise bad
    if opt.type == "int":
        if not float(v).is_integer():
            raise bad
        v = int(v)
    else:
        v = float(v)
    if opt.choices is not None and v not in opt.choices:
        raise bad
    if opt.domain is not None and not opt.domain.contains(v):
        raise bad
    return v


def parse_random(rnd, fixed: dict, axes: dict, base: Path) -> dict:
    """The ``[random]`` table checked: ``{"seed", "count", "params": {name: (dist,
    args)}}`` (params sorted), each range's ends inside the option's domain."""
    if not isinstance(rnd, dict):
        raise SweepSpecError("[random] must be a table: seed, count and ranges")
    rnd = dict(rnd)
    seed, count = rnd.pop("seed", None), rnd.pop("count", None)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepSpecError(f"[random] seed (the sampler's) must be an integer >= 0, got "
                             f"{seed!r}")
    if isinstance(count, bool) or not isinstance(count, int) or count <= 0:
        raise SweepSpecError(f"[random] count must be an integer > 0, got {count!r}")
    count_runs(axes, {"count": count})  # the grid so far times count
    params = {}
    flat = flat_gains(rnd, "[random]")
    if not flat:
        raise SweepSpecError("[random] gives no parameter to sample")
    for k, d in flat.items():
        taken(k, fixed, axes)
        if not isinstance(d, dict) or len(d) != 1 or next(iter(d)) not in _DISTS:
            raise SweepSpecError(f"[random] {k}: give one of {{uniform = [lo, hi]}}, "
                                 f"{{loguniform = [lo, hi]}}, {{int = [lo, hi]}}, "
                                 f"{{choice = [values]}}; got {d!r}")
        dist, args = next(iter(d.items()))
        if not isinstance(args, list):
            raise SweepSpecError(f"[random] {k}: {dist} takes a list, got {args!r}")
        if dist == "choice":
            if not args:
                raise SweepSpecError(f"[random] {k}: choice needs at least one value")
            args = [check_param(k, v, base) for v in args]
        else:
            if len(args) != 2 or not all(isinstance(x, int | float) and not isinstance(x, bool)
                                         and math.isfinite(x) for x in args):
                raise SweepSpecError(f"[random] {k}: {dist} takes [lo, hi] (finite numbers), "
                                     f"got {args!r}")
            lo, hi = args
            if not lo < hi:
                raise SweepSpecError(f"[random] {k}: invalid range [{lo}, {hi}]: lo must be "
                                     "below hi")
            if dist == "loguniform" and lo <= 0:
                raise SweepSpecError(f"[random] {k}: loguniform needs lo > 0, got {lo}")
            if dist == "int" and not (float(lo).is_integer() and float(hi).is_integer()):
                raise SweepSpecError(f"[random] {k}: int takes integer bounds, got {args!r}")
            if k.startswith("gains."):
                pass  # any finite range
            elif OPTIONS[k].type not in ("float", "int") or OPTIONS[k].choices is not None:
                raise SweepSpecError(f"[random] {k} is not a numeric range option: use "
                                     f"{{choice = [...]}}")
            else:
                for x in (lo, hi):  # both ends in the option's domain
                    try:
                        check_value(k, x, base)
                    except SweepSpecError as err:
                        raise SweepSpecError(f"[random] {k}: invalid range [{lo}, {hi}]: "
                                             f"{err}") from None
            args = [float(lo), float(hi)]
        params[k] = (dist, args)
    return {"seed": seed, "count": count, "params": dict(sorted(params.items()))}
