"""The build's process-level caches (robots, taught paths, IK starts): a run with a warm
cache gives the same numbers as a cold one, bit for bit, and no run's state reaches the
next."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pinocchio as pin
import pytest

from armservo.robot import load_robot
from armservo.runner import run_scenario
from armservo.scenarios import REGISTRY, ScenarioOptions, cache
from armservo.scenarios.arms import add_patch_frame
from armservo.sim.motion import smooth_displacement
from armservo.sim.record import load_signals

_VOLATILE = ("wall_time_s", "started", "folder", "compile_s")


def _run(tmp_path, name: str, **kw) -> tuple[dict, dict]:
    out = tmp_path / name
    s = run_scenario("arm-regulation", out=out, progress=False, replay=False, plots=False,
                     **kw)
    return s, load_signals(out)


def _plain(v):
    """A summary value without its timings (``*_us_mean``: the resolver's)."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items() if not k.endswith("_us_mean")}
    return v


def _same(a: dict, b: dict) -> list[str]:
    """The summary keys whose values differ (volatile ones aside), compared exactly."""
    return [k for k in set(a) | set(b)
            if k not in _VOLATILE and repr(_plain(a.get(k))) != repr(_plain(b.get(k)))]


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_a_warm_cache_gives_the_cold_run_bit_for_bit(tmp_path, robot):
    kw = {"robot": robot, "duration": 0.4}
    cache.clear()
    cold, cold_log = _run(tmp_path, "cold", **kw)
    # another start on the same robot and path: its robot's Data moves elsewhere
    _run(tmp_path, "other", start_scale=1.7, **kw)
    before = cache.stats()
    warm, warm_log = _run(tmp_path, "warm", **kw)
    after = cache.stats()
    for c in ("robots", "taught", "reached"):  # every cache answered the warm run
        assert after[c]["hits"] > before[c]["hits"], c
    assert after["taught"]["misses"] == before["taught"]["misses"]
    assert warm["final_pixel_error_px"] == cold["final_pixel_error_px"]  # to the last bit
    assert np.array_equal(warm_log["q"], cold_log["q"])
    assert np.array_equal(warm_log["p"], cold_log["p"])
    assert _same(warm, cold) == []
    cache.clear()  # and cold again, after the warm ones
    again, again_log = _run(tmp_path, "again", **kw)
    assert again["final_pixel_error_px"] == cold["final_pixel_error_px"]
    assert np.array_equal(again_log["q"], cold_log["q"]) and _same(again, cold) == []


def test_each_build_gets_its_own_robot():
    cache.clear()
    a = cache.cached_robot("ur5")
    fid = add_patch_frame(a, 0.06, "side")  # what arm-eye-to-hand does to its robot
    a.forward(a.q_min * 0.5)
    a.q_home[0] += 0.1
    b = cache.cached_robot("ur5")
    fresh = load_robot("ur5")
    assert b is not a and b.model is not a.model and b.data is not a.data
    assert not b.model.existFrame("armservo_patch") and fid >= b.model.nframes
    assert b.model.nframes == fresh.model.nframes
    assert np.array_equal(b.q_home, fresh.q_home)
    for k in range(fresh.model.nframes):  # its Data as a fresh robot's: at home
        assert np.array_equal(b.data.oMf[k].homogeneous, fresh.data.oMf[k].homogeneous)
    assert cache.stats()["robots"] == {"entries": 1, "hits": 1, "misses": 1}


def test_the_robot_cache_follows_the_config_file(tmp_path):
    cfg = tmp_path / "arm.toml"
    shutil.copy(load_robot("ur5").config.path, cfg)
    first = cache.cached_robot(cfg)
    text = cfg.read_text()
    line = "velocity_limit_scale = 1.0 "
    assert line in text
    cfg.write_text(text.replace(line, "velocity_limit_scale = 0.5 "))  # same size
    second = cache.cached_robot(cfg)
    assert np.array_equal(second.v_max, 0.5 * first.v_max)
    assert np.array_equal(cache.cached_robot(cfg).v_max, second.v_max)
    home = first.q_home.copy()
    home[0] = float(np.nextafter(0.0, 1.0))  # one ulp of a joint angle is another robot
    cfg.write_text(cfg.read_text().replace("home = [0.0,", f"home = [{float(home[0])!r},"))
    assert cache.cached_robot(cfg).q_home[0] == home[0]


def test_cached_paths_are_read_only_and_starts_are_copies():
    cache.clear()
    opts = ScenarioOptions(robot="ur5", duration=0.2)
    b1 = REGISTRY["arm-regulation"].build(opts)
    (taught,) = cache.TAUGHT.data.values()
    assert not taught.run.q.flags.writeable and not taught.vec.flags.writeable
    assert isinstance(taught.run.poses, tuple)
    q0 = b1.teaching.q0
    q0[:] = 0.0  # a run that writes into its start
    b2 = REGISTRY["arm-regulation"].build(opts)
    assert not np.array_equal(b2.teaching.q0, q0)
    assert b2.teaching.desired_poses.flags.writeable  # the run's own copy
    assert not np.shares_memory(b2.teaching.desired_poses, taught.vec)
    assert cache.stats()["taught"]["hits"] == 1


def test_fingerprints_are_exact():
    f = cache.fingerprint
    x = 0.1
    assert f(x) == f(0.1) and f(x) != f(np.nextafter(x, 1.0))
    assert f(1) != f(1.0) != f(True)
    a = np.arange(6.0)
    b = a.copy()
    b[3] = np.nextafter(b[3], 9.0)
    assert f(a) == f(np.arange(6.0)) and f(a) != f(b) and f(a) != f(a.reshape(2, 3))
    T = pin.SE3(np.eye(3), np.array([0.1, 0.2, 0.3]))
    U = pin.SE3(np.eye(3), np.array([0.1, 0.2, np.nextafter(0.3, 1.0)]))
    assert f(T) == f(T.copy()) and f(T) != f(U)
    # a motion by its function's code and closure
    d1 = smooth_displacement(np.ones(6), np.zeros(6), 6.0)
    d2 = smooth_displacement(np.ones(6), np.zeros(6), 6.0)
    d3 = smooth_displacement(np.ones(6), np.zeros(6), np.nextafter(6.0, 7.0))
    assert f(d1) == f(d2) and f(d1) != f(d3)
    assert f(lambda t: t) != f(lambda t: 2 * t)
    with pytest.raises(cache.Unkeyable):
        f(object())
    r = load_robot("ur5")
    k = cache.robot_fingerprint(r)
    r.forward(r.q_min * 0.5)  # its Data is not in it
    assert cache.robot_fingerprint(r) == k
    add_patch_frame(r, 0.06)  # its frames are
    assert cache.robot_fingerprint(r) != k


def test_what_cannot_be_keyed_is_computed_and_not_cached(monkeypatch):
    cache.clear()
    opts = ScenarioOptions(robot="ur5", duration=0.2)
    want = REGISTRY["arm-regulation"].build(opts).teaching
    monkeypatch.setattr(cache, "robot_fingerprint", lambda robot: None)
    for _ in range(2):
        got = REGISTRY["arm-regulation"].build(opts).teaching
        assert np.array_equal(got.q0, want.q0)
        assert np.array_equal(got.desired_poses, want.desired_poses)
    assert cache.stats()["taught"]["hits"] == 0 and len(cache.TAUGHT) == 1


def test_the_caches_are_bounded():
    lru = cache.LRU(2)
    for k in "abc":
        lru.put(k, k.upper())
    assert list(lru.data) == ["b", "c"] and lru.get("a") is None
    assert lru.get("b") == "B"
    lru.put("d", "D")  # b was used: c goes
    assert list(lru.data) == ["b", "d"]
    lru.put(None, "x")
    assert len(lru) == 2 and lru.get(None) is None
    assert math.isfinite(cache.TAUGHT.size) and cache.TAUGHT.size <= 16


def test_a_long_taught_path_is_not_kept(monkeypatch):
    cache.clear()
    monkeypatch.setattr(cache, "TAUGHT_MAX_POSES", 10)
    REGISTRY["arm-regulation"].build(ScenarioOptions(robot="ur5", duration=0.2))
    assert len(cache.TAUGHT) == 0 and len(cache.REACHED) == 2


def _array_types(x, path: str = "robot", depth: int = 0) -> dict:
    """The numba type of every array reachable through the attributes of ``x``."""
    import numba

    if isinstance(x, np.ndarray):
        return {path: numba.typeof(x)}
    out: dict = {}
    if depth < 4 and hasattr(x, "__dict__"):
        for k, v in vars(x).items():
            out.update(_array_types(v, f"{path}.{k}", depth + 1))
    return out


def test_a_cached_robot_hands_the_kernels_the_same_types():
    cache.clear()
    fresh = load_robot("ur5")
    first, second = cache.cached_robot("ur5"), cache.cached_robot("ur5")
    want = _array_types(fresh)
    assert want["robot.config.camera.A"].mutable is False  # read-only: a type of its own
    assert _array_types(first) == want and _array_types(second) == want
    assert second.config is not first.config and second.model is not first.model
    assert second.config.camera.A is first.config.camera.A  # read-only: shared
