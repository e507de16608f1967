"""The sensor of exact features in the compiled tick (issue 19): frame rate, latency and
pixel noise measured as the Python sensor measures them, the tick compiled."""

from __future__ import annotations

import numpy as np
import pytest

from armservo.geometry.camera import PinholeCamera
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim import loop
from armservo.sim.loop import CompiledTick, run_closed_loop
from armservo.sim.sensor import SensorOptions

FULL = SensorOptions(fps=30.0, latency=0.02, pixel_noise=0.5, seed=7)


def _build(name: str, sensor: SensorOptions, duration: float):
    kw = {"robot": "ur5"} if name.startswith("arm") else {}
    return REGISTRY[name].build(ScenarioOptions(duration=duration, sensor=sensor, **kw))


def _run(built, compiled: bool, monkeypatch, camera=None):
    """The run, and the ticks that went through the Python tick."""
    python_ticks = []
    tick = loop._python_tick

    def counted(*args, **kwargs):
        python_ticks.append(args[4])
        return tick(*args, **kwargs)

    with monkeypatch.context() as m:
        m.setattr(loop, "_python_tick", counted)
        if not compiled:
            m.setattr(CompiledTick, "supports", staticmethod(lambda *a: False))
        r = run_closed_loop(built.plant, camera or built.camera, built.controller,
                            built.duration, built.dt, progress=False, sensor=built.sensor)
    return r, python_ticks


def _same(a, b, keys) -> None:
    for key in keys:
        x, y = a.log[key], b.log[key]
        assert x.shape == y.shape and np.all(np.isfinite(x)), key
        assert np.abs(x - y).max() <= 1e-9 * max(1.0, np.abs(y).max()), key


# Section 3.5's printed gains lose the features at 30 fps (about 0.1 s in, both paths:
# see the test below); ch3-tracking runs its sensor at 100 fps
@pytest.mark.parametrize(("name", "options"), [
    ("arm-tracking", FULL),
    ("ch3-tracking", SensorOptions(fps=100.0, latency=0.003, pixel_noise=0.5, seed=7)),
    ("ch3-tracking", SensorOptions(latency=0.008)),  # a frame every tick, queued
    ("ch3-tracking", SensorOptions(pixel_noise=0.3, seed=2)),  # noise every tick
    ("ch3-tracking", SensorOptions(fps=1500.0, latency=0.004, pixel_noise=1.0)),  # > 1/dt
])
def test_the_compiled_sensor_logs_what_the_python_sensor_logs(name, options, monkeypatch):
    fast, slow = _build(name, options, 1.2), _build(name, options, 1.2)
    assert CompiledTick.senses(fast.sensor)
    a, ticks_a = _run(fast, True, monkeypatch)
    b, ticks_b = _run(slow, False, monkeypatch)
    assert ticks_a == [] and len(ticks_b) == b.steps  # compiled, then every tick in Python
    assert a.status == b.status == "finished" and a.steps == b.steps
    keys = ["p", "p_true", "measurement_age", "twist", "e", "p_d", "camera_pose"]
    _same(a, b, keys + (["q", "qd"] if name.startswith("arm") else ["body_pose"]))
    sa, sb = fast.sensor.summary(), slow.sensor.summary()
    assert sa["frames"] == sb["frames"] > 0
    assert sa["measurement_rms_px"] == pytest.approx(sb["measurement_rms_px"], rel=1e-12)
    assert sa["measurement_max_px"] == pytest.approx(sb["measurement_max_px"], rel=1e-12)
    # the sensor is left as the Python one: its generator, queue and held measurement
    assert fast.sensor.rng.bit_generator.state == slow.sensor.rng.bit_generator.state
    assert fast.sensor.next_exposure == slow.sensor.next_exposure
    assert len(fast.sensor.queue) == len(slow.sensor.queue)
    for x, y in zip(fast.sensor.current, slow.sensor.current, strict=True):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9)  # the projections: 1e-13


@pytest.mark.parametrize("options", [
    SensorOptions(features="detect", fps=30.0, pixel_noise=0.5, seed=3),
    SensorOptions(features="klt", fps=30.0, latency=0.02, image_noise=2.0, seed=4)])
def test_rendered_frames_are_exposed_in_python_and_held_by_the_compiled_tick(options,
                                                                             monkeypatch):
    fast, slow = _build("arm-tracking", options, 1.0), _build("arm-tracking", options, 1.0)
    assert CompiledTick.senses(fast.sensor)
    exposed = []
    expose = type(fast.sensor)._expose

    def counted(self, t, *args):
        exposed.append(t)
        return expose(self, t, *args)

    monkeypatch.setattr(type(fast.sensor), "_expose", counted)
    a, ticks_a = _run(fast, True, monkeypatch)
    n_fast = len(exposed)
    b, _ = _run(slow, False, monkeypatch)
    assert ticks_a == [] and a.status == b.status == "finished" and a.steps == b.steps
    _same(a, b, ["p", "p_true", "measurement_age", "twist", "q", "qd", "p_d"])
    sa, sb = fast.sensor.summary(), slow.sensor.summary()
    assert sa["frames"] == sb["frames"] == n_fast == 31  # Python at 30 fps only
    assert sa["detections"] == sb["detections"]
    assert sa["measurement_rms_px"] == pytest.approx(sb["measurement_rms_px"], rel=1e-9)
    assert fast.sensor.rng.bit_generator.state == slow.sensor.rng.bit_generator.state


def test_a_subclass_that_measures_otherwise_stays_on_the_python_tick() -> None:
    from armservo.sim.sensor import Sensor

    class Odd(Sensor):
        def _expose(self, *args):
            return super()._expose(*args)

    built = _build("arm-tracking", FULL, 0.1)
    assert CompiledTick.senses(None) and CompiledTick.senses(built.sensor)
    assert not CompiledTick.senses(Odd(built.camera, FULL, built.dt))


@pytest.mark.parametrize(("name", "camera"), [
    ("arm-tracking", lambda A: PinholeCamera(A, (640, 330))),
    ("ch3-tracking", lambda A: PinholeCamera(A, (1280, 740))),
    ("ch3-tracking", lambda A: None)])  # its own camera: lost at 30 fps
def test_features_leaving_the_image_stop_both_paths_at_the_same_tick(name, camera,
                                                                     monkeypatch):
    runs = []
    for compiled in (True, False):
        built = _build(name, FULL, 4.0 if name.startswith("arm") else 3.0)
        r, ticks = _run(built, compiled, monkeypatch, camera(built.camera.A))
        runs.append((r, ticks, built.sensor.summary()))
    (a, ticks_a, sa), (b, _, sb) = runs
    assert a.status.startswith("stopped: FeaturesOutOfViewError"), a.status
    assert a.status == b.status and a.steps == b.steps
    assert ticks_a == [a.steps]  # the failing tick replayed in Python, with the sensor
    _same(a, b, ["p", "p_true", "measurement_age", "twist"])
    assert sa == sb


def test_the_test_bed_sensor_runs_compiled_as_in_python(monkeypatch):
    """ch3-experiment's camera films the screen (its own frame and pixel mapping)."""
    fast, slow = (REGISTRY["ch3-experiment"].build(ScenarioOptions(duration=1.0))
                  for _ in range(2))
    assert CompiledTick.senses(fast.sensor)
    a, ticks_a = _run(fast, True, monkeypatch)
    b, _ = _run(slow, False, monkeypatch)
    assert ticks_a == [] and a.status == b.status == "finished" and a.steps == b.steps
    _same(a, b, ["p", "p_true", "measurement_age", "twist", "p_d", "body_pose"])
    sa, sb = fast.sensor.summary(), slow.sensor.summary()
    assert sa.pop("measurement_rms_px") == pytest.approx(sb.pop("measurement_rms_px"),
                                                         rel=1e-9)
    assert sa.pop("measurement_max_px") == pytest.approx(sb.pop("measurement_max_px"),
                                                         rel=1e-9)
    assert sa == sb


_LOADS = """
import gc, json
from numba.core.dispatcher import Dispatcher
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim import loop
from armservo.sim.sensor import SensorOptions

def loaded():
    return sum(len(d.overloads) for d in gc.get_objects() if isinstance(d, Dispatcher))

out = {}
for features in ("exact", "detect"):
    o = SensorOptions(features=features, fps=30.0, latency=0.02, pixel_noise=0.5)
    b = REGISTRY["arm-tracking"].build(ScenarioOptions(robot="ur5", duration=0.1, sensor=o))
    loop.load_kernels(b.plant, b.camera, b.controller, b.sensor, b.dt)
    n = loaded()
    r = loop.run_closed_loop(b.plant, b.camera, b.controller, b.duration, b.dt,
                             progress=False, sensor=b.sensor)
    out[features] = {"status": r.status, "in_loop": loaded() - n}
print(json.dumps(out))
"""


def test_a_sensor_run_loads_every_kernel_before_its_loop():
    import json
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", _LOADS], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.splitlines()[-1])
    assert res == {f: {"status": "finished", "in_loop": 0} for f in ("exact", "detect")}


@pytest.mark.parametrize("name", ["arm-tracking", "ch3-tracking"])
def test_noise_drawn_a_few_frames_ahead_gives_the_same_run(name, monkeypatch):
    """The tick asks for more noise rows when a block runs out (NEED_NOISE): the run is
    the one with the rows drawn a block ahead."""
    from armservo.sim import sensor_tick

    options = SensorOptions(pixel_noise=0.5, latency=0.002, seed=5)
    a, _ = _run(_build(name, options, 0.3), True, monkeypatch)
    refill = sensor_tick.HeldSensor.refill
    asked = []

    def short(self, ticks):
        asked.append(ticks)
        refill(self, 1)  # 8 rows at a time: a frame every tick runs out in 8

    monkeypatch.setattr(sensor_tick.HeldSensor, "refill", short)
    b, ticks_b = _run(_build(name, options, 0.3), True, monkeypatch)
    assert ticks_b == [] and len(asked) > 301 // 8
    assert a.status == b.status == "finished"
    for key in ("p", "p_true", "measurement_age", "twist"):
        np.testing.assert_array_equal(a.log[key], b.log[key], err_msg=key)  # the same bits
