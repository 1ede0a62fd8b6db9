"""optimal_length: exact against closed forms, never below the straight line, paths really clear."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.sparse import coo_array
from scipy.sparse.csgraph import dijkstra

from quadplan.flight.airframe import QUAD_RADIUS as R
from quadplan.worlds.families import generate
from quadplan.worlds.optimal import optimal_length, optimal_path
from quadplan.worlds.scenario import Obstacle, Scenario, load_scenario

TOL = 1e-6   # m: the method is exact; this only absorbs floating point


def world(obstacles, start=(1.0, 5.0), goal=(9.0, 5.0), arena=(10.0, 10.0)) -> Scenario:
    return Scenario("t", "", 60.0, 1.0, arena, start, 0.0, goal, 0.3, tuple(obstacles))


def pillar(x, y, r, name="p") -> Obstacle:
    return Obstacle(name, "cylinder", (x, y), radius=r)


def box(x, y, sx, sy, yaw=0.0, name="b") -> Obstacle:
    return Obstacle(name, "box", (x, y), size=(sx, sy), yaw=yaw)


def wrap_one_circle(p, q, c, rho, upper=True) -> float:
    """Closed form: the path from p (left) to q (right) around one disc (c, rho), over or under it."""
    p, q, c = map(np.asarray, (p, q, c))
    dp, dq = np.hypot(*(p - c)), np.hypot(*(q - c))
    bp, bq = math.atan2(*(p - c)[::-1]), math.atan2(*(q - c)[::-1])
    # Each tangent point is the end's direction from the centre turned by acos(rho / d) to the side.
    turn = 1.0 if upper else -1.0
    tp, tq = bp - turn * math.acos(rho / dp), bq + turn * math.acos(rho / dq)
    sweep = (tp - tq) % (2 * math.pi) if upper else (tq - tp) % (2 * math.pi)
    return math.sqrt(dp**2 - rho**2) + math.sqrt(dq**2 - rho**2) + rho * sweep


def test_empty_arena_is_the_straight_line():
    s = load_scenario("empty")
    assert optimal_length(s) == pytest.approx(math.dist(s.start, s.goal), abs=1e-12)
    s = world([pillar(5.0, 9.0, 0.5)], start=(0.0, 0.0), goal=(10.0, 3.0))
    assert optimal_length(s) == math.dist(s.start, s.goal)
    assert optimal_length(world([], start=(2.0, 2.0), goal=(2.0, 2.0))) == 0.0


@pytest.mark.parametrize(("start", "goal"), [((1.0, 5.0), (9.0, 5.0)), ((2.0, 5.0), (9.5, 5.0)),
                                              ((0.0, 5.0), (6.5, 5.0))])
@pytest.mark.parametrize("inflate", [R, 0.0, 0.5])
def test_single_disc_on_the_line_is_the_tangent_arc_tangent_length(start, goal, inflate):
    r = 0.5
    s = world([pillar(5.0, 5.0, r)], start=start, goal=goal)
    rho = r + inflate
    d1, d2 = 5.0 - start[0], goal[0] - 5.0
    analytic = (math.sqrt(d1**2 - rho**2) + math.sqrt(d2**2 - rho**2)
                + rho * (math.pi - math.acos(rho / d1) - math.acos(rho / d2)))
    assert optimal_length(s, inflate) == pytest.approx(analytic, abs=TOL)
    assert analytic > math.dist(start, goal)


def test_the_arena_wall_forces_the_longer_way_round():
    # The disc's centre is above the line, so the short way is underneath, but the disc reaches past
    # the floor y = 0: the path must go over the top.
    c, r = (5.0, 0.7), 1.0
    s = world([pillar(*c, r)], start=(1.0, 0.5), goal=(9.0, 0.5))
    over = wrap_one_circle(s.start, s.goal, c, r + R, upper=True)
    assert optimal_length(s) == pytest.approx(over, abs=TOL)
    # The same layout lifted 10 m up a taller arena goes underneath, which is shorter.
    lifted = world([pillar(5.0, 10.7, r)], start=(1.0, 10.5), goal=(9.0, 10.5), arena=(10.0, 20.0))
    under = wrap_one_circle((1.0, 10.5), (9.0, 10.5), (5.0, 10.7), r + R, upper=False)
    assert optimal_length(lifted) == pytest.approx(under, abs=TOL)
    assert under < over - 0.05


def _box_wrap(start, goal, centre, hx, hy, inflate):
    """Closed form around an axis-aligned box centred on the line y = start y, passing over it."""
    c1 = np.array([centre[0] - hx, centre[1] + hy])     # the top corners carry the path
    d = np.hypot(*(c1 - start))
    alpha = math.atan2(c1[1] - start[1], c1[0] - start[0]) + math.asin(inflate / d)
    return 2 * (math.sqrt(d**2 - inflate**2) + inflate * alpha) + 2 * hx


@pytest.mark.parametrize("yaw", [0.0, 0.3, -1.1, math.pi / 2 + 0.2])
@pytest.mark.parametrize("inflate", [R, 0.0])
def test_single_box_wraps_its_rounded_corners(yaw, inflate):
    # Symmetric: a box of half sizes (0.6, 0.4) centred between start and goal, everything rotated by yaw
    # about the field centre.
    centre = np.array([5.0, 5.0])
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    start, goal = centre + rot @ [-4.0, 0.0], centre + rot @ [4.0, 0.0]
    s = world([box(5.0, 5.0, 1.2, 0.8, yaw=yaw)], start=tuple(start), goal=tuple(goal))
    expected = _box_wrap(np.array([1.0, 5.0]), None, (5.0, 5.0), 0.6, 0.4, inflate)
    assert optimal_length(s, inflate) == pytest.approx(expected, abs=TOL)


def test_wall_gap_detours_through_the_gap():
    s = load_scenario("wall-gap")
    straight = math.dist(s.start, s.goal)
    # Through the gap, over the south wall's top corners (4.8, 7) and (5.2, 7).
    expected = _box_wrap(np.array([1.0, 5.0]), None, (5.0, 5.0), 0.2, 2.0, R)
    assert optimal_length(s) == pytest.approx(expected, abs=TOL)
    assert optimal_length(s) > straight + 1.0


def test_closed_gap_means_no_path_and_inflation_matters():
    # A wall across the field with a 0.5 m gap: too narrow for the quad (0.54 m), fine for a thinner one.
    wall = [box(5.0, 2.375, 0.3, 4.75 + 0.01, name="s"), box(5.0, 7.625, 0.3, 4.75 + 0.01, name="n")]
    s = world(wall)
    assert math.isinf(optimal_length(s))
    assert optimal_path(s) is None
    assert math.isfinite(optimal_length(s, inflate=0.2))
    # A pillar spanning the whole height of a narrow arena blocks it entirely.
    assert math.isinf(optimal_length(world([pillar(5.0, 1.5, 1.4)], start=(1, 1.5), goal=(9, 1.5),
                                            arena=(10.0, 3.0))))


def test_start_inside_the_inflation_still_leaves():
    s = world([pillar(1.3, 5.0, 0.2)], start=(1.0, 5.0), goal=(9.0, 5.0))   # 0.1 m from the surface
    length = optimal_length(s)
    assert math.isfinite(length) and length >= 8.0


def _clearance(s, pts):
    return np.min([o.distance(pts) for o in s.static_obstacles], axis=0)


def _densify(path, step=0.01):
    return np.concatenate([np.linspace(a, b, max(2, math.ceil(np.hypot(*(b - a)) / step) + 1))
                           for a, b in zip(path[:-1], path[1:], strict=True)])


SAMPLES = [(f, seed) for f in ("sparse", "dense", "trap", "corridor") for seed in range(12)] + \
          [("paper-static", None), ("slalom", None), ("u-trap", None), ("wall-gap", None)]


def _load(family, seed):
    return load_scenario(family) if seed is None else generate(family, seed)


@pytest.mark.parametrize(("family", "seed"), SAMPLES)
def test_path_is_clear_inside_the_arena_and_as_long_as_claimed(family, seed):
    s = _load(family, seed)
    length, path = optimal_length(s), optimal_path(s)
    np.testing.assert_allclose(path[0], s.start)
    np.testing.assert_allclose(path[-1], s.goal)
    dense = _densify(path)
    assert np.min(_clearance(s, dense)) >= R - 1e-6
    assert np.all(dense >= -1e-9) and np.all(dense <= np.array(s.arena) + 1e-9)
    polyline = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
    assert length - 1e-9 <= polyline <= length * (1 + 2e-4)      # polygons around the arcs
    assert length >= math.dist(s.start, s.goal) - 1e-12


def _grid_length(s, margin, h=0.05):
    """An independent estimate: Dijkstra over a 16-connected grid of cell centres with clearance above
    R + margin, from the grid point nearest the start to the one nearest the goal."""
    nx, ny = round(s.arena[0] / h) + 1, round(s.arena[1] / h) + 1
    gx, gy = np.meshgrid(np.arange(nx) * h, np.arange(ny) * h, indexing="ij")
    free = (_clearance(s, np.stack([gx, gy], -1)) > R + margin)
    index = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, weights = [], [], []
    for dx, dy in [(1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2)]:
        xs = slice(max(0, -dx), nx - max(0, dx))
        ys = slice(max(0, -dy), ny - max(0, dy))
        xt = slice(max(0, -dx) + dx, nx - max(0, dx) + dx)
        yt = slice(max(0, -dy) + dy, ny - max(0, dy) + dy)
        ok = free[xs, ys] & free[xt, yt]
        if abs(dx) + abs(dy) == 3:     # a knight's move also needs the cell it passes over
            xm = slice(max(0, -dx) + int(np.sign(dx)), nx - max(0, dx) + int(np.sign(dx)))
            ym = slice(max(0, -dy) + int(np.sign(dy)), ny - max(0, dy) + int(np.sign(dy)))
            ok &= free[xm, ym]
        rows.append(index[xs, ys][ok])
        cols.append(index[xt, yt][ok])
        weights.append(np.full(int(ok.sum()), h * math.hypot(dx, dy)))
    graph = coo_array((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(nx * ny, nx * ny)).tocsr()
    a = index[round(s.start[0] / h), round(s.start[1] / h)]
    b = index[round(s.goal[0] / h), round(s.goal[1] / h)]
    return float(dijkstra(graph, directed=False, indices=a)[b])


@pytest.mark.parametrize(("family", "seed"), [("sparse", 1), ("dense", 2), ("dense", 5), ("trap", 3),
                                              ("corridor", 4)])
def test_agrees_with_an_independent_grid_search(family, seed):
    s = generate(family, seed)
    length = optimal_length(s)
    # A grid path with extra clearance is feasible, so never shorter (up to the snap of its ends, < h).
    conservative = _grid_length(s, margin=0.05)
    assert math.isfinite(conservative) and length <= conservative + 0.1
    # A grid that may cut the inflation by 5 cm is never much longer than the optimum: a 16-connected
    # grid overestimates straight runs by < 2.7 %.
    optimistic = _grid_length(s, margin=-0.05)
    assert optimistic <= length * 1.03 + 0.1


def test_never_shorter_than_the_straight_line():
    for family in ("sparse", "dense", "crossing", "trap", "corridor", "swarm"):
        for seed in range(30):
            s = generate(family, seed)
            assert optimal_length(s) >= math.dist(s.start, s.goal) - 1e-12
            assert optimal_length(s, inflate=0.5) >= optimal_length(s, inflate=0.1) - 1e-9


def test_fast_enough_for_every_episode():
    s = generate("dense", 0)
    t = time.perf_counter()
    for _ in range(5):
        optimal_length(s)
    assert (time.perf_counter() - t) / 5 < 0.1
