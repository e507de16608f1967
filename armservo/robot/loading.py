"""Loading a robot's Pinocchio model: the full model and geometry of a config's source
(parsed once per process), reduced by the config's locked joints."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio

from armservo.errors import ConfigError, UnknownFrameError
from armservo.robot.config_paths import example_robot_data_share
from armservo.robot.messages import capture_stderr, first_error_line, one_line
from armservo.robot.specs import RobotConfig

__all__ = ["reduced_models"]

_LOADED: dict[tuple, tuple] = {}  # per process: a parsed model, copied for every robot


def _load_models(cfg: RobotConfig) -> tuple:
    """Copies of the full model, visual and collision geometry of ``cfg``'s source: parsed
    once per process (a URDF with its meshes takes 0.4-1 s; a copy 50 us). A URDF file
    is parsed again when it changes."""
    if cfg.source == "example-robot-data":
        key: tuple = ("erd", cfg.erd_name)
    else:
        urdf = Path(cfg.urdf)  # type: ignore[arg-type]
        stamp = urdf.stat().st_mtime_ns if urdf.is_file() else None
        key = ("urdf", str(urdf.resolve()), stamp, tuple(map(str, cfg.package_dirs)))
    if key not in _LOADED:
        rw = _load_wrapper(cfg)
        _LOADED[key] = (rw.model, rw.visual_model, rw.collision_model)
    return tuple(m.copy() for m in _LOADED[key])


def _load_wrapper(cfg: RobotConfig) -> pinocchio.RobotWrapper:
    """Load the full (unreduced) model, visual and collision geometry."""
    if cfg.source == "example-robot-data":
        import example_robot_data

        known = sorted(getattr(example_robot_data, "ROBOTS", {}))
        if known and cfg.erd_name not in known:
            raise ConfigError(
                f"{cfg.path or cfg.name}: model.name {cfg.erd_name!r} is not an"
                f" example-robot-data robot (known: {known})"
            )
        return example_robot_data.load(cfg.erd_name)
    urdf = Path(cfg.urdf)  # type: ignore[arg-type]
    if not urdf.is_file():
        raise ConfigError(f"{cfg.path or cfg.name}: model.urdf: file not found: {urdf}")
    dirs = [str(p) for p in cfg.package_dirs] or [str(example_robot_data_share())]
    rw, failure = None, None
    with capture_stderr() as printed:  # urdfdom prints its parse errors on fd 2
        try:
            rw = pinocchio.RobotWrapper.BuildFromURDF(str(urdf), package_dirs=dirs)
        except (ValueError, RuntimeError) as exc:
            failure = exc
    if rw is not None:
        if printed and printed[0]:
            sys.stderr.write(printed[0])  # the parser's warnings, as before
        return rw
    detail = first_error_line(printed[0] if printed else "")
    raise ConfigError(one_line(f"{cfg.path or cfg.name}: cannot load URDF {urdf}: {failure}"
                               + (f" ({detail})" if detail else ""))) from None


def _reference_configuration(model: pinocchio.Model) -> np.ndarray:
    if "default" in model.referenceConfigurations:
        return np.array(model.referenceConfigurations["default"], dtype=float)
    return pinocchio.neutral(model)



def reduced_models(cfg: RobotConfig) -> tuple:
    """The model, visual and collision geometry of ``cfg``, its locked joints removed
    (fixed at the model's reference configuration).

    Parameters
    ----------
    cfg : RobotConfig

    Returns
    -------
    model : pinocchio.Model
    visual, collision : pinocchio.GeometryModel

    Raises
    ------
    ConfigError
        If the model cannot be loaded.
    UnknownFrameError
        If a locked joint does not exist (the message lists the joints).
    """
    model, visual, collision = _load_models(cfg)
    if cfg.locked_joints:
        ids = []
        for jname in cfg.locked_joints:
            if not model.existJointName(jname):
                raise UnknownFrameError(
                    f"{cfg.path or cfg.name}: model.locked_joints: no joint {jname!r};"
                    f" joints: {list(model.names)[1:]}"
                )
            ids.append(model.getJointId(jname))
        q_ref = _reference_configuration(model)
        model, (visual, collision) = pinocchio.buildReducedModel(
            model, [visual, collision], ids, q_ref
        )
    return model, visual, collision
