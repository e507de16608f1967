"""Randomized closed-loop runs, and the interruption and disk-full trials of a run folder.

``closed_loop_runs``: arm scenarios with random motion scales, control periods,
durations and solvers, run in process through :func:`armservo.runner.run_built`, then
checked from the folder they wrote. ``fault_trials``: the ``armservo run`` command
interrupted (SIGINT, SIGTERM) at random times, and run on tmpfs disks of random sizes
(root only), checked the same way.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from armservo.errors import ArmservoError
from armservo.sim.record import load_signals

__all__ = ["closed_loop_runs", "fault_trials", "check_folder"]

ARM_SCENARIOS = ("arm-tracking", "arm-regulation", "arm-eye-to-hand", "arm-daisy-chain",
                 "arm-catadioptric", "arm-calibration-error", "arm-uncalibrated")


def check_folder(out: Path) -> dict:
    """What a run folder says and holds: ``{"status", "lost_data", "nan_outputs",
    "violations", "problem"}`` (lost data: no summary, or a summary whose tick count the
    signals do not hold)."""
    res = {"status": None, "lost_data": 0, "nan_outputs": 0, "violations": 0, "problem": ""}
    try:
        s = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError) as err:
        res.update(lost_data=1, problem=f"no summary: {err}")
        return res
    res["status"] = s.get("status")
    log = load_signals(out)
    n = len(log.get("t", ()))
    if s.get("ticks") is not None and n != s["ticks"]:
        res.update(lost_data=1, problem=f"summary says {s['ticks']} ticks, signals hold {n}")
    logged = [k for k in ("p", "twist", "q", "qd", "e", "z_hat") if k in log]
    # z_hat is NaN on every tick of a law without a depth estimate (Chapter 7)
    bad = [k for k in logged if not np.isfinite(log[k]).all()
           and not (k == "z_hat" and np.isnan(log[k]).all())]
    if bad:
        res.update(nan_outputs=1, problem=f"a NaN or inf in the logged {', '.join(bad)}")
    if "joint_limit_violation" in log and (log["joint_limit_violation"] > 0).any():
        res.update(violations=1, problem="a joint outside its limits")
    return res


def closed_loop_runs(robot: str, n_runs: int, seed: int = 0, progress: bool = False) -> dict:
    """Random arm runs on one robot.

    Returns
    -------
    dict
        ``runs``, ``ticks``, ``violations`` (a joint outside its limits at any tick),
        ``untyped_errors`` (an exception that is not an ``ArmservoError``),
        ``nan_outputs``, ``lost_data``, ``statuses`` (count per status) and
        ``examples`` (the first few problems).
    """
    from armservo.runner import run_built
    from armservo.scenarios import REGISTRY, ScenarioOptions

    rng = np.random.default_rng(seed)
    out = {"runs": n_runs, "ticks": 0, "violations": 0, "untyped_errors": 0,
           "nan_outputs": 0, "lost_data": 0, "statuses": {}, "examples": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n_runs):
            name = str(rng.choice(ARM_SCENARIOS))
            opts = ScenarioOptions(robot=robot, duration=float(rng.uniform(0.5, 3.0)),
                                   dt=float(rng.choice([1e-3, 2e-3, 4e-3])),
                                   solver=str(rng.choice(["daqp", "osqp"])),
                                   motion_scale=float(rng.uniform(0.3, 1.3)))
            what = f"{name} {robot} {opts}"
            folder = Path(tmp) / f"run{i}"
            try:
                built = REGISTRY[name].build(opts)
                run_built(built, folder, replay=False, progress=progress)
            except ArmservoError:  # refused or stopped with a typed error: checked below
                pass
            except Exception as err:  # noqa: BLE001 - counted, not hidden
                out["untyped_errors"] += 1
                out["examples"].append(f"{what}: {type(err).__name__}: {err}")
                continue
            if not (folder / "summary.json").exists():
                continue  # refused before the run (infeasible): nothing to check
            res = check_folder(folder)
            status = str(res["status"]).split(":")[0]
            out["statuses"][status] = out["statuses"].get(status, 0) + 1
            for key in ("violations", "nan_outputs", "lost_data"):
                out[key] += res[key]
            if res["problem"]:
                out["examples"].append(f"{what}: {res['problem']}")
            out["ticks"] += len(load_signals(folder).get("t", ()))
    out["examples"] = out["examples"][:5]
    return out


def _mount(d: Path, size: str) -> bool:
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)],
                          capture_output=True).returncode == 0


def fault_trials(n_interrupts: int, n_disks: int, seed: int = 0) -> dict:
    """Interrupt ``armservo run`` and fill its disk; check each folder it leaves.

    Returns
    -------
    dict
        ``interrupt_trials``, ``disk_trials`` (0 when tmpfs cannot be mounted),
        ``untyped_errors`` (a traceback, or an exit status other than 0, 2, 3, 130,
        143), ``lost_data``, ``nan_outputs``, ``violations`` and ``examples``.
    """
    rng = np.random.default_rng(seed)
    cli = [sys.executable, "-m", "armservo.cli", "run"]
    out = {"interrupt_trials": 0, "disk_trials": 0, "untyped_errors": 0, "lost_data": 0,
           "nan_outputs": 0, "violations": 0, "examples": []}

    def judge(proc_rc: int, err: str, folder: Path, what: str) -> None:
        if proc_rc not in (0, 2, 3, 130, 143) or "Traceback" in err:
            out["untyped_errors"] += 1
            out["examples"].append(f"{what}: rc {proc_rc}: {err.strip()[-200:]}")
        res = check_folder(folder)
        for key in ("lost_data", "nan_outputs", "violations"):
            out[key] += res[key]
        if res["problem"]:
            out["examples"].append(f"{what}: {res['problem']}")

    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n_interrupts):
            folder = Path(tmp) / f"int{i}"
            sig = signal.SIGINT if rng.random() < 0.5 else signal.SIGTERM
            delay = float(rng.uniform(0.5, 4.0))  # into the run phase
            proc = subprocess.Popen([*cli, "arm-tracking", "--duration", "600", "--headless",
                                     "--quiet", "--no-replay", "--out", str(folder)],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            first = folder / "signals" / "chunk_000000.npy"
            t0 = time.monotonic()
            while not first.exists() and proc.poll() is None and time.monotonic() - t0 < 300:
                time.sleep(0.02)
            time.sleep(delay)
            proc.send_signal(sig)
            _, err = proc.communicate(timeout=300)
            out["interrupt_trials"] += 1
            judge(proc.returncode, err, folder, f"{sig.name} after {delay:.1f} s")
        if os.geteuid() == 0:
            for i in range(n_disks):
                d = Path(tmp) / f"disk{i}"
                d.mkdir()
                size = f"{int(rng.integers(32, 4096))}k"
                if not _mount(d, size):
                    break
                try:
                    folder = d / "run"
                    r = subprocess.run([*cli, "arm-tracking", "--headless", "--quiet",
                                        "--out", str(folder)], capture_output=True, text=True,
                                       timeout=600)
                    out["disk_trials"] += 1
                    if (folder / "summary.json").exists():
                        judge(r.returncode, r.stderr, folder, f"a {size} disk")
                    elif r.returncode != 2 or "OutputError" not in r.stderr:
                        out["lost_data"] += 1
                        out["examples"].append(f"a {size} disk: no summary, rc {r.returncode}")
                finally:
                    subprocess.run(["umount", str(d)], capture_output=True)
    out["examples"] = out["examples"][:5]
    return out
