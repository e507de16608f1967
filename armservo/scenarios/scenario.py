"""A named scenario: a rig factory and a law (:mod:`armservo.scenarios.model`), with the
builder's checks and build step (:mod:`armservo.scenarios.builder`) as its methods."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from armservo.scenarios import builder
from armservo.scenarios.model import BuiltScenario, Law, ScenarioOptions

__all__ = ["Scenario"]


@dataclass(frozen=True)
class Scenario:
    """A named scenario: a rig factory and a law.

    Attributes
    ----------
    name, description : str
    kind : str
        ``"free-flying"`` or ``"arm"``.
    default_duration : float
    rig : callable
        ``options -> (Rig, info dict)``.
    law : Law
    """

    name: str
    description: str
    kind: str
    default_duration: float
    rig: Callable[[ScenarioOptions], tuple]
    law: Law
    baselines: bool = False  # the classical laws run on this rig (camera in hand, points)

    def validate(self, options: ScenarioOptions) -> tuple[float, float]:
        """The duration and dt these options give, or a :class:`ConfigError` (see
        :func:`armservo.scenarios.builder.validate`)."""
        return builder.validate(options, self)

    def build(self, options: ScenarioOptions, progress: bool = False) -> BuiltScenario:
        """Teach and build (see :func:`armservo.scenarios.builder.build`)."""
        return builder.build(self, options, progress)
