"""Start-up (issue 17, section 3): a usage or config error before any heavy import, the
scenario names known without the registry, the kernels loaded before the loop, and a
kernel cache that survives edits to modules that only call kernels. No wall clock: the
structure is asserted (what is imported, what is loaded when); ``scripts/bench_startup.py``
measures the times."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from armservo.errors import ConfigError, UnknownScenarioError

HEAVY = ("numpy", "pinocchio", "numba", "cv2", "scipy", "matplotlib", "meshcat", "dask",
         "distributed", "mink", "mujoco", "tqdm", "qpsolvers")


def _importtime(argv: list[str]) -> tuple[int, list[str], list[str]]:
    """Exit status, other stderr lines and every top-level package imported by
    ``python -X importtime ARGV``."""
    r = subprocess.run([sys.executable, "-X", "importtime", *argv], capture_output=True,
                       text=True, timeout=120)
    lines = r.stderr.splitlines()
    mods = [ln.rsplit("|", 1)[1].strip() for ln in lines if ln.startswith("import time:")]
    other = [ln for ln in lines if not ln.startswith("import time:")]
    return r.returncode, other, sorted({m.split(".")[0] for m in mods[1:]})  # [1:]: header


def test_importing_armservo_and_building_the_parser_imports_nothing_heavy():
    rc, other, mods = _importtime(["-c", "import armservo, armservo.scenarios, armservo.cli;"
                                   "armservo.cli.build_parser()"])
    assert rc == 0, other
    assert "armservo" in mods
    assert [m for m in HEAVY if m in mods] == []


def test_unknown_scenario_is_one_line_with_a_suggestion_before_any_heavy_import(tmp_path):
    out = tmp_path / "never"
    rc, other, mods = _importtime(["-m", "armservo.cli", "run", "ch3-trackin", "--out",
                                   str(out)])
    assert rc == 2
    assert len(other) == 1, other
    assert other[0].startswith("armservo: error: UnknownScenarioError: unknown scenario "
                               "'ch3-trackin'; did you mean 'ch3-tracking'? known: ")
    assert [m for m in HEAVY if m in mods] == []
    assert "armservo.runner" not in mods and not out.exists()


@pytest.mark.parametrize("args, message", [
    (["--duration", "-1"], "ConfigError: duration must be a finite number > 0 s, got -1.0"),
    (["--dt", "0.5"], "ConfigError: dt must be in (0, 0.1] s, got 0.5"),
    (["--duration", "1e-4"], "ConfigError: duration 0.0001 s is less than one tick of 0.001 s"),
    (["--robot", "ur5"], "ConfigError: ch3-tracking is free-flying: --robot does not apply"),
    (["--controller", "lqr"], "ConfigError: unknown controller 'lqr'; known: hu, ibvs, pbvs, "
                              "2.5d"),
    (["--pixel-noise", "-1"], "ConfigError: pixel_noise must be a finite number >= 0, got "
                              "-1.0"),
    (["--pixel-noise", "1000"], "ConfigError: pixel_noise must be a number in [0, 100] px"),
    (["--speed", "nan"], "ConfigError: speed must be a number in [0, 1000]x real time"),
    (["--gain", "K_v"], "ConfigError: --gain takes NAME=VALUE"),
    (["--dt", "1e-7"], "WorkLimitError: dt 1e-07 s is below the limit"),
])
def test_a_bad_value_is_refused_before_any_heavy_import(tmp_path, args, message):
    out = tmp_path / "never"
    rc, other, mods = _importtime(["-m", "armservo.cli", "run", "ch3-tracking", "--headless",
                                   "--out", str(out), *args])
    assert rc == 2
    assert len(other) == 1 and other[0].startswith(f"armservo: error: {message}"), other
    assert [m for m in HEAVY if m in mods] == []
    assert not out.exists()


def test_the_catalog_lists_the_registry():
    from armservo.scenarios import CATALOG, REGISTRY

    assert sorted(CATALOG) == sorted(REGISTRY)
    for name, sc in REGISTRY.items():
        e = CATALOG[name]
        assert (e.kind, e.default_duration, e.baselines) == \
            (sc.kind, sc.default_duration, sc.baselines), name


def test_the_suggestion_is_the_closest_name_or_none():
    from armservo.scenarios import check_scenario

    with pytest.raises(UnknownScenarioError, match=r"did you mean 'arm-regulation'\? known"):
        check_scenario("arm-regulaton")
    with pytest.raises(UnknownScenarioError) as err:
        check_scenario("zzz")
    assert "did you mean" not in str(err.value) and "known: arm-calibration-error" in str(err.value)
    assert check_scenario("ch5-catadioptric").kind == "free-flying"


@pytest.mark.parametrize("name, kw", [
    ("ch3-tracking", {"duration": -1.0}),
    ("ch3-tracking", {"duration": math.inf}),
    ("ch3-tracking", {"duration": "x"}),
    ("ch3-tracking", {"dt": 0.0}),
    ("ch3-tracking", {"dt": 0.2}),
    ("ch3-tracking", {"duration": 1e-4}),
    ("ch3-tracking", {"robot": "ur5"}),
    ("ch3-tracking", {"motion_scale": 2.0}),
    ("ch3-tracking", {"start_scale": 0.5}),
    ("arm-tracking", {"start_scale": -1.0}),
    ("arm-tracking", {"motion_scale": -1.0}),
    ("ch3-tracking", {"controller": "lqr"}),
    ("ch4-daisy-chain", {"controller": "ibvs"}),
])
def test_the_light_checks_give_the_full_validation_s_message(name, kw):
    from armservo.scenarios import REGISTRY, ScenarioOptions, check_run

    with pytest.raises(ConfigError) as light:
        check_run(name, **kw)
    with pytest.raises(ConfigError) as full:
        REGISTRY[name].validate(ScenarioOptions(**kw))
    assert str(light.value) == str(full.value)


@pytest.mark.parametrize("kw", [{"features": "sift"}, {"fps": 0.0}, {"latency": -1.0},
                                {"pixel_noise": math.nan}, {"image_noise": -2.0}])
def test_the_light_sensor_checks_give_sensor_options_message(kw):
    from armservo.scenarios import check_run
    from armservo.sim.sensor import SensorOptions

    with pytest.raises(ConfigError) as light:
        check_run("ch3-tracking", **kw)
    with pytest.raises(ConfigError) as full:
        SensorOptions(**kw)
    assert str(light.value) == str(full.value)


_LOADS = textwrap.dedent("""
    import gc, json, sys
    import numpy as np
    from numba.core.dispatcher import Dispatcher
    from armservo.scenarios import REGISTRY, ScenarioOptions
    from armservo.sim import loop

    def loaded():
        return sum(len(d.overloads) for d in gc.get_objects() if isinstance(d, Dispatcher))

    def key(x):
        if hasattr(x, "homogeneous"):
            x = x.homogeneous
        if isinstance(x, np.ndarray):
            return (x.dtype.str, x.shape, x.tobytes())
        if isinstance(x, (list, tuple)):
            return tuple(key(v) for v in x)
        if isinstance(x, dict):
            return tuple((k, key(v)) for k, v in sorted(x.items()))
        return repr(x)

    def state(b):
        c = b.controller
        snap = c._snapshot() if hasattr(c, "_snapshot") else []
        b.plant.sense(0.0)  # body_pose: the pose at the last sense
        return key((snap, b.plant.state(), b.plant.body_pose()))

    first = []  # kernels loaded when the first tick starts

    def hook(fn):
        def wrapped(*a, **k):
            if not first:
                first.append(loaded())
            return fn(*a, **k)
        return wrapped

    loop.CompiledTick.run = hook(loop.CompiledTick.run)
    loop._python_tick = hook(loop._python_tick)

    def build(name):
        robot = "ur5" if REGISTRY[name].kind == "arm" else None
        return REGISTRY[name].build(ScenarioOptions(robot=robot, duration=0.02))

    def run(b):
        return loop.run_closed_loop(b.plant, b.camera, b.controller, b.duration, b.dt,
                                    progress=False, sensor=b.sensor)

    out = {}
    for name in sys.argv[1:]:
        b = build(name)  # the loop alone
        first.clear()
        n0 = loaded()
        r = run(b)
        out[name] = {"before_first_tick": first[0] - n0, "in_loop": loaded() - first[0],
                     "status": r.status}
        b = build(name)  # load_kernels, then the loop: nothing more, the state kept
        s0 = state(b)
        loop.load_kernels(b.plant, b.camera, b.controller, b.sensor, b.dt)
        n1, s1 = loaded(), state(b)
        run(b)
        out[name].update(state_kept=s0 == s1, after_load_kernels=loaded() - n1)
    print(json.dumps(out))
""")


def test_every_kernel_of_a_run_is_loaded_before_its_loop():
    """The compiled free-flying tick, the compiled arm tick and the Python tick (a
    catadioptric camera): run_closed_loop loads kernels before its first tick and none
    after it; load_kernels alone loads all of them and leaves every state as it was."""
    names = ["ch3-tracking", "arm-tracking", "ch5-catadioptric"]
    r = subprocess.run([sys.executable, "-c", _LOADS, *names], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.splitlines()[-1])
    for name in names:
        assert res[name]["status"] == "finished", res
        assert res[name]["before_first_tick"] > 0, res  # run_closed_loop loads them first
        assert res[name]["in_loop"] == 0, res
        assert res[name]["after_load_kernels"] == 0, res
        assert res[name]["state_kept"], res


def test_the_kernel_cache_survives_edits_to_modules_that_only_call_kernels(tmp_path):
    import armservo
    from armservo._jit import _source_hash

    pkg = tmp_path / "armservo"
    shutil.copytree(Path(armservo.__file__).parent, pkg,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc"))
    h0 = _source_hash(pkg)

    def edited(rel: str) -> str:
        f = pkg / rel
        text = f.read_text()
        f.write_text(text + "\n# edited\n")
        try:
            return _source_hash(pkg)
        finally:
            f.write_text(text)

    for rel in ("sim/loop.py", "runner.py", "cli.py", "scenarios/registry.py"):
        assert edited(rel) == h0, rel  # they call kernels, define none
    for rel in ("sim/tick.py", "control/quaternion_tracking.py", "errors.py", "_jit.py"):
        assert edited(rel) != h0, rel  # kernels, or what kernels import
