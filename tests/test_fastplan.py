"""The local planners' kernels (quadplan/kernels/local.py): compiled equals interpreted, and both equal the
numpy the planners were first written in (vo's clearance and choice, the follower, APF's repulsion).

Every comparison is exact (==, NaN where NaN), on seeded random cases.
"""

import math

import numpy as np
import pytest

from quadplan.kernels import interpreted, local
from quadplan.planners import packing
from quadplan.planners.apf import _EPS, _MIN_RHO, APF
from quadplan.planners.base import Observation, ObstacleState
from quadplan.planners.follower import PathFollower, PathFollower3D
from quadplan.planners.vo import VelocityObstacle, _samples, _term

slow = interpreted(local)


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


def _vo_term(o, horizon, own_speed, sub1=0.0, sub2=None):
    return np.array(_term((*packing.floats(o.position), *packing.floats(o.velocity)), packing.footprint(o)[1],
                          horizon, own_speed + math.hypot(*o.velocity), sub1, sub2))


# -- numpy references: the planners' arithmetic as first written ---------------------------------------

def numpy_horizon_clearance(xy, velocities, obstacle, horizon, own_speed):
    """min over the time samples np.linspace(0, horizon, n) of the footprint distance, less half a step."""
    v_obs = np.asarray(obstacle.velocity, dtype=float)
    n, step = _samples(own_speed + math.hypot(*v_obs), horizon)
    t = np.linspace(0.0, horizon, n)
    points = np.asarray(xy, dtype=float) + velocities[:, None, :] * t[None, :, None]
    centres = np.asarray(obstacle.position, dtype=float) + v_obs * t[:, None]
    return obstacle.distance(points, position=centres).min(axis=1) - 0.5 * step


def numpy_choice(candidates, clearance, preferred, previous, smoothing):
    admissible = clearance > 0
    if admissible.any():
        cost = np.hypot(*(candidates - preferred).T)
        if previous is not None:
            cost = cost + smoothing * np.hypot(*(candidates - previous).T)
        return int(np.argmin(np.where(admissible, cost, np.inf))), int(admissible.sum())
    return int(np.argmax(clearance)), 0


def numpy_project(f, xy):
    """PathFollower's projection in numpy: (segment, progress)."""
    end = max(int(np.searchsorted(f._arc, f.progress + 2.0 * f.lookahead, side="right")), f.segment + 1)
    end = min(end, len(f.path) - 1)
    a, b = f.path[f.segment:end], f.path[f.segment + 1:end + 1]
    d = b - a
    L2 = (d ** 2).sum(axis=1)
    t = np.clip(((xy - a) * d).sum(axis=1) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    foot = a + t[:, None] * d
    k = int(np.argmin(((foot - xy) ** 2).sum(axis=1)))
    s = f._arc[f.segment + k] + t[k] * math.sqrt(L2[k])
    return (f.segment + k, float(s)) if s >= f.progress else (f.segment, f.progress)


def numpy_point_at(f, s):
    s = min(max(s, 0.0), f._arc[-1])
    k = min(int(np.searchsorted(f._arc, s, side="right")) - 1, len(f.path) - 2)
    L = f._arc[k + 1] - f._arc[k]
    t = 0.0 if L <= 0 else (s - f._arc[k]) / L
    return f.path[k] + t * (f.path[k + 1] - f.path[k])


def numpy_repulsion(xy, obstacles, quad_radius, rho0, eta):
    repulse = np.zeros(2)
    probes = xy + np.array([[_EPS, 0.0], [-_EPS, 0.0], [0.0, _EPS], [0.0, -_EPS]])
    for o in obstacles:
        rho = float(o.distance(xy)) - quad_radius
        if rho > rho0:
            continue
        dd = o.distance(probes)
        normal = np.array([dd[0] - dd[1], dd[2] - dd[3]]) / (2 * _EPS)
        rho = max(rho, _MIN_RHO)
        repulse += eta * (1.0 / rho - 1.0 / rho0) / rho ** 2 * normal
    return repulse


# -- vo ------------------------------------------------------------------------------------------------

def test_horizon_clearance_is_numpys_float_walked_or_not():
    rng = np.random.default_rng(0)
    for trial in range(300):
        o = _obstacle(rng, moving=trial % 3 != 0)
        speed = float(rng.uniform(0.2, 3.0))
        horizon = float(rng.choice([0.5, 2.0, rng.uniform(0.01, 5.0)]))
        xy = o.position + rng.normal(0, 1.5, 2) if trial % 4 else rng.uniform(0, 10, 2)
        if trial % 10 == 0:                     # at the centre
            xy = np.array(o.position, dtype=float)
        cand = _candidates(rng, speed)
        want = numpy_horizon_clearance(xy, cand, o, horizon, speed)
        term = _vo_term(o, horizon, speed)
        for module in (local, slow) if trial % 5 == 0 else (local,):
            for walk in (True, False):
                got = np.empty(len(cand))
                module.horizon_clearance(float(xy[0]), float(xy[1]), cand, term, got, walk)
                assert np.array_equal(got, want), (trial, module, walk, np.abs(got - want).max())


def test_clearance_of_non_finite_and_far_inputs():
    """NaN propagates as numpy's min does; coordinates far beyond any arena take every sample."""
    rng = np.random.default_rng(10)
    for position in ((np.nan, 2.0), (1e120, 3.0), (4.0, -1e150)):
        for shape in ("cylinder", "box"):
            o = ObstacleState("o", shape, np.array(position), np.array([0.3, -0.2]), radius=0.4,
                              half_size=(0.3, 0.5), yaw=0.4, moving=True)
            cand = _candidates(rng, 1.0)
            with np.errstate(invalid="ignore", over="ignore"):
                want = numpy_horizon_clearance(np.array([1.0, 1.0]), cand, o, 2.0, 1.0)
            term = _vo_term(o, 2.0, 1.0)
            for module in (local, slow):
                got = np.empty(len(cand))
                module.horizon_clearance(1.0, 1.0, cand, term, got, True)
                assert np.array_equal(got, want, equal_nan=True)
                clearance = np.empty(len(cand))
                module.vo_select(1.0, 1.0, cand, term[None], clearance, 0.0, 0.0, False, 0.0, 0.0, 0.5)
                assert np.array_equal(clearance, want, equal_nan=True)


def test_samples_match_linspace():
    for relative, horizon in ((1.0, 2.0), (2.7, 0.5), (0.3, 7.3), (4.9, 30.0)):
        n, step = _samples(relative, horizon)
        assert n >= 2 and step == relative * horizon / (n - 1)
        t = np.linspace(0.0, horizon, n)
        assert all(slow._sample_time(horizon, n, horizon / (n - 1), i) == t[i] for i in range(n))


def test_vo_select_is_numpys_choice_compiled_and_interpreted():
    """Many terms (moving and static, one or two subtracted), every candidate: the clearance is numpy's
    minimum over the terms, the choice numpy's argmin / argmax."""
    rng = np.random.default_rng(2)
    for trial in range(150):
        speed = float(rng.uniform(0.5, 2.5))
        xy = rng.uniform(1, 9, 2)
        cand = _candidates(rng, speed)
        obstacles = [_obstacle(rng, moving=bool(rng.random() < 0.6)) for _ in range(int(rng.integers(0, 8)))]
        want = np.full(len(cand), np.inf)
        terms = []
        for o in obstacles:
            horizon, sub1 = (2.0, 0.32) if o.moving else (float(rng.choice([0.0, 0.5, 1.5])), 0.17)
            sub2 = None if o.moving else 0.05
            c = numpy_horizon_clearance(xy, cand, o, horizon, speed) - sub1
            want = np.minimum(want, c if sub2 is None else c - sub2)
            terms.append(_vo_term(o, horizon, speed, sub1, sub2))
        terms = np.array(terms).reshape(-1, local.TERM_WIDTH)
        preferred = cand[0]
        previous = None if trial % 3 == 0 else rng.uniform(-speed, speed, 2)
        smoothing = float(rng.choice([0.0, 0.5, 3.0]))
        choice = numpy_choice(cand, want, preferred, previous, smoothing)
        q = (0.0, 0.0) if previous is None else tuple(map(float, previous))
        for module in (local, slow) if trial % 5 == 0 else (local,):
            clearance = np.empty(len(cand))
            got = module.vo_select(float(xy[0]), float(xy[1]), cand, terms, clearance, float(preferred[0]),
                                   float(preferred[1]), previous is not None, *q, smoothing)
            assert np.array_equal(clearance, want), trial
            assert tuple(got) == choice, trial


def _observation(rng, n_moving, n_static, xy=None):
    obstacles = tuple(_obstacle(rng, moving=False) for _ in range(n_static)) + tuple(
        _obstacle(rng) for _ in range(n_moving))
    xy = rng.uniform(1, 9, 2) if xy is None else xy
    return Observation(time=0.0, position=np.array([xy[0], xy[1], 1.0]), velocity=np.zeros(3), yaw=0.0,
                       goal=np.array([9.5, 9.5]), goal_tolerance=0.2, arena=(10.0, 10.0), altitude=1.0,
                       quad_radius=0.17, obstacles=obstacles)


def test_vo_planner_with_interpreted_kernels_is_the_same(monkeypatch):
    """The planner's choice, admissible count and clearance, tick after tick, with the compiled kernels and
    with the interpreted ones."""
    import quadplan.planners.follower as follower_module
    import quadplan.planners.vo as vo_module

    rng = np.random.default_rng(2)
    for trial in range(25):
        kw = dict(speed=float(rng.uniform(0.5, 2.5)), smoothing=float(rng.choice([0.0, 0.5, 3.0])),
                  margin=float(rng.uniform(0.0, 0.4)), static_horizon=float(rng.choice([0.0, 0.5, 1.5])))
        runs = []
        seed = int(rng.integers(1 << 30))
        for module in (local, slow):
            monkeypatch.setattr(vo_module, "local", module)
            monkeypatch.setattr(follower_module, "local", module)
            r = np.random.default_rng(seed)
            planner = VelocityObstacle(**kw)
            out, xy = [], None
            for _tick in range(6):
                obs = _observation(r, int(r.integers(0, 6)), int(r.integers(0, 3)), xy)
                try:
                    sp = planner.plan(obs)
                except Exception as e:          # no path on the static map: both must say so
                    out.append(type(e).__name__)
                    break
                d = planner.debug()
                out.append((sp.velocity, d["admissible"], d["clearance"]))
                xy = obs.xy + 0.1 * np.asarray(sp.velocity)
            runs.append(out)
        assert runs[0] == runs[1], trial


# -- the path follower ---------------------------------------------------------------------------------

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


def test_follower_is_numpys_compiled_and_interpreted():
    rng = np.random.default_rng(3)
    for trial in range(200):
        path = _random_path(rng)
        f = PathFollower(lookahead=float(rng.uniform(0.1, 1.5)))
        f.set_path(path)
        xy = np.array(path[0], dtype=float) + rng.normal(0, 0.3, 2)
        for _tick in range(30):
            want_segment, want_progress = numpy_project(f, xy)
            want_carrot = numpy_point_at(f, want_progress + f.lookahead)
            args = (f.path, f._arc, f.segment, f.progress, f.lookahead, float(xy[0]), float(xy[1]))
            slow_out = slow.follow(*args) if trial % 4 == 0 else None
            sp = f.setpoint(xy, 1.3)
            assert (f.segment, f.progress) == (want_segment, want_progress), trial
            assert np.array_equal(f.carrot, want_carrot), trial
            if slow_out is not None:
                assert tuple(slow_out) == (f.segment, f.progress, *f.carrot), trial
            assert f.distance_to_path(xy) == float(np.hypot(*(xy - numpy_point_at(f, f.progress))))
            xy = xy + 0.08 * np.asarray(sp.velocity) + rng.normal(0, 0.05, 2)
        for s in (-1.0, -0.0, 0.0, f.length, f.length + 1.0, *rng.uniform(0, f.length + 1e-9, 5)):
            want = numpy_point_at(f, float(s))
            assert np.array_equal(f.point_at(float(s)), want)
            assert np.array_equal(slow.follow_point(f.path, f._arc, float(s)), want)


def test_arc_lengths_are_numpys_compiled_and_interpreted():
    """The follower's arc lengths as first written (np.hypot of np.diff, np.cumsum after a 0), exactly."""
    rng = np.random.default_rng(5)
    for _trial in range(300):
        path = np.ascontiguousarray(_random_path(rng), dtype=float).reshape(-1, 2)
        want = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        for module in (local, slow):
            out = np.full(len(path), np.nan)
            module.arc_lengths(path, out)
            assert np.array_equal(out, want)
        f = PathFollower()
        f.set_path(path)
        assert np.array_equal(f._arc, want if len(path) > 1 else [0.0, 0.0]) and f.length == want[-1]


def numpy_project3d(f, p):
    """PathFollower3D's projection as first written, in numpy: (segment, progress)."""
    best, best_s, best_k = math.inf, f.progress, f.segment
    for k in range(f.segment, len(f._len)):
        if f._arc[k] > f.progress + 2.0 * f.lookahead:
            break
        u = 0.0 if f._len[k] == 0.0 else float(np.clip((p - f.path[k]) @ f._legs[k] / f._len[k] ** 2, 0.0, 1.0))
        s = f._arc[k] + u * f._len[k]
        if s < f.progress:
            s, u = f.progress, (f.progress - f._arc[k]) / f._len[k] if f._len[k] else 0.0
        d = float(np.linalg.norm(f.path[k] + u * f._legs[k] - p))
        if d < best:
            best, best_s, best_k = d, s, k
    return best_k, best_s, best


def test_follower3d_is_numpys_compiled_and_interpreted():
    """The 3-D follower's kernels against the numpy it was first written in (to 1e-12 m: numpy's `@` fuses
    multiply-adds, the kernel does not) and interpreted against compiled, exactly; progress never goes back,
    the command keeps to the speed and the climb limit."""
    rng = np.random.default_rng(5)
    for trial in range(200):
        n = int(rng.integers(1, 30))
        path = np.cumsum(np.vstack([rng.uniform(0, 10, 3), rng.integers(-1, 2, (n, 3)) * 0.1]), axis=0) \
            if trial % 2 else rng.uniform(0, 10, (n, 3))
        f = PathFollower3D(lookahead=float(rng.uniform(0.1, 1.5)), climb_max=float(rng.uniform(0.3, 2.0)))
        f.set_path(path)
        p = f.path[0] + rng.normal(0, 0.3, 3)
        for _tick in range(30):
            want_segment, want_progress, want_distance = numpy_project3d(f, p)
            before = f.progress
            args = (f.path, f._legs, f._len, f._arc, f.segment, f.progress, f.lookahead, *map(float, p))
            slow_out = slow.follow3d(*args) if trial % 4 == 0 else None
            sp = f.setpoint(p, 1.3)
            # The same projection, or one as near where two are tied to rounding (a grid path doubling back).
            projected = numpy_point_at3d(f, f.progress)
            assert np.linalg.norm(projected - p) == pytest.approx(want_distance, abs=1e-12), trial
            if (f.segment, f.progress) != (want_segment, want_progress):
                assert f.progress == pytest.approx(want_progress, abs=1e-12) or abs(
                    np.linalg.norm(numpy_point_at3d(f, want_progress) - p) - want_distance) < 1e-12, trial
            assert f.progress >= before
            if slow_out is not None:
                assert tuple(slow_out[:2]) == (f.segment, f.progress), trial
            v = np.asarray(sp.velocity)
            assert abs(v[2]) <= f.climb_max + 1e-12 and np.linalg.norm(v) <= 1.3 + 1e-12
            p = p + 0.08 * v + rng.normal(0, 0.05, 3)
        for s in (-1.0, 0.0, float(f._arc[-1]), float(f._arc[-1]) + 1.0, *rng.uniform(0, f._arc[-1] + 1e-9, 5)):
            got = f.point_at(float(s))
            assert np.array_equal(np.array(slow.follow_point3d(f.path, f._legs, f._len, f._arc, float(s))), got)
            assert np.array_equal(got, numpy_point_at3d(f, s))


def numpy_point_at3d(f, s):
    s = min(max(float(s), 0.0), float(f._arc[-1]))
    k = min(int(np.searchsorted(f._arc, s, side="right")) - 1, len(f._len) - 1)
    return f.path[k].copy() if f._len[k] == 0.0 else f.path[k] + (s - f._arc[k]) / f._len[k] * f._legs[k]


# -- apf -------------------------------------------------------------------------------------------------

def _apf_case(obstacles, xy):
    return Observation(time=0.0, position=np.array([xy[0], xy[1], 1.0]), velocity=np.zeros(3), yaw=0.0,
                       goal=np.array([9.5, 9.5]), goal_tolerance=0.2, arena=(10.0, 10.0), altitude=1.0,
                       quad_radius=0.17, obstacles=tuple(obstacles))


def test_apf_repulsion_is_numpys_float():
    """Many obstacles in range, compiled and interpreted, against the loop over `ObstacleState.distance`."""
    rng = np.random.default_rng(9)
    planner = APF(rho0=1.5)
    for trial in range(300):
        obstacles = [_obstacle(rng, moving=bool(rng.random() < 0.3)) for _ in range(12)]
        xy = rng.uniform(2, 8, 2)
        want = numpy_repulsion(xy, obstacles, 0.17, 1.5, planner.eta)
        assert np.array_equal(planner.forces(_apf_case(obstacles, xy))[1], want), trial
        if trial % 5 == 0:
            rows = np.array([(*packing.floats(o.position), *packing.floats(o.velocity), *packing.footprint(o)[1])
                             for o in obstacles])
            got = slow.apf_repulsion(float(xy[0]), float(xy[1]), rows, 0.17, 1.5, planner.eta, _EPS, _MIN_RHO, 2.0)
            assert np.array_equal(np.array(got), want), trial


def test_apf_repulsion_calls_pow():
    """One obstacle in range at a time, many times: Python's `rho ** 2` is libm's pow, which differs from
    rho * rho in about one case in a thousand; the compiled kernel must call pow too."""
    rng = np.random.default_rng(11)
    planner = APF(rho0=1.5)
    xy = np.array([5.0, 5.0])
    for trial in range(12000):
        o = _obstacle(rng, moving=False)
        o = ObstacleState("o", o.shape, xy + rng.uniform(-1.2, 1.2, 2), np.zeros(2), o.radius, o.half_size, o.yaw)
        want = numpy_repulsion(xy, [o], 0.17, 1.5, planner.eta)
        assert np.array_equal(planner.forces(_apf_case([o], xy))[1], want), trial


@pytest.mark.parametrize("planner", ["vo", "apf"])
@pytest.mark.parametrize("scenario", ["swarm:0", "crossing:1", "paper-dynamic", "head-on"])
def test_episodes_with_interpreted_kernels_are_the_same(monkeypatch, planner, scenario):
    """Whole episodes, the planner's kernels compiled against interpreted (the physics compiled in both)."""
    import quadplan.planners.apf as apf_module
    import quadplan.planners.follower as follower_module
    import quadplan.planners.vo as vo_module
    from quadplan.flight.sim import run_episode
    from quadplan.worlds.scenario import load_scenario

    keys = ("status", "sim_time", "time_to_goal", "collisions", "path_length", "min_clearance", "control_effort",
            "planner_ticks", "final_position")
    sc = load_scenario(scenario)
    fast_rec = run_episode(sc, planner, seed=1).record
    for module in (apf_module, follower_module, vo_module):
        monkeypatch.setattr(module, "local", slow)
    slow_rec = run_episode(sc, planner, seed=1).record
    assert {k: fast_rec[k] for k in keys} == {k: slow_rec[k] for k in keys}
