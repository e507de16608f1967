"""``armservo sweep SPEC.toml --out DIR``: many runs from one spec, resumable.

The spec (:mod:`armservo.sweep.spec`) names the scenario(s), robots, controllers, the
fixed run options, the parameters to vary (``[grid]``: the cartesian product;
``[random]``: ``count`` samples with a ``seed``), the summary keys to record and a
success criterion. Every run is checked before any starts.

Runs execute on all local cores by default (a process pool), on a Dask cluster with
``--scheduler tcp://HOST:PORT``, or on a Dask LocalCluster with ``--local-cluster N``
(:mod:`armservo.sweep.execute`); before several local workers start, this process
loads (or compiles once) the kernels they need. Each finished run is appended to
``DIR/rows.jsonl`` at once; ``DIR/results.parquet`` and ``.csv`` (one row per run),
``summary.md`` and ``plots/`` are written from it (:mod:`armservo.sweep.results`,
:mod:`armservo.sweep.report`). The same command started again runs only the missing
runs (a run is identified by a hash of its options). Each row's ``command`` column is
the ``armservo run`` command that reproduces it exactly.

This module imports only argparse at the top: the CLI imports it to build its parser.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_arguments", "command", "run_sweep"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``armservo sweep`` arguments."""
    parser.add_argument("spec", help="the sweep spec, a TOML file (see examples/sweeps/)")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="sweep folder (default runs/sweep/SPEC-NAME); started again "
                             "on the same folder, only the missing runs run")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local worker processes (default: every core)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on the Dask cluster of this scheduler, e.g. "
                            "tcp://HOST:8786")
    where.add_argument("--local-cluster", type=int, default=None, metavar="N",
                       help="start a Dask LocalCluster of N worker processes and run on it")
    parser.add_argument("--retry-errors", action="store_true",
                        help="run again the recorded runs that raised")
    parser.add_argument("--dry-run", action="store_true",
                        help="check the spec and count the runs; run nothing")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def command(args: argparse.Namespace) -> int:
    """Run ``armservo sweep``; the exit status (0 done, 1 runs lost with their
    workers, 128 + N stopped by signal N)."""
    import sys

    from armservo.errors import ConfigError

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.local_cluster is not None and args.local_cluster < 1:
        raise ConfigError(f"--local-cluster must be >= 1, got {args.local_cluster}")
    res = run_sweep(args.spec, args.out, workers=args.workers, scheduler=args.scheduler,
                    local_cluster=args.local_cluster, progress=not args.quiet,
                    retry_errors=args.retry_errors, dry_run=args.dry_run)
    print(res["message"], file=sys.stderr if res["status"] else sys.stdout)
    return res["status"]


def run_sweep(spec, out: str | Path | None = None, workers: int | None = None,
              scheduler: str | None = None, local_cluster: int | None = None,
              progress: bool = True, retry_errors: bool = False,
              dry_run: bool = False) -> dict:
    """Run a sweep (only its missing runs) and write its results.

    Parameters
    ----------
    spec : path or SweepSpec
        The spec file, or a parsed spec (:func:`armservo.sweep.spec.spec_from_dict`).
    out : path, optional
        The sweep folder (default ``runs/sweep/<spec name>``).
    workers : int, optional
        Local worker processes (default: every core).
    scheduler : str, optional
        Address of a Dask scheduler to run on.
    local_cluster : int, optional
        Start a Dask LocalCluster of this many workers and run on it.
    progress : bool
        Show a progress bar with an ETA.
    retry_errors : bool
        Run again the recorded runs that raised.
    dry_run : bool
        Check the spec and count the runs only.

    Returns
    -------
    dict
        ``status`` (exit status), ``message``, ``runs``, ``done`` (recorded before and
        now), ``ran`` (now), ``lost``, ``folder``, ``rows`` (the table's rows).

    Raises
    ------
    SweepSpecError
        An invalid spec or run (too many runs: ``SweepTooLargeError``), before anything
        runs.
    OutputError
        The folder cannot be created or written (``UnsafeOutputPathError``: a non-empty
        folder that holds no sweep), before anything runs.
    SweepLockedError
        Another sweep is writing the folder.
    """
    import os
    import shutil
    import sys

    from armservo.errors import OutputError
    from armservo.sweep.execute import LocalPool, execute, warm_kernels
    from armservo.sweep.folder import check_out
    from armservo.sweep.report import write_plots, write_summary
    from armservo.sweep.results import RowStore, lock, write_tables
    from armservo.sweep.runs import validate_runs
    from armservo.sweep.spec import SweepSpec, check_name, load_spec

    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    runs = validate_runs(spec)
    folder = check_out(out if out is not None
                       else Path("runs") / "sweep" / check_name(spec.name))
    if dry_run:
        store = RowStore(folder)
        have = store.load(repair=False)  # no lock held: read only
        _warn_rows(store, moved=False)
        todo = sum(r.run_id not in have for r in runs)
        return {"status": 0, "runs": len(runs), "done": len(runs) - todo, "ran": 0,
                "lost": [], "folder": folder, "rows": [],
                "message": f"sweep {spec.name}: {len(runs)} runs valid; {todo} to run in "
                           f"{folder}"}
    with lock(folder):
        if spec.source:
            try:
                (folder / "spec.toml").write_text(spec.source)
            except OSError as err:
                raise OutputError(f"cannot write {folder / 'spec.toml'}: {err} (nothing "
                                  "ran)") from err
        store = RowStore(folder)
        stored = store.load()
        _warn_rows(store, moved=True)
        ids = {r.run_id for r in runs}
        if retry_errors:
            for rid in [k for k, v in stored.items() if v.get("outcome") == "error"]:
                stored.pop(rid)
        todo = [r for r in runs if r.run_id not in stored]
        before = sum(rid in ids for rid in stored)
        shutil.rmtree(folder / ".tmp", ignore_errors=True)
        res = {"done": 0, "lost": [], "signal": None, "dropped": 0}
        if todo:
            n = min(len(todo), local_cluster or max(1, int(workers or os.cpu_count() or 1)))
            if not scheduler and n > 1:  # the workers load the kernels, not compile them
                warm_kernels(todo, say=(lambda msg: print(
                    f"armservo: before the workers start: {msg}", file=sys.stderr))
                    if progress else None)
            if scheduler or local_cluster:
                from armservo.sweep.cluster import DaskCluster

                where = (DaskCluster(scheduler=scheduler) if scheduler else
                         DaskCluster(local=local_cluster))
            else:
                where = LocalPool(workers)
            print(f"sweep {spec.name}: {len(runs)} runs, {before} recorded, {len(todo)} to "
                  f"run on {where.description}", file=sys.stderr)
            try:
                res = execute(spec, todo, folder, where, store, done_before=before,
                              progress=progress,
                              on_tables=lambda: write_tables(spec, store.rows, folder))
            finally:
                store.close()
                shutil.rmtree(folder / ".tmp", ignore_errors=True)
        rows = write_tables(spec, store.rows, folder)
        missing = len(runs) - len(rows)
        if res["signal"] is not None:
            import signal

            note = (f"stopped by {signal.Signals(res['signal']).name}; {missing} runs "
                    "missing: run the same command again")
            status = 128 + int(res["signal"])
        elif res["lost"]:
            note = (f"{len(res['lost'])} runs lost with their workers: run the same command "
                    "again")
            status = 1
        else:
            note, status = "", 0
        write_summary(spec, rows, folder, len(runs), note)
        if status == 0 and rows:
            write_plots(spec, rows, folder)
    outcomes: dict = {}
    for r in rows:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    ok = sum(bool(r["success"]) for r in rows)
    msg = (f"sweep {spec.name}: {len(rows)} of {len(runs)} runs recorded ("
           + ", ".join(f"{k} {n}" for k, n in outcomes.items()) + f"); success {ok}/"
           f"{len(rows)}; results: {folder / 'results.parquet'}, {folder / 'summary.md'}")
    if note:
        msg += f"\narmservo: sweep incomplete: {note}"
    return {"status": status, "message": msg, "runs": len(runs), "done": len(rows),
            "ran": res["done"], "lost": res["lost"], "folder": folder, "rows": rows}


def _warn_rows(store, moved: bool) -> None:
    """Say which lines of rows.jsonl were set aside (their runs run again)."""
    import sys

    if store.problems:
        where = f"moved to {store.quarantine}" if moved else "skipped (a dry run moves nothing)"
        print(f"armservo: warning: {store.path}: {len(store.problems)} line(s) that are not "
              f"rows {where}, their runs count as missing ("
              + "; ".join(store.problems[:3]) + ("; ..." if len(store.problems) > 3 else "")
              + ")", file=sys.stderr)
