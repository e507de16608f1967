"""The classical visual servo laws as scenario laws, on the same rigs as Hu's.

- ``"ibvs"``: image-based visual servoing on the points (Chaumette and Hutchinson 2006),
  :mod:`armservo.control.ibvs`;
- ``"pbvs"``: position-based visual servoing on the pose from the known patch,
  :mod:`armservo.control.pbvs`;
- ``"2.5d"``: 2 1/2-D visual servoing (Malis, Chaumette and Boudet 1999),
  :mod:`armservo.control.vs_2_5d`.

``"hu"`` is the scenario's own law. The baselines run on the rigs whose camera rides on
the controlled frame and sees feature points only (``Scenario.baselines``). They use the
same measurable signals as Hu's law: the pixels, ``A``, the reference and desired
images, and a fixed depth prior ``z_star_hat0`` equal to the initial estimate Hu's law
adapts from (IBVS, 2.5-D); PBVS knows the patch instead (its plane coordinates).

Gains (:data:`GAINS`): ``lambda = 1.5`` 1/s for every baseline on the arm scenarios
(2.5-D: ``lambda_v = lambda_w``), near the rate of Hu's rotation law there (``K_w = 2``);
each converges on ``arm-tracking`` and ``arm-regulation`` (UR5, Panda) well below 0.1 px.
On the Section 3.5 rigs: regulation ``lambda = 3`` (to 1e-3 px in 10 s); tracking needs
``lambda = 25`` for IBVS and ``lambda_v = 25`` for 2.5-D, because their fixed depth prior
(Hu's initial estimate) leaves a tracking error ~ 1/lambda (2.2 px at 1.5, 0.15 px at 25),
which Hu's adaptive law removes. Retune per run with ``--gain lam=...`` (IBVS, PBVS) or
``lam_v``, ``lam_w`` (2.5-D).
"""

from __future__ import annotations

from functools import partial

from armservo.control.ibvs import INTERACTION, IBVSController
from armservo.control.pbvs import TRANSLATION, PBVSController
from armservo.control.vs_2_5d import Servo25D
from armservo.errors import ConfigError
from armservo.geometry.planar_pose import target_frame
from armservo.scenarios.catalog import CATALOG, CONTROLLERS
from armservo.scenarios.laws import true_errors_in_hand
from armservo.scenarios.model import Law

__all__ = ["CONTROLLERS", "GAINS", "gains_for", "check_controller", "law_for", "depth_prior",
           "ibvs", "pbvs", "vs_2_5d"]

GAINS = {"*": {"ibvs": {"lam": 1.5, "interaction": "current"},
               "pbvs": {"lam": 1.5, "translation": "camera"},
               "2.5d": {"lam_v": 1.5, "lam_w": 1.5}},
         # Section 3.5 regulation: to 1e-3 px in 10 s
         "ch3-regulation": {"ibvs": {"lam": 3.0}, "2.5d": {"lam_v": 3.0, "lam_w": 3.0}},
         # Section 3.5 tracking: the fixed depth prior leaves a tracking error ~ 1/lambda
         "ch3-tracking": {"ibvs": {"lam": 25.0}, "2.5d": {"lam_v": 25.0, "lam_w": 3.0}},
         # a turn of pi: lambda pi = 2.8 rad/s at the start, within the wrist's 3.14 rad/s
         "rotation-180": {"pbvs": {"lam": 0.9}, "2.5d": {"lam_v": 0.9, "lam_w": 0.9}}}
"""The baselines' gains: ``"*"`` on every scenario, then the scenario's own (see the
module)."""


def gains_for(scenario: str, controller: str) -> dict:
    """The gains of a baseline on a scenario (:data:`GAINS`)."""
    return {**GAINS["*"][controller], **GAINS.get(scenario, {}).get(controller, {})}


def check_controller(scenario, name: str) -> None:
    """Refuse a controller this scenario cannot run.

    Raises
    ------
    ConfigError
        An unknown name, or a baseline on a rig without a camera in hand on points.
    """
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")
    if name != "hu" and not scenario.baselines:
        ok = ", ".join(sorted(s for s, e in CATALOG.items() if e.baselines))
        raise ConfigError(f"{scenario.name}: the baseline {name!r} needs a camera in hand "
                          f"on feature points; scenarios with baselines: {ok}")


def law_for(scenario, name: str) -> Law:
    """The law of controller ``name`` on ``scenario`` (its own for ``"hu"``).

    Raises
    ------
    ConfigError
        See :func:`check_controller`.
    """
    check_controller(scenario, name)
    if name == "hu":
        return scenario.law
    gains = gains_for(scenario.name, name)
    if name == "pbvs":
        return pbvs(**gains)
    return {"ibvs": ibvs, "2.5d": vs_2_5d}[name](**gains, z_star_hat0=depth_prior(scenario))


def depth_prior(scenario) -> float:
    """The initial ``z*_i`` estimate of the scenario's own law (the baselines' fixed one).

    Raises
    ------
    ConfigError
        A law without a ``z_star_hat0``.
    """
    import inspect

    tune = scenario.law.tune
    par = inspect.signature(tune).parameters if tune is not None else {}
    if "z_star_hat0" not in par:
        raise ConfigError(f"{scenario.name}: its law has no depth prior z_star_hat0")
    return float(par["z_star_hat0"].default)


# --- the laws --------------------------------------------------------------------------------
def _truth(teach, ctrl, log) -> dict:
    """The true errors (3-5), (3-6) of the run (the baselines have no V)."""
    qt, e, _ = true_errors_in_hand(teach, ctrl.i, log)
    return {"q_tilde_true": qt, "e_true": e}


def _choice(value, names: dict, what: str) -> str:
    """A named choice given by name or by its index (``--gain`` passes numbers)."""
    if isinstance(value, int | float) and not isinstance(value, bool) and \
            float(value).is_integer() and int(value) in names.values():
        return next(k for k, v in names.items() if v == int(value))
    if value not in names:
        raise ConfigError(f"unknown {what} {value!r}; known: "
                          f"{', '.join(f'{k} ({v})' for k, v in names.items())}")
    return value


def _ibvs(teach, options, lam, interaction, z_star_hat0):
    return IBVSController(teach.rig.view.camera.A, teach.p_star, teach.times, teach.images,
                          teach.p0, lam, z_star_hat0, interaction, teach.info.get("views", ()))


def ibvs(lam: float, interaction: str, z_star_hat0: float) -> Law:
    """IBVS on the points: ``v = -lambda L^+ e + L^+ s_d_dot``; ``interaction`` is
    ``current``, ``desired`` or ``mean`` (0, 1, 2)."""
    interaction = _choice(interaction, INTERACTION, "interaction")
    IBVSController.check_gains(lam, z_star_hat0)
    return Law(partial(_ibvs, lam=lam, interaction=interaction, z_star_hat0=z_star_hat0),
               _truth, lambda teach, c: {"lambda": c.lam, "interaction": c.interaction,
                                         "z_star_hat0": c.z_hat0},
               lambda lam=lam, interaction=interaction, z_star_hat0=z_star_hat0:
               ibvs(lam, interaction, z_star_hat0))


def _pbvs(teach, options, lam, translation):
    _, _, model = target_frame(teach.rig.world_points)  # the known patch
    return PBVSController(teach.rig.view.camera.A, model, teach.times, teach.images, lam,
                          translation)


def pbvs(lam: float, translation: str) -> Law:
    """PBVS on the pose from the known patch; ``translation`` is ``camera`` or ``target``
    (0, 1)."""
    translation = _choice(translation, TRANSLATION, "translation error")
    PBVSController.check_gains(lam)
    return Law(partial(_pbvs, lam=lam, translation=translation), _truth,
               lambda teach, c: {"lambda": c.lam, "translation": c.translation},
               lambda lam=lam, translation=translation: pbvs(lam, translation))


def _vs_2_5d(teach, options, lam_v, lam_w, z_star_hat0):
    return Servo25D(teach.rig.view.camera.A, teach.p_star, teach.times, teach.images,
                    teach.p0, lam_v, lam_w, z_star_hat0, teach.info.get("views", ()))


def vs_2_5d(lam_v: float, lam_w: float, z_star_hat0: float) -> Law:
    """2 1/2-D visual servoing with a fixed ``z*_i`` estimate."""
    Servo25D.check_gains(lam_v, lam_w, z_star_hat0)
    return Law(partial(_vs_2_5d, lam_v=lam_v, lam_w=lam_w, z_star_hat0=z_star_hat0), _truth,
               lambda teach, c: {"lambda_v": c.lam_v, "lambda_w": c.lam_w,
                                 "z_star_hat0": c.z_hat0},
               lambda lam_v=lam_v, lam_w=lam_w, z_star_hat0=z_star_hat0:
               vs_2_5d(lam_v, lam_w, z_star_hat0))
