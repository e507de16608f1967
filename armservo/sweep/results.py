"""A sweep's results: ``rows.jsonl`` as runs finish, ``results.parquet`` and ``.csv``.

``rows.jsonl`` is the store: the parent appends one JSON line per finished run and
syncs it to disk, so a sweep killed at any moment keeps every row it reported. A line
that is not a row (a torn last line of a killed write, text that is not JSON, a row
without a string ``run_id`` and ``status`` or whose ``metrics`` is not a table) is moved
to ``rows.quarantine.jsonl`` when the store is opened again, with a warning: its run
counts as missing and runs again; nothing is dropped. The tables are
rebuilt from it (rows of the current spec, in run order), written to a temporary file
and renamed into place.

Columns: ``run_id``, ``index``, ``scenario``, ``robot``, ``controller``, the varied
parameters, ``seed``, ``status``, ``outcome`` (``converged``, ``finished``,
``stopped``, ``infeasible`` or ``error``), ``success``, ``error``, the recorded
metrics, ``version``, ``command`` (the ``armservo run`` command that reproduces the
row), ``options`` (the run's canonical JSON, its identity), ``run_dir`` (kept runs),
``wall_s`` and ``finished_at``. :data:`VOLATILE_COLUMNS` differ between two runs of the
same sweep (times); every other column is deterministic.
"""

from __future__ import annotations

import contextlib
import json
import os
import reprlib
from pathlib import Path

from armservo.errors import ArmservoError

__all__ = ["RowStore", "SweepLockedError", "make_row", "table_rows", "write_tables",
           "VOLATILE_COLUMNS", "lock", "row_problem"]

VOLATILE_COLUMNS = ("wall_s", "finished_at", "wall_time_s", "compile_s", "started", "folder")
"""Columns that depend on when and where a run ran (wall times, dates, temporary paths)."""


class SweepLockedError(ArmservoError):
    """Another sweep is writing this folder."""


@contextlib.contextmanager
def lock(folder: Path):
    """Hold ``folder/.lock`` for the sweep (one writer per folder).

    Raises
    ------
    SweepLockedError
        Another process holds it.
    """
    import fcntl

    from armservo.errors import OutputError

    try:
        folder.mkdir(parents=True, exist_ok=True)
        fh = open(folder / ".lock", "a+")
    except OSError as err:
        raise OutputError(f"cannot create the sweep folder {folder}: {err.strerror or err} "
                          "(nothing was written)") from err
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            raise SweepLockedError(f"another armservo sweep is writing {folder} (pid "
                                   f"{fh.read().strip() or '?'})") from None
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        yield
    finally:
        fh.close()


class RowStore:
    """The rows of a sweep folder, one JSON line each (``rows.jsonl``).

    Parameters
    ----------
    folder : path
    """

    def __init__(self, folder: str | Path) -> None:
        self.path = Path(folder) / "rows.jsonl"
        self.quarantine = Path(folder) / "rows.quarantine.jsonl"
        self.rows: dict[str, dict] = {}
        self.problems: list[str] = []
        self._fh = None

    def load(self, repair: bool = True) -> dict[str, dict]:
        """The stored rows by run id (the last of a duplicate wins).

        Parameters
        ----------
        repair : bool
            Move the lines that are not rows (:func:`row_problem`, a torn last line) to
            :attr:`quarantine`, then rewrite ``rows.jsonl`` without them; False: only
            skip them (a dry run, which holds no lock).

        Returns
        -------
        dict
            Run id -> row. :attr:`problems` describes each line set aside.
        """
        self.rows, self.problems = {}, []
        if not self.path.exists():
            return self.rows
        data = self.path.read_bytes()
        good, bad = [], []
        lines = data.split(b"\n")
        for i, line in enumerate(lines, 1):
            if not line.strip():
                continue
            row, why = _parse_row(line)
            if why is not None and i == len(lines):  # no newline after it
                why = f"a torn last line (killed mid-write?): {why}"
            if why is None:
                self.rows[row["run_id"]] = row
                good.append(line)
            else:
                bad.append(line)
                self.problems.append(f"line {i}: {why}")
        if repair and (bad or not data.endswith(b"\n")):
            self._set_aside(good, bad)
        return self.rows

    def _set_aside(self, good: list[bytes], bad: list[bytes]) -> None:
        """Append ``bad`` to the quarantine file, then replace rows.jsonl by ``good``
        (each synced first: a kill in between duplicates a quarantined line at most)."""
        if bad:
            with open(self.quarantine, "ab") as fh:
                fh.write(b"".join(x + b"\n" for x in bad))
                fh.flush()
                os.fsync(fh.fileno())
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "wb") as fh:
            fh.write(b"".join(x + b"\n" for x in good))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)

    def append(self, row: dict) -> None:
        """Write ``row`` and sync it to disk."""
        if self._fh is None:
            self._fh = open(self.path, "a", encoding="utf-8")
        self._fh.write(json.dumps(row, separators=(",", ":")) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.rows[row["run_id"]] = row

    def close(self) -> None:
        """Close the file."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def row_problem(line: bytes | str) -> str | None:
    """Why a line of ``rows.jsonl`` is not a row (None when it is one): not JSON, not an
    object, no string ``run_id``, ``status`` or ``outcome``, or a ``metrics`` that is not
    a table."""
    return _parse_row(line)[1]


def _parse_row(line: bytes | str) -> tuple[dict | None, str | None]:
    """``(row, None)``, or ``(None, why)`` for a line that is not a row."""
    try:
        row = json.loads(line)
    except ValueError:  # UnicodeDecodeError too
        return None, "not JSON"
    if not isinstance(row, dict):
        return None, f"a JSON {type(row).__name__}, not an object"

    def what(key: str) -> str:
        return "missing" if key not in row else reprlib.repr(row[key])

    for key in ("run_id", "status", "outcome"):
        if not isinstance(row.get(key), str):
            return None, f"{key} is {what(key)}, not a string"
    if not isinstance(row.get("metrics"), dict):
        return None, f"metrics is {what('metrics')}, not a table"
    return row, None


def make_row(run, result: dict, spec) -> dict:
    """The stored row of a finished run: the run's identity and its result."""
    from armservo.sweep.runs import canon as _canon

    status = str(result.get("status"))
    return {"run_id": run.run_id, "index": run.index, "scenario": run.scenario,
            "robot": run.robot_label, "controller": run.options["controller"],
            "seed": run.options["seed"], "status": status,
            "outcome": status.split(":")[0].strip(), "error": result.get("error"),
            "metrics": result.get("metrics") or {}, "version": result.get("version"),
            "command": run.command, "options": _canon(run.options),
            "run_dir": f"runs/{run.run_id}" if spec.keep_runs else None,
            "wall_s": result.get("wall_s"), "finished_at": result.get("finished_at"),
            "traceback": result.get("traceback")}


def param_columns(spec) -> list[str]:
    """The varied parameters that get their own column."""
    return [p for p in spec.varied if p not in ("scenario", "robot", "controller", "seed")]


def param_value(run, p: str):
    """The value of parameter ``p`` (``gains.NAME`` too) in ``run``."""
    if p.startswith("gains."):
        return run.options["gains"].get(p[6:])
    return run.options[p]


def table_rows(spec, stored: dict) -> list[dict]:
    """The table's rows: the stored rows of ``spec``'s runs, in run order, flat."""
    params = param_columns(spec)
    out = []
    for run in spec.runs():
        row = stored.get(run.run_id)
        if row is None:
            continue
        metrics = row.get("metrics") or {}
        flat = {"run_id": run.run_id, "index": run.index, "scenario": run.scenario,
                "robot": run.robot_label, "controller": run.options["controller"]}
        flat.update({p: param_value(run, p) for p in params})
        flat.update(seed=run.options["seed"], status=row["status"], outcome=row["outcome"],
                    success=spec.success({"status": row["status"], **metrics}),
                    error=row.get("error"))
        flat.update({k: metrics.get(k) for k in spec.record})
        flat.update(version=row.get("version"), command=run.command,
                    options=row.get("options"))
        if spec.keep_runs:
            flat["run_dir"] = row.get("run_dir")
        flat.update(wall_s=row.get("wall_s"), finished_at=row.get("finished_at"))
        out.append(flat)
    return out


def _column(values: list):
    import pyarrow as pa

    vals = [json.dumps(v) if isinstance(v, list | dict) else v for v in values]
    try:
        return pa.array(vals)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, OverflowError):
        return pa.array([None if v is None else v if isinstance(v, str) else json.dumps(v)
                         for v in vals], pa.string())


def to_table(rows: list[dict], columns: list[str] | None = None):
    """The rows as a :class:`pyarrow.Table` (lists and dicts as JSON text)."""
    import pyarrow as pa

    cols = columns if columns is not None else list(rows[0]) if rows else []
    return pa.table({c: _column([r.get(c) for r in rows]) for c in cols})


def _replace(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def write_tables(spec, stored: dict, out: Path) -> list[dict]:
    """Write ``results.parquet`` and ``results.csv``; return the table's rows."""
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    rows = table_rows(spec, stored)
    if not rows:
        return rows
    table = to_table(rows)
    _replace(out / "results.parquet", lambda p: pq.write_table(table, p))
    _replace(out / "results.csv", lambda p: pcsv.write_csv(table, p))
    return rows
