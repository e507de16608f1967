"""The run options on the command line, shared by ``run`` and ``compare``: one flag per
keyword of :func:`armservo.runner.run_scenario`.

Light to import (argparse only): :mod:`armservo.cli` builds its parser from it.
"""

from __future__ import annotations

import argparse

__all__ = ["add_run_options", "run_options", "parse_gains"]


def add_run_options(p: argparse.ArgumentParser) -> None:
    """The options that say how a scenario runs (not where its folder goes).

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    """
    p.add_argument("--robot", default=None, help="shipped robot name or a robot TOML file")
    p.add_argument("--duration", type=float, default=None, help="seconds")
    p.add_argument("--dt", type=float, default=1e-3, help="control period, s")
    p.add_argument("--solver", default="daqp", help="QP solver of the resolver")
    p.add_argument("--resolver", choices=("pinocchio", "mink"), default=None,
                   help="resolver backend (default: the robot config's, pinocchio)")
    p.add_argument("--secondary", choices=("posture", "margin", "none"), default=None,
                   help="null-space objective on arms with more than 6 joints (default: "
                        "the robot config's, posture)")
    p.add_argument("--scene", default=None,
                   help="a TOML scene file of obstacles (boxes, cylinders, spheres, planes)")
    p.add_argument("--no-collision", action="store_true",
                   help="do not avoid the obstacles (their distances are still reported)")
    p.add_argument("--features", choices=("exact", "detect", "klt"), default="exact",
                   help="exact projections, or X-corners detected (or KLT-tracked) in "
                        "rendered camera frames")
    p.add_argument("--fps", type=float, default=None,
                   help="camera frame rate (default: a measurement every tick)")
    p.add_argument("--latency", type=float, default=0.0,
                   help="s from a frame's exposure to the controller")
    p.add_argument("--pixel-noise", type=float, default=0.0,
                   help="Gaussian noise on the measured features, px")
    p.add_argument("--image-noise", type=float, default=0.0,
                   help="Gaussian noise on the rendered frames, grey levels")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise")
    p.add_argument("--desired-video", default=None,
                   help="a video of the target whose frames are the desired images")
    p.add_argument("--quaternion-sign", type=int, choices=(1, -1), default=1,
                   help="Chapter 6 sign choice of the quaternion estimate")
    p.add_argument("--motion-scale", type=float, default=1.0,
                   help="scale of the taught motion and the start offset (arm scenarios)")
    p.add_argument("--start-scale", type=float, default=1.0,
                   help="scale of the start offset only (arm scenarios; 0: start on the "
                        "desired path)")
    p.add_argument("--calibration-error", type=float, default=None,
                   help="Chapter 6: k of A_hat = A + k (A_hat0 - A) (default 1)")
    p.add_argument("--gain", action="append", default=None, metavar="NAME=VALUE",
                   help="a gain of the law, e.g. K_v=6 or K_w=2,2,3 (repeatable)")


def run_options(args: argparse.Namespace) -> dict:
    """The keywords of :func:`~armservo.runner.run_scenario` that
    :func:`add_run_options` defines, from parsed arguments.

    Raises
    ------
    ConfigError
        A ``--gain`` that is not ``NAME=numbers``.
    """
    from armservo.sim.sensor import SensorOptions

    return dict(robot=args.robot, duration=args.duration, dt=args.dt, solver=args.solver,
                resolver=args.resolver, secondary=args.secondary, scene=args.scene,
                collision=not args.no_collision,
                sensor=SensorOptions(args.features, args.fps, args.latency, args.pixel_noise,
                                     args.image_noise, args.seed),
                desired_video=args.desired_video, quaternion_sign=args.quaternion_sign,
                motion_scale=args.motion_scale, start_scale=args.start_scale,
                calibration_error=args.calibration_error, gains=parse_gains(args.gain))


def parse_gains(items: list[str] | None) -> dict:
    """``NAME=VALUE`` items (VALUE a number or comma-separated numbers) as a dict.

    Raises
    ------
    ConfigError
        An item that is not ``NAME=numbers``, or a number that is not finite.
    """
    import math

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
        if not all(math.isfinite(x) for x in nums):
            raise ConfigError(f"--gain {item!r}: a gain must be finite")
        out[name] = nums[0] if len(nums) == 1 else nums
    return out
