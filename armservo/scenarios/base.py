"""What a scenario is: a plant, a camera, a target, a controller and its checks."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["ScenarioOptions", "BuiltScenario", "Scenario", "REGISTRY", "register"]


@dataclass
class ScenarioOptions:
    """User choices for a run.

    Attributes
    ----------
    robot : str or None
        Shipped robot name or a TOML path (arm scenarios).
    duration : float or None
        Seconds; the scenario's default when None.
    dt : float
        Control period, s.
    solver : str
        QP solver name for arm scenarios.
    quaternion_sign : int
        Sign choice of Chapter 6's quaternion estimate (+1 or -1).
    """

    robot: str | None = None
    duration: float | None = None
    dt: float = 1e-3
    solver: str = "daqp"
    quaternion_sign: int = 1


@dataclass
class BuiltScenario:
    """Everything the runner needs for one run.

    Attributes
    ----------
    plant, camera, controller
        The loop's parts (see :func:`armservo.sim.loop.run_closed_loop`).
    points_world : numpy.ndarray, shape (N, 3)
        Feature points in the world.
    duration : float
    truth : callable or None
        Ground-truth signals for checks (never fed to the controller).
    truth_shapes : dict
    initial_pixels : dict
        Lists of [u, v] in the dissertation's printed order, for the summary.
    converge_px : float
        Final pixel error under which the run counts as converged.
    robot_name : str
        ``"free-flying"`` or the robot's name.
    extra_summary : dict
        Keys added to ``summary.json``.
    directions_world : numpy.ndarray, shape (M, 3), optional
        Vanishing-point directions (points at infinity) seen by the camera.
    pixel_groups : dict, optional
        Names of row ranges ``(start, stop)`` of the pixels, plotted apart.
    scene : dict
        Viewer data: ``target_pose`` (SE3), ``desired_camera_poses`` (K,7) and their
        ``desired_times``, and optionally ``robot`` (the armservo Robot).
    """

    plant: object
    camera: object
    controller: object
    points_world: np.ndarray
    duration: float
    truth: Callable | None = None
    truth_shapes: dict = field(default_factory=dict)
    initial_pixels: dict = field(default_factory=dict)
    converge_px: float = 0.2
    robot_name: str = "free-flying"
    scene: dict = field(default_factory=dict)
    extra_summary: dict = field(default_factory=dict)
    directions_world: np.ndarray | None = None
    pixel_groups: dict | None = None


@dataclass(frozen=True)
class Scenario:
    """A named, documented scenario.

    Attributes
    ----------
    name : str
    description : str
    kind : str
        ``"free-flying"`` or ``"arm"``.
    default_duration : float
    build : callable
        ``build(options) -> BuiltScenario``.
    """

    name: str
    description: str
    kind: str
    default_duration: float
    build: Callable[[ScenarioOptions], BuiltScenario]


REGISTRY: dict[str, Scenario] = {}


def register(scenario: Scenario) -> Scenario:
    """Add a scenario to the registry."""
    REGISTRY[scenario.name] = scenario
    return scenario
