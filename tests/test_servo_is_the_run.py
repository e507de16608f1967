"""``armservo run`` and ``armservo.Servo`` are one servo: on an arm scenario's
desired images, a user's loop of ``Servo.step`` on a kinematic driver (or on the MuJoCo
plant's) sends the very
commands the run logs (its compiled tick where it runs compiled), the same law, the
same resolver (the robot config's backend and null-space objective) and the same limits.
(Chapter 7's run starts its estimates at half the true parameters, as Section 7.5 does;
the Servo at (7-34) of the nominal camera, having no ground truth: they differ by design.)
"""

from __future__ import annotations

import numpy as np
import pytest

import armservo
from armservo.drivers import KinematicDriver
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.loop import measure, run_closed_loop

SECONDS = 1.0


def _servo_of(built, resolver: str | None = None) -> armservo.Servo:
    """A Servo on the scenario's desired images, with its law's gains and estimates."""
    T, ctrl, robot = built.teaching, built.controller, built.plant.body.robot
    kind = type(ctrl).__name__
    kw = dict(times=T.times, reference=T.p_star, dt=built.dt,
              views=T.info.get("views", ()), resolver=resolver)
    if kind == "CameraInHandTracker":
        kw.update(law="hu", gains=ctrl.gains, z_star_hat0=ctrl.z_hat0)
    elif kind == "IBVSController":
        kw.update(law="ibvs", gains={"lam": ctrl.lam}, z_star_hat0=ctrl.z_hat0)
    elif kind == "Servo25D":
        kw.update(law="2.5d", gains={"lam_v": ctrl.lam_v, "lam_w": ctrl.lam_w},
                  z_star_hat0=ctrl.z_hat0)
    elif kind == "CameraToHandTracker":
        frame = robot.model.frames[built.plant.body.frame_id].name
        kw.update(law="camera-to-hand", gains=ctrl.gains, z_star_hat0=ctrl.z_hat0,
                  hand=armservo.FixedCamera(frame, ctrl.R_star, ctrl.s_hat0, ctrl.Gamma))
    elif kind == "DaisyChainTracker":  # pi on the hand, then pi*: the plant's rows
        frame = robot.model.frames[built.plant.body.frame_id].name
        chain = armservo.DaisyChain(frame, ctrl.chain.A2, ctrl.chain.R_r_star,
                                    built.plant.body_points)
        kw.update(law="daisy-chain", gains=ctrl.gains, z_star_hat0=ctrl.z_hat0, chain=chain,
                  views=(), camera=built.camera)  # camera I, not the arm's
    elif kind == "CatadioptricTracker":
        kw.update(law="catadioptric", gains=ctrl.gains, z_star_hat0=ctrl.z_hat0,
                  camera=built.camera)
    elif kind == "CalibrationErrorController":  # regulation: one image, A_hat
        M = len(built.plant.directions)
        return armservo.Servo(robot, T.images[0], law="calibration-error", gains=ctrl.gains,
                              camera=ctrl.A_hat, vanishing_points=M, dt=built.dt,
                              resolver=resolver)
    else:
        raise AssertionError(kind)
    return armservo.Servo(robot, T.images, **kw)


CASES = [("arm-regulation", {}), ("arm-tracking", {}),
         ("arm-regulation", {"resolver": "mink"}), ("arm-tracking", {"plant": "mujoco"}),
         ("arm-regulation", {"controller": "ibvs"}),
         ("arm-regulation", {"controller": "2.5d"}),
         ("arm-eye-to-hand", {}), ("arm-catadioptric", {}),
         ("arm-daisy-chain", {}), ("arm-calibration-error", {})]


@pytest.mark.parametrize("robot", ["ur5", "panda"])
@pytest.mark.parametrize("name,options", CASES,
                         ids=["-".join((n, *o.values())) for n, o in CASES])
def test_a_servo_in_a_user_loop_sends_the_runs_commands(name, options, robot):
    opts = ScenarioOptions(robot=robot, duration=SECONDS, **options)
    run = REGISTRY[name].build(opts)
    r = run_closed_loop(run.plant, run.camera, run.controller, SECONDS, run.dt,
                        progress=False)
    assert r.status == "finished"
    n = int(round(SECONDS / run.dt))
    q_run, qd_run = np.asarray(r.log["q"])[:n], np.asarray(r.log["qd"])[:n]

    built = REGISTRY[name].build(opts)  # a fresh copy: its plant makes the pixels only
    servo = _servo_of(built, options.get("resolver"))
    plant = built.plant
    # the MuJoCo plant's own driver (its camera reads the driver's state), else the
    # integrator
    driver = getattr(plant.body, "driver", None) or \
        KinematicDriver(plant.body.robot, built.teaching.q0, built.dt)
    q_user, qd_user = [], []
    for _ in range(n):
        t, q, _ = driver.read_state()
        plant.body.q[:] = q  # the camera sees the driver's arm
        p = measure(built.camera, *plant.sense(t))
        cmd = servo.step(q, p, t)
        assert cmd.status == "servoing", cmd.status
        driver.command(cmd.qd)
        q_user.append(q)
        qd_user.append(cmd.qd)
    q_user, qd_user = np.array(q_user), np.array(qd_user)
    # the run moved: the comparison is not of two arms at rest
    assert np.abs(qd_run).max() > 0.01
    assert np.abs(qd_user - qd_run).max() < 1e-9 * max(1.0, np.abs(qd_run).max())
    assert np.abs(q_user - q_run).max() < 1e-9
