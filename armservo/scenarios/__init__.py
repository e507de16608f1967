"""The scenarios: each one a rig and a law (:mod:`armservo.scenarios.model`).

Free-flying presets reproduce the dissertation's simulations from the printed numbers
(:mod:`~armservo.scenarios.presets`); arm scenarios put the same laws on a robot, in
task space (:mod:`~armservo.scenarios.arms`).

Light to import: the names, kinds and durations are in :data:`CATALOG`
(:mod:`~armservo.scenarios.catalog`), and ``REGISTRY`` with the rest of
:mod:`~armservo.scenarios.registry` is imported on first use.
"""

from __future__ import annotations

from pathlib import Path

from armservo.scenarios.catalog import CATALOG, check_run, check_scenario

__all__ = ["REGISTRY", "CATALOG", "check_scenario", "check_run", "Scenario",
           "ScenarioOptions", "BuiltScenario", "wrong_intrinsics", "with_law", "CH6_GAINS",
           "ARM_CH6_GAINS"]


def __getattr__(name: str):
    """``REGISTRY`` and the registry's other names, imported on first use."""
    if name.startswith("__") or Path(__file__).with_name(f"{name}.py").exists():
        raise AttributeError(name)  # a submodule: the import system loads it
    from armservo.scenarios import registry

    try:
        value = getattr(registry, name)
    except AttributeError:
        raise AttributeError(f"module 'armservo.scenarios' has no attribute {name!r}") from None
    globals()[name] = value  # next time, no call
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
