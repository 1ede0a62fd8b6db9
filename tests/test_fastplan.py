"""quadplan._fastplan repeats vo's clearance and choice and the path follower to the last bit.

The Python in quadplan/planners/vo.py and follower.py is the reference: every comparison here is exact
(==), on random cases and on whole episodes flown both ways.
"""

import math

import numpy as np
import pytest

from quadplan.planners import follower as follower_module
from quadplan.planners import vo as vo_module
from quadplan.planners.base import Observation, ObstacleState
from quadplan.planners.follower import PathFollower
from quadplan.planners.vo import VelocityObstacle, _samples, _term, compiled_vo, horizon_clearance

fast = pytest.importorskip("quadplan._fastplan")


def _obstacle(rng, moving=True):
    box = rng.random() < 0.5
    kw = dict(name="o", shape="box" if box else "cylinder", position=rng.uniform(0, 10, 2),
              velocity=rng.uniform(-1.5, 1.5, 2) if moving else np.zeros(2), moving=moving)
    if rng.random() < 0.15:
        kw["velocity"] = np.zeros(2)
    if box:
        kw.update(half_size=tuple(rng.uniform(0.05, 2.0, 2)), yaw=float(rng.uniform(-math.pi, math.pi)))
    else:
        kw.update(radius=float(rng.uniform(0.05, 1.0)))
    return ObstacleState(**kw)


def _candidates(rng, speed):
    planner = VelocityObstacle(speed=speed, n_headings=int(rng.integers(4, 40)), n_speeds=int(rng.integers(1, 6)))
    pref = rng.uniform(-speed, speed, 2)
    return np.vstack([pref, speed * planner._samples])


def test_horizon_clearance_is_the_same_float():
    rng = np.random.default_rng(0)
    for trial in range(400):
        o = _obstacle(rng, moving=trial % 3 != 0)
        speed = float(rng.uniform(0.2, 3.0))
        horizon = float(rng.choice([0.5, 2.0, rng.uniform(0.01, 5.0)]))
        xy = o.position + rng.normal(0, 1.5, 2) if trial % 4 else rng.uniform(0, 10, 2)
        cand = _candidates(rng, speed)
        want = horizon_clearance(xy, cand, o, horizon, speed)
        term = _term(o, horizon, speed, speed + math.hypot(*o.velocity), 0.0, None)
        for exhaustive in (False, True):
            got = np.empty(len(cand))
            fast.vo_horizon_clearance(tuple(map(float, xy)), cand, got, *term[:13], exhaustive)
            assert np.array_equal(got, want), (trial, exhaustive, np.abs(got - want).max())


def test_clearance_inside_and_at_the_centre():
    rng = np.random.default_rng(1)
    for trial in range(100):
        o = _obstacle(rng)
        speed = 1.0
        xy = np.array(o.position, dtype=float) + (0.0 if trial % 2 else rng.normal(0, 0.05, 2))
        cand = _candidates(rng, speed)
        want = horizon_clearance(xy, cand, o, 2.0, speed)
        term = _term(o, 2.0, speed, speed + math.hypot(*o.velocity), 0.0, None)
        got = np.empty(len(cand))
        fast.vo_horizon_clearance(tuple(map(float, xy)), cand, got, *term[:13])
        assert np.array_equal(got, want)


def test_samples_match_linspace():
    for relative, horizon in ((1.0, 2.0), (2.7, 0.5), (0.3, 7.3), (4.9, 30.0)):
        n, step = _samples(relative, horizon)
        assert n >= 2 and step == relative * horizon / (n - 1)


def _observation(rng, n_moving, n_static, xy=None):
    obstacles = tuple(_obstacle(rng, moving=False) for _ in range(n_static)) + tuple(
        _obstacle(rng) for _ in range(n_moving))
    xy = rng.uniform(1, 9, 2) if xy is None else xy
    return Observation(time=0.0, position=np.array([xy[0], xy[1], 1.0]), velocity=np.zeros(3), yaw=0.0,
                       goal=np.array([9.5, 9.5]), goal_tolerance=0.2, arena=(10.0, 10.0), altitude=1.0,
                       quad_radius=0.17, obstacles=obstacles)


def test_vo_choice_is_the_same(monkeypatch):
    """The planner's choice, admissible count and clearance, compiled and Python, tick after tick."""
    rng = np.random.default_rng(2)
    for trial in range(60):
        kw = dict(speed=float(rng.uniform(0.5, 2.5)), smoothing=float(rng.choice([0.0, 0.5, 3.0])),
                  margin=float(rng.uniform(0.0, 0.4)), static_horizon=float(rng.choice([0.0, 0.5, 1.5])))
        planners = {}
        seed = int(rng.integers(1 << 30))
        for c in (True, False):
            r = np.random.default_rng(seed)
            if not c:
                monkeypatch.setenv("QUADPLAN_PURE_PYTHON", "1")
            else:
                monkeypatch.delenv("QUADPLAN_PURE_PYTHON", raising=False)
            assert (compiled_vo() is not None) == c
            planner = VelocityObstacle(**kw)         # takes the compiled path or not at reset
            assert (planner._fast is not None) == c
            out = []
            xy = None
            for _tick in range(8):
                obs = _observation(r, int(r.integers(0, 6)), int(r.integers(0, 3)), xy)
                try:
                    sp = planner.plan(obs)
                except Exception as e:          # no path on the static map: both must say so
                    out.append(type(e).__name__)
                    break
                d = planner.debug()
                out.append((sp.velocity, d["admissible"], d["clearance"]))
                xy = obs.xy + 0.1 * np.asarray(sp.velocity)
            planners[c] = out
        assert planners[True] == planners[False], trial


def test_vo_pure_python_switch(monkeypatch):
    monkeypatch.setenv("QUADPLAN_PURE_PYTHON", "1")
    assert compiled_vo() is None and compiled_vo(False) is None
    assert compiled_vo(True) is fast
    monkeypatch.setattr(vo_module, "_fastplan", None)
    with pytest.raises(RuntimeError):
        compiled_vo(True)


def _random_path(rng):
    n = int(rng.integers(1, 40))
    kind = rng.integers(3)
    if kind == 0:       # grid-like steps of 0.1 m, with repeated points
        steps = rng.integers(-1, 2, (n, 2)) * 0.1
        path = np.cumsum(np.vstack([rng.uniform(0, 10, 2), steps]), axis=0)
    elif kind == 1:
        path = rng.uniform(0, 10, (n, 2))
    else:
        path = np.cumsum(rng.normal(0, 0.7, (n, 2)), axis=0) + 5.0
    return path


def test_follower_is_the_same(monkeypatch):
    rng = np.random.default_rng(3)
    for trial in range(200):
        path = _random_path(rng)
        lookahead = float(rng.uniform(0.1, 1.5))
        a, b = PathFollower(lookahead=lookahead), PathFollower(lookahead=lookahead)
        monkeypatch.delenv("QUADPLAN_PURE_PYTHON", raising=False)
        a.set_path(path)                                  # the compiled path is taken when the path is set
        monkeypatch.setenv("QUADPLAN_PURE_PYTHON", "1")
        b.set_path(path)
        assert a._fast is fast and b._fast is None
        xy = np.array(path[0], dtype=float) + rng.normal(0, 0.3, 2)
        for _tick in range(30):
            sa, da = a.setpoint(xy, 1.3), a.distance_to_path(xy)
            sb, db = b.setpoint(xy, 1.3), b.distance_to_path(xy)
            assert sa == sb and da == db, trial
            assert (a.segment, a.progress) == (b.segment, b.progress)
            assert np.array_equal(a.carrot, b.carrot)
            xy = xy + 0.08 * np.asarray(sa.velocity) + rng.normal(0, 0.05, 2)
        for s in (-1.0, 0.0, a.length, a.length + 1.0, *rng.uniform(0, a.length + 1e-9, 5)):
            assert np.array_equal(np.array(fast.follow_point(a.path, a._arc, float(s))), a.point_at(float(s)))


@pytest.mark.parametrize("scenario", ["swarm:0", "swarm:3", "crossing:1", "dense:2", "paper-dynamic", "head-on"])
def test_vo_episodes_are_the_same(monkeypatch, scenario):
    """Whole episodes of vo (the follower and the clearance), compiled against pure Python."""
    from quadplan.scenario import load_scenario
    from quadplan.sim import run_episode

    keys = ("status", "sim_time", "time_to_goal", "collisions", "path_length", "min_clearance", "control_effort",
            "planner_ticks")
    sc = load_scenario(scenario)
    fast_rec = run_episode(sc, "vo", seed=1).record
    monkeypatch.setattr(vo_module, "_fastplan", None)        # the planner's Python, the compiled physics
    monkeypatch.setattr(follower_module, "_fastplan", None)
    assert compiled_vo() is None and VelocityObstacle()._fast is None
    slow_rec = run_episode(sc, "vo", seed=1).record
    assert {k: fast_rec[k] for k in keys} == {k: slow_rec[k] for k in keys}


def test_apf_repulsion_is_the_same_float():
    """Many obstacles in range (Python's `rho ** 2` is libm's pow, not rho * rho: the compiled code calls pow)."""
    from quadplan.planners.apf import APF

    rng = np.random.default_rng(9)
    planner = APF(rho0=1.5)
    assert planner._fast is fast
    for trial in range(400):
        obstacles = tuple(_obstacle(rng, moving=bool(rng.random() < 0.3)) for _ in range(12))
        xy = rng.uniform(2, 8, 2)
        obs = Observation(time=0.0, position=np.array([xy[0], xy[1], 1.0]), velocity=np.zeros(3), yaw=0.0,
                          goal=np.array([9.5, 9.5]), goal_tolerance=0.2, arena=(10.0, 10.0), altitude=1.0,
                          quad_radius=0.17, obstacles=obstacles)
        planner._fast = fast
        compiled = planner.forces(obs)
        planner._fast = None
        reference = planner.forces(obs)
        assert all(np.array_equal(a, b) for a, b in zip(compiled, reference, strict=True)), trial
    # One obstacle in range at a time, many times: pow and rho * rho differ in about 1 case in 1000.
    xy = np.array([5.0, 5.0])
    for trial in range(12000):
        o = _obstacle(rng, moving=False)
        o = ObstacleState("o", o.shape, xy + rng.uniform(-1.2, 1.2, 2), np.zeros(2), o.radius, o.half_size, o.yaw)
        obs = Observation(time=0.0, position=np.array([5.0, 5.0, 1.0]), velocity=np.zeros(3), yaw=0.0,
                          goal=np.array([9.5, 9.5]), goal_tolerance=0.2, arena=(10.0, 10.0), altitude=1.0,
                          quad_radius=0.17, obstacles=(o,))
        planner._fast = fast
        compiled = planner.forces(obs)[1]
        planner._fast = None
        assert np.array_equal(compiled, planner.forces(obs)[1]), trial


def test_clearance_of_non_finite_and_far_inputs():
    """NaN propagates as numpy's min does; coordinates far beyond any arena take the exhaustive loop."""
    rng = np.random.default_rng(10)
    for position in ((np.nan, 2.0), (1e120, 3.0), (4.0, -1e150)):
        for shape in ("cylinder", "box"):
            o = ObstacleState("o", shape, np.array(position), np.array([0.3, -0.2]), radius=0.4,
                              half_size=(0.3, 0.5), yaw=0.4, moving=True)
            cand = _candidates(rng, 1.0)
            with np.errstate(invalid="ignore", over="ignore"):
                want = horizon_clearance(np.array([1.0, 1.0]), cand, o, 2.0, 1.0)
            term = _term(o, 2.0, 1.0, 1.0 + math.hypot(*o.velocity), 0.0, None)
            got = np.empty(len(cand))
            fast.vo_horizon_clearance((1.0, 1.0), cand, got, *term[:13])
            assert np.array_equal(got, want, equal_nan=True)
            clearance = np.empty(len(cand))
            fast.vo_select((1.0, 1.0), cand, clearance, [term], (0.0, 0.0), None, 0.5)
            assert np.array_equal(clearance, want, equal_nan=True)
