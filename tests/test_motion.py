"""Obstacle motion follows SPEC §1 at sampled times; velocities are the time derivative."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from quadplan.worlds.motion import min_center_distance, motion_position, motion_velocity, waypoint_path
from quadplan.worlds.scenario import Motion

ORIGIN = (0.0, 0.0)
LEGS = ((3.0, 0.0), (3.0, 4.0))      # 3 m east, then 4 m north; the way back to the origin is 5 m


def at(motion, t, origin=ORIGIN):
    return motion_position(motion, origin, t), motion_velocity(motion, origin, t)


@pytest.mark.parametrize(("t", "pos", "vel"), [
    (0.0, (0, 0), (1, 0)), (1.0, (1, 0), (1, 0)), (4.0, (3, 1), (0, 1)), (6.5, (3, 3.5), (0, 1)),
    (7.0, (3, 4), (0, 0)), (100.0, (3, 4), (0, 0)),
])
def test_once_halts_at_the_last_point(t, pos, vel):
    p, v = at(Motion("waypoints", 1.0, points=LEGS), t)
    np.testing.assert_allclose(p, pos, atol=1e-12)
    np.testing.assert_allclose(v, vel, atol=1e-12)


@pytest.mark.parametrize(("t", "pos", "vel"), [
    (5.0, (3, 2), (0, 1)), (10.0, (1.2, 1.6), (-0.6, -0.8)), (12.0, (0, 0), (1, 0)),
    (13.0, (1, 0), (1, 0)), (24.0 + 5.0, (3, 2), (0, 1)),
])
def test_loop_flies_back_to_the_start_and_repeats(t, pos, vel):
    p, v = at(Motion("waypoints", 1.0, points=LEGS, mode="loop"), t)
    np.testing.assert_allclose(p, pos, atol=1e-12)
    np.testing.assert_allclose(v, vel, atol=1e-12)


@pytest.mark.parametrize(("t", "pos", "vel"), [
    (6.0, (3, 3), (0, 1)), (8.0, (3, 3), (0, -1)), (11.0, (3, 0), (-1, 0)), (12.0, (2, 0), (-1, 0)),
    (14.0, (0, 0), (1, 0)), (15.0, (1, 0), (1, 0)), (7.0, (3, 4), (0, -1)),
])
def test_pingpong_reverses_at_each_end(t, pos, vel):
    p, v = at(Motion("waypoints", 1.0, points=LEGS, mode="pingpong"), t)
    np.testing.assert_allclose(p, pos, atol=1e-12)
    np.testing.assert_allclose(v, vel, atol=1e-12)


def test_speed_scales_the_timeline():
    slow, fast = Motion("waypoints", 0.5, points=LEGS), Motion("waypoints", 2.0, points=LEGS)
    np.testing.assert_allclose(at(slow, 8.0)[0], at(fast, 2.0)[0])
    np.testing.assert_allclose(at(fast, 1.0)[1], [2.0, 0.0])


def test_start_time_holds_the_obstacle_at_its_position():
    m = Motion("waypoints", 1.0, points=LEGS, start_time=2.0)
    for t in (0.0, 1.0, 1.999):
        p, v = at(m, t, origin=(-1.0, 0.0))
        np.testing.assert_array_equal(p, [-1.0, 0.0])
        np.testing.assert_array_equal(v, [0.0, 0.0])
    p, v = at(m, 3.0, origin=(-1.0, 0.0))         # 1 s of motion: 1 m along the leg to (3, 0)
    np.testing.assert_allclose(p, [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, [1.0, 0.0])


def test_circle_radius_rate_and_direction():
    ccw = Motion("circle", 1.0, center=(0.0, 0.0))
    cw = Motion("circle", -1.0, center=(0.0, 0.0))
    origin = (2.0, 0.0)                           # radius 2: a quarter turn takes pi s at 1 m/s
    np.testing.assert_allclose(at(ccw, math.pi, origin)[0], [0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(at(ccw, math.pi, origin)[1], [-1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(at(cw, math.pi, origin)[0], [0.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(at(cw, math.pi, origin)[1], [-1.0, 0.0], atol=1e-12)
    t = np.linspace(0.0, 20.0, 101)
    p, v = at(Motion("circle", 0.7, center=(1.0, 2.0), start_time=3.0), t, origin=(1.0, 3.5))
    np.testing.assert_allclose(np.hypot(p[:, 0] - 1.0, p[:, 1] - 2.0), 1.5)
    speed = np.hypot(v[:, 0], v[:, 1])
    np.testing.assert_allclose(speed, np.where(t >= 3.0, 0.7, 0.0))
    np.testing.assert_allclose(p[t < 3.0], np.broadcast_to([1.0, 3.5], p[t < 3.0].shape))


def test_vectorised_over_times_of_any_shape():
    m = Motion("waypoints", 1.3, points=LEGS, mode="pingpong", start_time=0.5)
    t = np.linspace(-1.0, 30.0, 12).reshape(3, 4)
    p, v = at(m, t)
    assert p.shape == v.shape == (3, 4, 2)
    for idx in np.ndindex(3, 4):
        np.testing.assert_allclose(p[idx], at(m, float(t[idx]))[0])
        np.testing.assert_allclose(v[idx], at(m, float(t[idx]))[1])
    assert at(m, 2.0)[0].shape == (2,)


point = st.tuples(st.floats(-10, 10), st.floats(-10, 10))


@st.composite
def motions(draw):
    start_time = draw(st.sampled_from([0.0, draw(st.floats(0.0, 5.0))]))
    if draw(st.booleans()):
        points = tuple(draw(st.lists(point, min_size=1, max_size=4)))
        mode = draw(st.sampled_from(["once", "loop", "pingpong"]))
        m = Motion("waypoints", draw(st.floats(0.1, 3.0)), points=points, mode=mode, start_time=start_time)
    else:
        speed = draw(st.floats(0.1, 3.0)) * draw(st.sampled_from([-1.0, 1.0]))
        m = Motion("circle", speed, center=draw(point), start_time=start_time)
    return m, draw(point)


def _not_degenerate(m, origin) -> bool:
    """Validation forbids zero-length paths and zero radii; keep clear of tiny ones too (their corners
    come too fast for a finite difference)."""
    if m.kind == "circle":
        return math.dist(origin, m.center) >= 0.1
    legs = np.diff(waypoint_path(m, origin), axis=0)
    return len(legs) > 0 and bool(np.all(np.hypot(legs[:, 0], legs[:, 1]) >= 0.05))


def _kink_within(m, origin, t0, t1) -> bool:
    """Does the motion start, turn a corner, turn round or halt at a time in (t0, t1]?"""
    if t0 < m.start_time <= t1:
        return True
    if m.kind == "circle":
        return False
    s0, s1 = (abs(m.speed) * max(t - m.start_time, 0.0) for t in (t0, t1))
    legs = np.diff(waypoint_path(m, origin), axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(legs[:, 0], legs[:, 1]))])
    total = cum[-1]
    if m.mode == "once":
        breaks, period = cum, None
    elif m.mode == "loop":
        breaks, period = cum, total
    else:
        breaks, period = np.concatenate([cum, 2 * total - cum]), 2 * total
    if period is not None:
        n = math.floor(s0 / period)
        breaks = np.concatenate([breaks + n * period, breaks + (n + 1) * period])
    return bool(np.any((breaks > s0) & (breaks <= s1)))


@settings(max_examples=150, deadline=None)
@given(motions(), st.floats(0.0, 40.0))
def test_velocity_is_the_derivative_of_position(case, t):
    m, origin = case
    assume(_not_degenerate(m, origin))
    h = 1e-6
    assume(not _kink_within(m, origin, t, t + h))
    p0, v = at(m, t, origin)
    p1 = motion_position(m, origin, t + h)
    # The right derivative, which the forward difference approaches when no corner lies in (t, t + h].
    np.testing.assert_allclose((p1 - p0) / h, v, atol=1e-4 * max(1.0, abs(m.speed)))
    assert np.hypot(*v) == pytest.approx(abs(m.speed)) or np.hypot(*v) == 0.0


@settings(max_examples=100, deadline=None)
@given(motions())
def test_positions_are_continuous_and_stay_on_the_path(case):
    m, origin = case
    assume(_not_degenerate(m, origin))
    t = np.linspace(0.0, 40.0, 4001)
    p = motion_position(m, origin, t)
    steps = np.hypot(*np.diff(p, axis=0).T)
    assert np.all(steps <= abs(m.speed) * 0.01 + 1e-9)            # never faster than `speed`
    # min_center_distance is a true lower bound of the distance to any point, and attained.
    for q in [(0.0, 0.0), (3.0, -2.0)]:
        sampled = np.min(np.hypot(*(p - q).T))
        bound = min_center_distance(m, origin, q)
        assert bound <= sampled + 1e-9
    if m.kind == "waypoints":
        path = waypoint_path(m, origin)
        np.testing.assert_allclose(path[0], origin)
        # every sampled position lies on the polyline
        a, b = path[:-1], path[1:]
        if len(a):
            ab = b - a
            u = np.clip(np.einsum("nij,ij->ni", p[:, None] - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
            off = p[:, None] - (a + u[..., None] * ab)
            assert np.all(np.min(np.hypot(off[..., 0], off[..., 1]), axis=1) < 1e-9)


def test_min_center_distance_is_attained():
    m = Motion("waypoints", 1.0, points=LEGS, mode="once")
    assert min_center_distance(m, ORIGIN, (5.0, 2.0)) == pytest.approx(2.0)
    assert min_center_distance(m, ORIGIN, (1.0, 1.0)) == pytest.approx(1.0)
    loop = Motion("waypoints", 1.0, points=LEGS, mode="loop")
    assert min_center_distance(loop, ORIGIN, (1.0, 1.0)) == pytest.approx(abs(4 * 1 - 3 * 1) / 5)
    circle = Motion("circle", 1.0, center=(0.0, 0.0))
    assert min_center_distance(circle, (2.0, 0.0), (0.5, 0.0)) == pytest.approx(1.5)
    assert min_center_distance(circle, (2.0, 0.0), (0.0, -3.0)) == pytest.approx(1.0)
