"""Where a sweep's runs execute, and the loop that records them as they finish.

- :class:`LocalPool`: a :class:`concurrent.futures.ProcessPoolExecutor` of long-lived
  spawned workers (one process runs many runs; the numba kernels load once per worker).
  A worker that dies breaks the pool: the runs it held are resubmitted to a fresh pool
  (three times at most), the others carry on.
  Workers die with the sweep: a worker whose parent is gone (SIGKILL) exits at once
  (``PR_SET_PDEATHSIG`` on Linux, and a thread that watches the parent's pid).
- :func:`warm_kernels`: before a pool or a local cluster of several workers starts, the
  parent compiles (or loads) once the kernels of each kind of run, so that the workers
  load them from the disk cache instead of each compiling them at once on the same cores.
- :class:`~armservo.sweep.cluster.DaskCluster`: a :class:`distributed.Client` on an
  existing scheduler (``tcp://HOST:PORT``) or on a quiet local cluster it starts. Dask
  reschedules the runs of a lost worker itself; a run that kills its workers
  (``KilledWorker``) is reported as lost, not recorded.

:func:`execute` submits the missing runs, appends each finished row to ``rows.jsonl``
(:class:`~armservo.sweep.results.RowStore`) at once, and rewrites the tables now and
then. SIGINT and SIGTERM stop it: in-flight runs are dropped (not recorded), the
workers end, the tables are written, and the exit status is 128 + the signal.
"""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import sys
import threading
import time
from pathlib import Path

from armservo.sweep.task import run_task

__all__ = ["run_task", "LocalPool", "execute", "die_with_parent", "warm_kernels", "BLAS_ENV"]


BLAS_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
"""One BLAS thread per worker, as Dask's nanny sets it: no oversubscription, and the
same arithmetic on the pool and on Dask."""

_TABLE_EVERY_S = 15.0
_MAX_RESTARTS = 3


_PR_SET_PDEATHSIG = 1
_WATCH_S = 0.25


def _worker_init(parent: int | None = None) -> None:
    """Pool workers leave SIGINT and SIGTERM to the parent (a run in progress still
    stops on them: its result is then dropped), and die with the parent ``parent``
    (:func:`die_with_parent`)."""
    from tqdm import tqdm

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if parent is not None:
        die_with_parent(parent)
    # tqdm's default lock is a multiprocessing semaphore, which a killed worker leaks
    tqdm.set_lock(threading.RLock())


def die_with_parent(parent: int) -> None:
    """End this process when its parent ``parent`` dies (a SIGKILLed sweep leaves no
    worker behind, nor the resource tracker their pipes keep alive).

    On Linux the kernel sends SIGKILL at the parent's death (``PR_SET_PDEATHSIG``); a
    daemon thread also polls :func:`os.getppid` (other systems, and a worker busy in
    code that holds the GIL exits when it lets go).

    Parameters
    ----------
    parent : int
        The pid of the process that started this one.
    """
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:  # died before the line above
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(_WATCH_S)
        os._exit(1)

    threading.Thread(target=watch, name="armservo-parent-watch", daemon=True).start()


WARM_GROUPS = 8
"""The most kinds of run :func:`warm_kernels` builds (the rest compile in the workers)."""

_WARMED: set = set()  # the kinds of run whose kernels this process has loaded


def _kernel_group(run, kw: dict) -> tuple:
    """What decides which kernels a run's loop calls: its scenario, robot (and its
    default resolver and null-space objective), controller, resolver, objective,
    obstacles and whether the sensor is the ideal camera (the compiled tick)."""
    sensor = kw.get("sensor")
    return (run.scenario, kw.get("robot"), kw.get("controller"), kw.get("resolver"),
            kw.get("secondary"), kw.get("scene") is not None, bool(kw.get("collision")),
            kw.get("desired_video") is not None, sensor is None or sensor.ideal,
            None if sensor is None else sensor.features)


def warm_kernels(runs: list, say=None, limit: int = WARM_GROUPS) -> dict:
    """Compile, or load from the disk cache, in this process the kernels of each kind of
    run in ``runs`` (:func:`armservo.runner.warm_kernels` of the first run of each kind,
    at most ``limit`` kinds), once per process.

    A run that cannot be built here is skipped (it reports its own error when it runs),
    and the next run of its kind is tried instead (``2 * limit`` builds at most).

    Parameters
    ----------
    runs : list of Run
    say : callable, optional
        ``say(message)`` once, when a kernel starts compiling.
    limit : int
        The most kinds built.

    Returns
    -------
    dict
        ``kinds`` (warmed now), ``failed`` (builds that raised), ``compiled`` (kernels
        compiled), ``seconds``.
    """
    from armservo._jit import CompileWatch
    from armservo.runner import warm_kernels as warm_run
    from armservo.sweep.runs import parse_run_args, run_kwargs

    t0 = time.perf_counter()
    kinds = failed = compiled = 0
    with CompileWatch(say):  # announces the first compile only
        for run in runs:
            if kinds >= limit or kinds + failed >= 2 * limit:
                break
            try:
                kw = run_kwargs(parse_run_args(list(run.argv)))
                group = _kernel_group(run, kw)
            except Exception:  # noqa: BLE001 - the run says why when it runs
                failed += 1
                continue
            if group in _WARMED:
                continue
            try:
                compiled += warm_run(run.scenario, **kw)
            except Exception:  # noqa: BLE001 - as above; another run of its kind may build
                failed += 1
                continue
            _WARMED.add(group)
            kinds += 1
    return {"kinds": kinds, "failed": failed, "compiled": compiled,
            "seconds": time.perf_counter() - t0}


@contextlib.contextmanager
def _env(values: dict):
    """``os.environ`` with ``values`` set where unset (the children inherit it)."""
    old = {k: os.environ.get(k) for k in values}
    for k, v in values.items():
        os.environ.setdefault(k, v)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class LocalPool:
    """Runs on this machine: a pool of ``workers`` spawned processes.

    Parameters
    ----------
    workers : int, optional
        Processes (default: every core).
    """

    restartable = True
    local = True  # the runs' temporary folders go to the sweep folder

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.description = f"{self.workers} local process{'es' * (self.workers > 1)}"
        self.pool = None
        self.env = None
        self.start()

    def start(self) -> None:
        """A fresh pool (after a worker died, the old one is broken)."""
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        self.env = contextlib.ExitStack()
        self.env.enter_context(_env(BLAS_ENV))  # workers spawn on demand: while it lives
        # workers set PR_SET_PDEATHSIG, which fires when the thread that spawned them
        # ends: execute() submits to, restarts and shuts the pool in one thread
        self.pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"),
                                        initializer=_worker_init,
                                        initargs=(os.getpid(),))

    def submit(self, task: dict):
        """A future of :func:`run_task` ``(task)``."""
        return self.pool.submit(run_task, task)

    def is_lost(self, err: BaseException) -> bool:
        """The run was lost with its worker (not a result of the run)."""
        from concurrent.futures import CancelledError
        from concurrent.futures.process import BrokenProcessPool

        return isinstance(err, BrokenProcessPool | CancelledError)

    def restart(self) -> None:
        """Replace a broken pool."""
        self.shutdown(kill=True)
        self.start()

    def shutdown(self, kill: bool = False) -> None:
        """End the pool; ``kill``: now, dropping the runs in progress."""
        if self.pool is None:
            return
        pool, self.pool = self.pool, None
        self.env.close()
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=not kill, cancel_futures=True)
        if kill:
            for p in procs:
                with contextlib.suppress(Exception):
                    p.kill()
            for p in procs:
                with contextlib.suppress(Exception):
                    p.join(10)
            with contextlib.suppress(Exception):
                pool.shutdown(wait=True)  # joins its thread, closes its queues


class _Stop:
    """SIGINT/SIGTERM in the parent: the first asks the loop to stop; a second one
    raises KeyboardInterrupt."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.old: dict = {}

    def __enter__(self) -> _Stop:
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self.old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, old in self.old.items():
            signal.signal(s, old)

    def _handle(self, signum: int, frame) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum


def execute(spec, runs: list, out: Path, executor, store, done_before: int = 0,
            progress: bool = True, on_tables=None) -> dict:
    """Run ``runs`` (the missing ones of ``spec``) on ``executor`` and record each.

    Parameters
    ----------
    spec : SweepSpec
    runs : list of Run
        The runs to do.
    out : Path
        The sweep folder.
    executor : LocalPool or DaskCluster
    store : RowStore
        Where each finished row is appended at once.
    done_before : int
        Runs of the sweep recorded before (for the progress bar).
    progress : bool
        A progress bar with an ETA on stderr.
    on_tables : callable, optional
        ``on_tables()`` rewrites the tables (every 15 s and at the end).

    Returns
    -------
    dict
        ``done`` (rows recorded), ``lost`` (runs lost with their workers), ``signal``
        (the signal that stopped it, or None).
    """
    from tqdm import tqdm

    from armservo.sweep.results import make_row

    scratch = str(out / ".tmp") if getattr(executor, "local", False) else None
    tasks = {r.run_id: {"run_id": r.run_id, "argv": list(r.argv), "record": list(spec.record),
                        "keep": spec.keep_runs,
                        "run_dir": str(out / "runs" / r.run_id) if spec.keep_runs else None,
                        "scratch": scratch} for r in runs}
    by_id = {r.run_id: r for r in runs}
    results: queue.Queue = queue.Queue()
    pending: dict = {}  # run_id -> generation of the pool it went to
    gen = [0]
    lost: list[str] = []
    counts: dict = {}

    def submit(rid: str) -> None:
        pending[rid] = gen[0]
        fut = executor.submit(tasks[rid])
        fut.add_done_callback(lambda f, rid=rid, g=gen[0]: results.put((rid, g, f)))

    bar = tqdm(total=done_before + len(runs), initial=done_before, unit="run", desc=spec.name,
               disable=None if progress else True, file=sys.stderr, dynamic_ncols=True,
               smoothing=0.1)  # None: on a terminal only
    stop = _Stop()
    done = 0
    broken: list[str] = []

    def take(rid: str, g: int, fut) -> None:
        nonlocal done, broken
        if pending.get(rid) != g:
            return  # a stale future of a replaced pool
        err = fut.exception() if not fut.cancelled() else _cancelled()
        if err is not None and executor.is_lost(err):
            del pending[rid]
            broken.append(rid)
            if stop.signum is None and not any(v == g for v in pending.values()):
                if executor.restartable and gen[0] < _MAX_RESTARTS:  # the pool's last one
                    print(f"armservo: a worker was lost; restarting the pool and "
                          f"resubmitting {len(broken)} run(s)", file=sys.stderr)
                    executor.restart()
                    gen[0] += 1
                    for b in broken:
                        submit(b)
                else:
                    lost.extend(broken)
                broken = []
            return
        del pending[rid]
        res = fut.result() if err is None else _failed(rid, err)
        if res.get("interrupted"):
            if stop.signum is None:  # a signal to the worker only: run it again
                submit(rid)
            return
        row = make_row(by_id[rid], res, spec)
        store.append(row)
        done += 1
        counts[row["outcome"]] = counts.get(row["outcome"], 0) + 1
        bar.set_postfix(counts, refresh=False)
        bar.update()

    last_tables = time.monotonic()
    with stop:
        try:
            for r in runs:
                submit(r.run_id)
            while pending and stop.signum is None:
                try:
                    take(*results.get(timeout=0.2))
                except queue.Empty:
                    continue
                if on_tables is not None and time.monotonic() - last_tables > _TABLE_EVERY_S:
                    on_tables()
                    last_tables = time.monotonic()
            while True:  # stopping: keep the runs that finished meanwhile
                try:
                    take(*results.get_nowait())
                except queue.Empty:
                    break
        finally:
            bar.close()
            executor.shutdown(kill=bool(pending) or stop.signum is not None)
    lost += broken
    return {"done": done, "lost": lost, "signal": stop.signum, "dropped": len(pending)}


def _cancelled() -> BaseException:
    from concurrent.futures import CancelledError

    return CancelledError()


def _failed(rid: str, err: BaseException) -> dict:
    """The result of a run whose task itself failed (not in the run: e.g. pickling)."""
    import armservo

    msg = f"{type(err).__name__}: {err}"
    return {"run_id": rid, "status": f"error: {msg}", "error": msg, "traceback": None,
            "metrics": {}, "version": armservo.__version__, "interrupted": False,
            "wall_s": None, "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S")}
