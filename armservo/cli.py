"""Command line: ``armservo scenarios | robots | run SCENARIO | compare SCENARIO |
sweep SPEC [...]``."""

from __future__ import annotations

import argparse
import json
import sys

from armservo.errors import ArmservoError

__all__ = ["main", "build_parser", "parse_gains"]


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

    from armservo.interrupts import exit_status
    from armservo.runner import run_scenario
    from armservo.sim.sensor import SensorOptions

    summary = run_scenario(args.scenario, robot=args.robot, duration=args.duration,
                           out=args.out, headless=args.headless, progress=not args.quiet,
                           replay=not args.no_replay, dt=args.dt, solver=args.solver,
                           quaternion_sign=args.quaternion_sign,
                           motion_scale=args.motion_scale, verbose=True,
                           overwrite=args.overwrite, speed=args.speed, wait=True,
                           resolver=args.resolver, secondary=args.secondary,
                           collision=not args.no_collision, scene=args.scene,
                           sensor=SensorOptions(args.features, args.fps, args.latency,
                                                args.pixel_noise, args.image_noise,
                                                args.seed),
                           desired_video=args.desired_video, controller=args.controller,
                           start_scale=args.start_scale,
                           calibration_error=args.calibration_error,
                           gains=parse_gains(args.gain))
    if args.json:
        print(json.dumps(summary))
    status = summary["status"]
    if status == "interrupted":
        print(f"armservo: interrupted ({summary.get('signal')}); results: "
              f"{summary.get('folder')}", file=sys.stderr)
        return exit_status(getattr(signal, summary.get("signal", "SIGINT")))
    return 3 if status.startswith(("stopped", "infeasible")) else 0


def parse_gains(items: list[str] | None) -> dict:
    """``NAME=VALUE`` items (VALUE a number or comma-separated numbers) as a dict.

    Raises
    ------
    ConfigError
        An item that is not ``NAME=numbers``.
    """
    from armservo.errors import ConfigError

    out: dict = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        try:
            nums = [float(x) for x in value.split(",")]
        except ValueError:
            nums = []
        if not sep or not name or not nums:
            raise ConfigError(f"--gain takes NAME=VALUE (VALUE a number or numbers separated "
                              f"by commas), got {item!r}")
        out[name] = nums[0] if len(nums) == 1 else nums
    return out


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, like the typed ones."""

    def error(self, message: str):  # noqa: D401
        self.exit(2, f"armservo: error: {self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``armservo`` command."""
    p = _Parser(prog="armservo", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("scenarios", help="list the scenarios").set_defaults(func=_cmd_scenarios)
    sub.add_parser("robots", help="list the shipped robot configs").set_defaults(
        func=_cmd_robots)
    r = sub.add_parser("run", help="run a scenario and write its folder")
    r.add_argument("scenario")
    r.add_argument("--robot", default=None, help="shipped robot name or a robot TOML file")
    r.add_argument("--duration", type=float, default=None, help="seconds")
    r.add_argument("--headless", action="store_true", help="open nothing, wait for no viewer")
    r.add_argument("--out", default=None,
                   help="output folder, new or empty (default runs/SCENARIO/YYYYMMDD-HHMMSS,"
                        " with runs/SCENARIO/latest pointing at it)")
    r.add_argument("--overwrite", action="store_true",
                   help="empty a non-empty --out first instead of refusing it")
    r.add_argument("--speed", type=float, default=1.0,
                   help="live view: multiple of real time (0: as fast as it runs)")
    r.add_argument("--dt", type=float, default=1e-3, help="control period, s")
    r.add_argument("--solver", default="daqp", help="QP solver of the resolver")
    r.add_argument("--resolver", choices=("pinocchio", "mink"), default=None,
                   help="resolver backend (default: the robot config's, pinocchio)")
    r.add_argument("--secondary", choices=("posture", "margin", "none"), default=None,
                   help="null-space objective on arms with more than 6 joints (default: "
                        "the robot config's, posture)")
    r.add_argument("--scene", default=None,
                   help="a TOML scene file of obstacles (boxes, cylinders, spheres, planes)")
    r.add_argument("--features", choices=("exact", "detect", "klt"), default="exact",
                   help="exact projections, or X-corners detected (or KLT-tracked) in "
                        "rendered camera frames")
    r.add_argument("--fps", type=float, default=None,
                   help="camera frame rate (default: a measurement every tick)")
    r.add_argument("--latency", type=float, default=0.0,
                   help="s from a frame's exposure to the controller")
    r.add_argument("--pixel-noise", type=float, default=0.0,
                   help="Gaussian noise on the measured features, px")
    r.add_argument("--image-noise", type=float, default=0.0,
                   help="Gaussian noise on the rendered frames, grey levels")
    r.add_argument("--seed", type=int, default=0, help="seed of the noise")
    r.add_argument("--desired-video", default=None,
                   help="a video of the target whose frames are the desired images")
    r.add_argument("--no-collision", action="store_true",
                   help="do not avoid the obstacles (their distances are still reported)")
    r.add_argument("--controller", default="hu",
                   help="hu (the scenario's law, default) or a baseline on the same rig: "
                        "ibvs, pbvs, 2.5d")
    r.add_argument("--start-scale", type=float, default=1.0,
                   help="scale of the start offset only (arm scenarios; 0: start on the "
                        "desired path)")
    r.add_argument("--calibration-error", type=float, default=None,
                   help="Chapter 6: k of A_hat = A + k (A_hat0 - A) (default 1)")
    r.add_argument("--gain", action="append", default=None, metavar="NAME=VALUE",
                   help="a gain of the law, e.g. K_v=6 or K_w=2,2,3 (repeatable)")
    r.add_argument("--quaternion-sign", type=int, choices=(1, -1), default=1,
                   help="Chapter 6 sign choice of the quaternion estimate")
    r.add_argument("--motion-scale", type=float, default=1.0,
                   help="scale of the taught motion and the start offset (arm scenarios)")
    r.add_argument("--no-replay", action="store_true", help="skip the replay HTML")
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
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``armservo`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ArmservoError as err:
        print(f"armservo: error: {type(err).__name__}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # before or after a run's own handling
        print("armservo: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
