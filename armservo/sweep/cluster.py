"""Dask distributed: a sweep's runs on an existing scheduler or on a local cluster.

:func:`local_cluster` starts the cluster ``--local-cluster N`` runs on: a scheduler in
this process and ``N`` single-threaded worker processes (nannies), all on 127.0.0.1,
with no HTTP server at all (a scheduler serves its routes on 8787 even when the
dashboard is off: :class:`QuietScheduler` and :class:`QuietWorker` start none) and
without the workers' statistical profiler (:data:`QUIET_CONFIG`).

This module imports distributed: import it only to use Dask.
"""

from __future__ import annotations

import contextlib
import logging
import os

import dask
from distributed import Client, Nanny, Scheduler, SpecCluster, Worker

from armservo.errors import ArmservoError

__all__ = ["ClusterError", "DaskCluster", "QuietScheduler", "QuietWorker", "QUIET_CONFIG",
           "local_cluster"]

QUIET_CONFIG = {"distributed.worker.profile.enabled": False}
"""Dask settings of the clusters armservo starts: no statistical profiler in the workers
(it sampled every 10 ms and took a fifth of a sweep's CPU)."""


class ClusterError(ArmservoError):
    """The Dask scheduler cannot be reached or the cluster cannot start."""


class _NoHTTP:
    """A Dask server that starts no HTTP server (no dashboard, no routes, no port)."""

    def start_http_server(self, routes, dashboard_address, default_port=0,
                          ssl_options=None) -> None:
        """Start nothing (distributed's servers call it unconditionally)."""
        return None


class QuietScheduler(_NoHTTP, Scheduler):
    """A :class:`distributed.Scheduler` without an HTTP server."""


class QuietWorker(_NoHTTP, Worker):
    """A :class:`distributed.Worker` without an HTTP server."""


def local_cluster(n: int, host: str = "127.0.0.1") -> SpecCluster:
    """A local Dask cluster of ``n`` single-threaded worker processes, quiet (see the
    module docstring): what ``distributed.LocalCluster(n_workers=n, threads_per_worker=1,
    processes=True, dashboard_address=None)`` would start, minus its HTTP servers and
    profiler.

    Parameters
    ----------
    n : int
        Worker processes.
    host : str
        The interface everything listens on.

    Returns
    -------
    distributed.SpecCluster
    """
    from distributed.worker_memory import parse_memory_limit

    log = logging.getLogger("armservo.sweep")
    common = {"host": host, "protocol": "tcp://", "dashboard": False,
              "dashboard_address": None}
    worker = {"cls": Nanny, "options": {
        **common, "nthreads": 1, "services": {}, "silence_logs": logging.ERROR,
        "memory_limit": parse_memory_limit("auto", 1, n, logger=log),
        "worker_class": QuietWorker}}
    scheduler = {"cls": QuietScheduler, "options": {**common, "port": 0, "services": {}}}
    with dask.config.set(QUIET_CONFIG):  # each nanny passes it on to its worker
        return SpecCluster(scheduler=scheduler, workers={i: worker for i in range(n)},
                           worker=worker, silence_logs=logging.ERROR,
                           scheduler_sync_interval=1)


class DaskCluster:
    """Runs on a Dask distributed cluster.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler, e.g. ``tcp://10.0.0.5:8786``.
    local : int, optional
        Start a quiet local cluster of this many single-threaded worker processes
        instead (:func:`local_cluster`).
    """

    restartable = False
    local = False  # the runs' temporary folders are the workers' own

    def __init__(self, scheduler: str | None = None, local: int | None = None) -> None:
        self.cluster = None
        try:
            if local is not None:
                self.cluster = local_cluster(int(local))
                self.client = Client(self.cluster)
                self.description = f"a Dask LocalCluster of {int(local)} workers"
            else:
                self.client = Client(scheduler, timeout="30s")
                n = len(self.client.scheduler_info().get("workers", {}))
                self.description = f"the Dask cluster at {scheduler} ({n} workers now)"
        except (OSError, TimeoutError, ValueError) as err:
            if self.cluster is not None:
                self.cluster.close()
            where = f"a LocalCluster of {local}" if local is not None else scheduler
            raise ClusterError(f"cannot run on {where}: {type(err).__name__}: {err}") from err
        self.workers = max(1, int(local or 0) or
                           len(self.client.scheduler_info().get("workers", {})))
        self.token = os.urandom(4).hex()
        self.futures: list = []

    def submit(self, task: dict):
        """A Dask future of :func:`armservo.sweep.task.run_task` ``(task)``."""
        from armservo.sweep.task import run_task

        f = self.client.submit(run_task, task, key=f"armservo-run-{task['run_id']}-"
                               f"{self.token}", pure=False)
        self.futures.append(f)
        return f

    def is_lost(self, err: BaseException) -> bool:
        """The run was lost with its workers or the connection."""
        from concurrent.futures import CancelledError

        from distributed.comm.core import CommClosedError
        from distributed.scheduler import KilledWorker

        return isinstance(err, KilledWorker | CancelledError | CommClosedError)

    def restart(self) -> None:  # pragma: no cover - not restartable
        raise NotImplementedError

    def shutdown(self, kill: bool = False) -> None:
        """Cancel what is left and close the client (and the local cluster)."""
        with contextlib.suppress(Exception):
            if kill and self.futures:
                self.client.cancel(self.futures, force=True)
        with contextlib.suppress(Exception):
            self.client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()
