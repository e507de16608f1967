"""armservo: Lyapunov-based visual servo tracking control of robot arms.

Implements the controllers of G. Hu, *Visual servo tracking control via a
Lyapunov-based approach* (2007), resolved on real robot models with a QP.

The public Python API is the names of ``__all__`` (the README's "Python API"):

- :func:`run` a scenario, giving a :class:`Run` (``summary``, ``signals``, ``folder``);
- :func:`compare_controllers` on one scenario, :func:`run_sweep` a sweep spec;
- :func:`load_robot`, :func:`load_robot_config`, :func:`build_controller`;
- :class:`Servo` (pixels in, a joint velocity :class:`Command` out, in a user's own
  loop on a driver of :mod:`armservo.drivers`; :class:`FixedCamera` sets up Section
  3.4's camera to hand, :class:`DaisyChain` Chapter 4's moving camera),
  :class:`SyntheticCamera` (a stand-in for the user's camera);
- :func:`scenario_names`, :func:`load_signals` (a run folder's signals),
  :class:`ArmservoError` (the base of every typed error).

Each is imported on first use: ``import armservo`` imports nothing heavy. Everything
else is internal.
"""

import os as _os

__version__ = "0.1.0"

# MuJoCo picks its OpenGL backend when first imported: EGL renders offscreen without a
# display (the 3-D camera); MUJOCO_GL set by the user wins
_os.environ.setdefault("MUJOCO_GL", "egl")
# FFmpeg's own log lines (a stream that refuses a connection): armservo's errors say it
_os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

_API = {  # public name -> the module that holds it (and its name there)
    "run": ("armservo.api", "run"),
    "Run": ("armservo.api", "Run"),
    "compare_controllers": ("armservo.api", "compare_controllers"),
    "build_controller": ("armservo.api", "build_controller"),
    "scenario_names": ("armservo.api", "scenario_names"),
    "run_sweep": ("armservo.sweep", "run_sweep"),
    "load_robot": ("armservo.robot", "load_robot"),
    "load_robot_config": ("armservo.robot", "load_robot_config"),
    "load_signals": ("armservo.sim.record", "load_signals"),
    "Servo": ("armservo.servo", "Servo"),
    "Command": ("armservo.servo_command", "Command"),
    "FixedCamera": ("armservo.servo_setups", "FixedCamera"),
    "DaisyChain": ("armservo.servo_setups", "DaisyChain"),
    "SyntheticCamera": ("armservo.sim.synthetic_camera", "SyntheticCamera"),
    "ArmservoError": ("armservo.errors", "ArmservoError"),
}

__all__ = [*_API, "__version__"]


def __getattr__(name: str):
    """The public names, imported on first use."""
    if name not in _API:
        raise AttributeError(f"module 'armservo' has no attribute {name!r}")
    import importlib

    module, attr = _API[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # next time, no call
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
