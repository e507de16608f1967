"""Robot layer: TOML robot configs, Pinocchio models and the QP velocity resolver."""

from armservo.robot.config import (
    DEFAULT_VELOCITY_LIMIT,
    FRAME_TYPES,
    CameraMount,
    CameraSpec,
    RobotConfig,
    example_robot_data_share,
    frame_type,
    load_robot_config,
    robot_config_dirs,
    shipped_robot_configs,
)
from armservo.robot.integrator import integrate
from armservo.robot.model import CAMERA_FRAME_NAME, Robot, find_frame, load_robot
from armservo.robot.resolver import (
    ResolverResult,
    VelocityResolver,
    available_solvers,
)

__all__ = [
    "CAMERA_FRAME_NAME",
    "DEFAULT_VELOCITY_LIMIT",
    "FRAME_TYPES",
    "CameraMount",
    "CameraSpec",
    "ResolverResult",
    "Robot",
    "RobotConfig",
    "VelocityResolver",
    "available_solvers",
    "example_robot_data_share",
    "find_frame",
    "frame_type",
    "integrate",
    "load_robot",
    "load_robot_config",
    "robot_config_dirs",
    "shipped_robot_configs",
]
