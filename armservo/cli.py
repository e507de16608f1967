"""Command line: ``armservo scenarios | robots | calibrate SOURCE | run SCENARIO |
compare SCENARIO | sweep SPEC | servo --camera SOURCE [...]``."""

from __future__ import annotations

import argparse
import functools
import json
import sys

from armservo.calibrate_command import add_calibrate_parser
from armservo.errors import ArmservoError, ConfigError
from armservo.options import RUN, RUN_OPTIONS
from armservo.run_parser import UsageParser, add_run_options, run_options
from armservo.servo_laws import FRAME_LAWS

__all__ = ["main", "build_parser"]


def _cmd_scenarios(_: argparse.Namespace) -> int:
    from armservo.scenarios import REGISTRY

    for name in sorted(REGISTRY):
        sc = REGISTRY[name]
        print(f"{name:24s} [{sc.kind}, {sc.default_duration:g} s] {sc.description}")
    return 0


def _cmd_robots(_: argparse.Namespace) -> int:
    from armservo.robot import load_robot_config, shipped_robot_configs

    for name, path in sorted(shipped_robot_configs().items()):
        cfg = load_robot_config(path)
        src = cfg.erd_name if cfg.source == "example-robot-data" else str(cfg.urdf)
        print(f"{name:10s} {cfg.source}:{src}  camera on {cfg.camera_mount.parent_frame}  "
              f"({path})")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    import signal

    from armservo.scenarios.catalog import check_run_args

    check_run_args(args)  # a typo or a bad value before any heavy import
    import contextlib

    from armservo.interrupts import exit_status
    from armservo.runner import run_scenario

    # with --json, stdout holds the summary alone: the words go to stderr
    words = contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext()
    with words:
        summary = run_scenario(args.scenario, out=args.out, headless=args.headless,
                               progress=not args.quiet, replay=not args.no_replay,
                               verbose=True, overwrite=args.overwrite, speed=args.speed,
                               wait=True, controller=args.controller,
                               plots=not args.no_plots, **run_options(args))
    if args.json:
        print(json.dumps(summary))
    status = summary["status"]
    if status == "interrupted":
        print(f"armservo: interrupted ({summary.get('signal')}); results: "
              f"{summary.get('folder')}", file=sys.stderr)
        return exit_status(getattr(signal, summary.get("signal", "SIGINT")))
    return 3 if status.startswith(("stopped", "infeasible")) else 0


def _cmd_servo(args: argparse.Namespace) -> int:
    import contextlib
    import signal

    from armservo.interrupts import exit_status
    from armservo.servo_run import run_servo

    q, normal = (_numbers(flag, v) for flag, v in (("--q", args.q), ("--normal", args.normal)))
    words = contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext()
    with words:
        summary = run_servo(camera=args.camera, desired_video=args.desired_video,
                            driver=args.driver, host=args.host, robot=args.robot, q=q,
                            normal=normal, law=args.law,
                            out=args.out, overwrite=args.overwrite, dt=args.dt,
                            duration=args.duration, target_half_side=args.target_half_side,
                            watchdog_periods=args.watchdog_periods,
                            dynamics_limits=not args.no_dynamics_limits,
                            resolver=args.resolver, secondary=args.secondary,
                            video=not args.no_video, plots=not args.no_plots,
                            realtime=not args.no_realtime)
    if args.json:
        print(json.dumps(summary))
    status = summary["status"]
    if status == "interrupted":
        return exit_status(getattr(signal, summary.get("signal", "SIGINT")))
    return 0 if status == "finished" else 3


def _numbers(flag: str, text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise ConfigError(f"{flag} takes comma-separated numbers, got {text!r}") from None


def _add_servo_parser(sub) -> None:
    from armservo.servo_run import DRIVERS, TARGET_HALF_SIDE

    s = sub.add_parser("servo", help="run the servo on a robot (or a dry run) with a camera",
                       description="Run Hu's camera-in-hand servo (Section 3.3) on a driver, "
                       "fed by a camera source, and write its run folder. --driver none is a"
                       " dry run: the arm model rests at --q and the commands it would have "
                       "been sent are recorded, their limits checked.")
    s.add_argument("--driver", choices=DRIVERS, default="none",
                   help="none (a dry run) or franky (a Franka; pip install armservo[franka])")
    s.add_argument("--host", default=None, help="the robot's address (franky)")
    s.add_argument("--robot", default=None,
                   help="a shipped robot or a robot TOML (default ur5; franky: the FR3 of "
                        "the URDF the robot serves)")
    s.add_argument("--camera", required=True, metavar="SOURCE",
                   help="file:clip.mp4 (at its own rate), opencv:0, opencv:/dev/video2, "
                        "rtsp://...")
    s.add_argument("--desired-video", required=True, metavar="FILE",
                   help="a video of the target whose frames are the desired images")
    s.add_argument("--q", default=None, metavar="Q1,Q2,...",
                   help="the dry run's configuration (default the config's home)")
    s.add_argument("--normal", default=None, metavar="NX,NY,NZ",
                   help="the target plane's normal n* in the desired camera frame: needed "
                        "when the desired video does not move (one view)")
    s.add_argument("--law", default="hu", choices=FRAME_LAWS,
                   help="Hu's Section 3.3 law, or a baseline (pbvs: the printed square "
                        "as its known patch)")
    s.add_argument("--out", default=None, metavar="DIR",
                   help="output folder, new or empty (default runs/servo/YYYYMMDD-HHMMSS)")
    s.add_argument("--overwrite", action="store_true",
                   help="replace an earlier run in --out (nothing else)")
    s.add_argument("--dt", type=float, default=1e-3, help="control period, s")
    s.add_argument("--duration", type=float, default=None,
                   help="robot time, s, after which the servo stops (default: until the "
                        "camera ends or stalls)")
    s.add_argument("--target-half-side", type=float, default=TARGET_HALF_SIDE, metavar="M",
                   help="half side of the printed target's square of feature points, m")
    s.add_argument("--watchdog-periods", type=int, default=5, metavar="N",
                   help="frame periods without a new frame before a controlled stop")
    s.add_argument("--no-dynamics-limits", action="store_true",
                   help="do not bound the commands' joint acceleration and jerk")
    for o in RUN_OPTIONS:  # the resolver as armservo run's
        if o.name in ("resolver", "secondary"):
            s.add_argument(o.flag, default=None, choices=o.choices, help=o.help)
    s.add_argument("--no-realtime", action="store_true",
                   help="franky: do not require a real-time kernel (a simulator)")
    s.add_argument("--no-video", action="store_true", help="skip camera.mp4")
    s.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    s.add_argument("--json", action="store_true", help="print the summary as JSON")
    s.set_defaults(func=_cmd_servo)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``armservo`` command."""
    p = UsageParser(prog="armservo", description=__doc__, allow_abbrev=False)
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser = functools.partial(sub.add_parser, allow_abbrev=False)  # no prefixes
    sub.add_parser("scenarios", help="list the scenarios").set_defaults(func=_cmd_scenarios)
    sub.add_parser("robots", help="list the shipped robot configs").set_defaults(
        func=_cmd_robots)
    add_calibrate_parser(sub)
    r = sub.add_parser("run", help="run a scenario and write its folder")
    r.add_argument("scenario")
    r.add_argument("--headless", action="store_true", help="open nothing, wait for no viewer")
    r.add_argument("--out", default=None, metavar="DIR",
                   help="output folder, new or empty (default runs/SCENARIO/YYYYMMDD-HHMMSS,"
                        " with runs/SCENARIO/latest pointing at it)")
    r.add_argument("--overwrite", action="store_true",
                   help="empty a non-empty --out first instead of refusing it")
    add_run_options(r, RUN)  # with --speed and --controller
    r.add_argument("--no-replay", action="store_true", help="skip the replay HTML")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--json", action="store_true", help="print the summary as JSON")
    r.set_defaults(func=_cmd_run)
    from armservo import compare, sweep  # light modules: their work imports lazily

    c = sub.add_parser("compare", help="run one rig with several controllers and compare them")
    compare.add_arguments(c)
    c.set_defaults(func=compare.command)
    w = sub.add_parser("sweep", help="run a sweep spec (TOML) on local cores or a Dask cluster")
    sweep.add_arguments(w)
    w.set_defaults(func=sweep.command)
    _add_servo_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``armservo`` console script."""
    from armservo.errors import RunInterrupted
    from armservo.interrupts import Interrupts, exit_status

    early = Interrupts()  # first: SIGINT and SIGTERM raise RunInterrupted until a run
    early.__enter__()     # installs its own handling (nothing written yet)
    try:
        args = build_parser().parse_args(argv)
        if args.command not in ("run", "servo"):  # compare and sweep: their own handling
            early.__exit__()
        return args.func(args)
    except RunInterrupted as err:  # before any folder existed: nothing written
        import signal

        print(f"armservo: interrupted ({signal.Signals(err.signum).name}) before the run "
              "folder was created; nothing written", file=sys.stderr)
        return exit_status(err.signum)
    except ArmservoError as err:
        print(f"armservo: error: {type(err).__name__}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # before or after a run's own handling
        print("armservo: interrupted", file=sys.stderr)
        return 130
    finally:
        early.__exit__()


if __name__ == "__main__":
    sys.exit(main())
