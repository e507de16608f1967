"""The ends of a run's folder: the folder a run writes (:class:`RunFolder`), checked before
anything is built, its provisional summary, and its final one whatever ends the run (an
exception, a signal, a second signal, a scenario that cannot run).
"""

from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path

from armservo.errors import FeasibilityError, RunInterrupted
from armservo.sim.run import signame
from armservo.sim.run_folder import RunFolder

__all__: list[str] = []  # the runner's helpers: none is public


def _folder(out, name: str, overwrite: bool) -> RunFolder:
    if isinstance(out, RunFolder):
        return out
    return RunFolder(out, overwrite) if out is not None else RunFolder.fresh("runs", name)


def _check_folder(out, name: str, overwrite: bool) -> None:
    """Everything the folder needs, before anything is built, created or removed."""
    if isinstance(out, RunFolder):
        return
    RunFolder.check(Path("runs") / name / ".new" if out is None else out, overwrite)


def _aborter(ctx: dict):
    """``on_abort``: the last word before a second signal ends the process."""
    def abort(signum: int) -> None:
        print(f"armservo: aborted ({signame(signum)})", file=sys.stderr, flush=True)
        if "folder" in ctx:
            _aborted(ctx["folder"], ctx["head"], signum)
    return abort


def _aborted(folder: RunFolder, head: dict, signum: int) -> None:
    folder.write_summary({**head, "status": "aborted", "signal": signame(signum),
                          "note": "a second signal ended the process at once; the signals "
                                  "written so far are in signals/"})


@contextlib.contextmanager
def _finalizing(folder: RunFolder, head: dict):
    """Whatever ends the block, the summary is final: an exception that escapes before a
    final summary was written is recorded as ``error: <Type>: <message>`` (or
    ``interrupted``), then raised."""
    try:
        yield
    except BaseException as err:
        if not folder.finalized:
            if isinstance(err, RunInterrupted | KeyboardInterrupt):
                signum = getattr(err, "signum", 2)
                status = {"status": "interrupted", "signal": signame(signum)}
            else:
                status = {"status": f"error: {type(err).__name__}: {err}"}
            with contextlib.suppress(Exception):
                folder.write_summary({**head, **status})
        raise


def _infeasible(folder: RunFolder, head: dict, motion_scale: float, err: FeasibilityError,
                verbose: bool) -> dict:
    """The folder of a scenario that cannot run on this robot and camera."""
    summary = {**head, "status": f"infeasible: FeasibilityError: {err}", "phase": err.phase,
               "time_s": err.time, "quantity": err.quantity, "remedy": err.remedy,
               "motion_scale": motion_scale, "files": {"summary": "summary.json"}}
    summary = folder.write_summary(summary)
    if verbose:
        print(f"{head['scenario']}: {summary['status']}")
        print(f"results: {folder.path.resolve()}")
    return summary


def _head(built, folder: RunFolder) -> dict:
    head = {"scenario": built.name, "robot": built.robot_name,
            "controller": built.extra_summary.get("controller", "hu"), "status": "running",
            "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "folder": str(folder.path.resolve())}
    folder.write_summary(head, provisional=True)
    return head
