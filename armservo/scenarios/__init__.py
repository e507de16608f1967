"""Scenario registry: the dissertation's presets and the arm scenarios."""

from armservo.scenarios import arm, ch4, ch5, ch6, ch7, dissertation, eye_to_hand  # noqa: F401
from armservo.scenarios.base import REGISTRY, BuiltScenario, Scenario, ScenarioOptions

__all__ = ["REGISTRY", "Scenario", "ScenarioOptions", "BuiltScenario"]
