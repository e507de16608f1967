"""One run of a sweep, as a worker process executes it (on the local pool or on Dask):
parsed from its ``armservo run`` arguments, run headless, and returned as a result that
never raises."""

from __future__ import annotations

import os
import time
from pathlib import Path

__all__ = ["run_task"]


def _plain(v):
    """A summary value as JSON-able data (numpy scalars and arrays as Python ones)."""
    if hasattr(v, "tolist"):
        return v.tolist()
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


def run_task(task: dict) -> dict:
    """Run one sweep run in this process and return its result (never raises for a run
    that fails: its error is in the result).

    Parameters
    ----------
    task : dict
        ``run_id``, ``argv`` (``armservo run`` arguments), ``record`` (summary keys),
        ``keep`` (keep the folder, with plots), ``run_dir`` (the kept folder), ``scratch``
        (parent folder of a temporary run folder; None: the system's).

    Returns
    -------
    dict
        ``run_id``, ``status``, ``error``, ``traceback``, ``metrics``, ``version``,
        ``wall_s``, ``finished_at``, ``interrupted`` (stopped by a signal: not a result),
        ``worker`` (the pid of the process that ran it), ``span`` (its start and end,
        ``time.time()`` seconds) and ``cpu_s`` (the CPU time of its process meanwhile):
        throughput measurements, not stored in the rows.
    """
    import contextlib
    import shutil
    import tempfile
    import traceback

    import armservo
    from armservo.errors import RunInterrupted
    from armservo.sim.files import scratch
    from armservo.sweep.runs import parse_run_args, run_kwargs

    t0, start, cpu = time.perf_counter(), time.time(), time.process_time()
    out = {"run_id": task["run_id"], "status": None, "error": None, "traceback": None,
           "metrics": {}, "version": armservo.__version__, "interrupted": False}
    tmp = None
    if task.get("run_dir"):
        folder = Path(task["run_dir"])
    else:
        if task.get("scratch"):
            Path(task["scratch"]).mkdir(parents=True, exist_ok=True)
        tmp = tempfile.mkdtemp(prefix=f"{task['run_id']}-", dir=task.get("scratch"))
        folder = Path(tmp) / "run"
    try:
        from armservo.runner import run_scenario

        args = parse_run_args(list(task["argv"]))
        # a temporary folder is removed below: its writes need not survive a power cut
        with contextlib.nullcontext() if tmp is None else scratch():
            summary = run_scenario(args.scenario, out=folder, headless=True,
                                   progress=False, replay=False, verbose=False,
                                   overwrite=True, plots=bool(task.get("keep")),
                                   **run_kwargs(args))
        out["status"] = str(summary.get("status"))
        out["interrupted"] = out["status"] in ("interrupted", "aborted")
        out["metrics"] = {k: _plain(summary.get(k)) for k in task["record"]}
    except RunInterrupted:
        out.update(status="interrupted", interrupted=True)
    except Exception as err:  # a run that raises is a row with its error
        msg = f"{type(err).__name__}: {err}"
        out.update(status=f"error: {msg}", error=msg, traceback=traceback.format_exc())
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    out["wall_s"] = round(time.perf_counter() - t0, 4)
    out["worker"], out["span"] = os.getpid(), (start, time.time())
    out["cpu_s"] = round(time.process_time() - cpu, 4)
    out["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    return out
