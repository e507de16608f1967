"""The classical visual servo laws as scenario laws, on the same rigs as Hu's.

- ``"ibvs"``: image-based visual servoing on the points (Chaumette and Hutchinson 2006),
  :mod:`armservo.control.ibvs`;
- ``"pbvs"``: position-based visual servoing on the pose from the known patch,
  :mod:`armservo.control.pbvs`;
- ``"2.5d"``: 2 1/2-D visual servoing (Malis, Chaumette and Boudet 1999),
  :mod:`armservo.control.vs_2_5d`.

``"hu"`` is the scenario's own law. The baselines run on the rigs whose camera rides on
the controlled frame and sees feature points only (``Scenario.baselines``).
"""

from __future__ import annotations

from armservo.errors import ConfigError
from armservo.scenarios.model import Law, Scenario

__all__ = ["CONTROLLERS", "check_controller", "law_for"]

CONTROLLERS = ("hu", "ibvs", "pbvs", "2.5d")
"""The controller names ``--controller`` and ``armservo compare`` accept."""


def check_controller(scenario: Scenario, name: str) -> None:
    """Refuse a controller this scenario cannot run.

    Raises
    ------
    ConfigError
        An unknown name, or a baseline on a rig without a camera in hand on points.
    """
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")
    if name != "hu" and not scenario.baselines:
        ok = ", ".join(sorted(s for s, sc in _registry().items() if sc.baselines))
        raise ConfigError(f"{scenario.name}: the baseline {name!r} needs a camera in hand "
                          f"on feature points; scenarios with baselines: {ok}")


def _registry() -> dict:
    from armservo.scenarios import REGISTRY

    return REGISTRY


def law_for(scenario: Scenario, name: str) -> Law:
    """The law of controller ``name`` on ``scenario`` (its own for ``"hu"``).

    Raises
    ------
    ConfigError
        See :func:`check_controller`.
    """
    check_controller(scenario, name)
    if name == "hu":
        return scenario.law
    raise ConfigError(f"the baseline {name!r} is not built yet")
