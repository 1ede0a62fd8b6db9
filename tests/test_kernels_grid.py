"""The grid kernels (quadplan/kernels/grid.py) compiled against the same source interpreted, to the bit.

Same occupancy from the footprint marking, same line of sight and path checks, and the same paths,
costs and queue sizes from A*, Theta* and D* Lite, on random grids and sequences of changes. The
planners call the module `kernels` they imported; for the interpreted run it is swapped for
`interpreted(kernels)`, so the same planner code runs on both. The marking is also checked against
numpy's distances at every sweep sample (the formula of planners/grid.py's docstring).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadplan.kernels import COMPILED, interpreted
from quadplan.kernels import grid as kernels
from quadplan.planners import astar as astar_module
from quadplan.planners import dstar_lite as dstar_module
from quadplan.planners import grid as grid_module
from quadplan.planners.astar import astar
from quadplan.planners.base import ObstacleState
from quadplan.planners.dstar_lite import DStarLite
from quadplan.planners.grid import OccupancyGrid, footprints
from quadplan.planners.thetastar import theta_star

reference = interpreted(kernels)
PLANNER_MODULES = (grid_module, astar_module, dstar_module)


def both(run):
    """run() with the kernels as imported, then with the interpreted ones; both results."""
    fast = run()
    saved = [m.kernels for m in PLANNER_MODULES]
    try:
        for m in PLANNER_MODULES:
            m.kernels = reference
        slow = run()
    finally:
        for m, k in zip(PLANNER_MODULES, saved, strict=True):
            m.kernels = k
    return fast, slow


def test_the_kernels_are_compiled_and_the_reference_is_not():
    assert reference is not kernels and reference.grid_search is not kernels.grid_search
    assert not hasattr(reference.grid_search, "py_func")
    assert hasattr(kernels.grid_search, "py_func") == COMPILED
    assert round(math.sqrt(2.0) * 2**30) / 2**30 == kernels.SQRT2


# -- footprint marking -----------------------------------------------------------------------------


@st.composite
def moving_obstacles(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    arena = (float(rng.uniform(1, 8)), float(rng.uniform(1, 8)))
    obstacles = []
    for k in range(draw(st.integers(1, 6))):
        pos = rng.uniform([-1, -1], [arena[0] + 1, arena[1] + 1])
        vel = rng.normal(size=2) * draw(st.sampled_from([0.0, 0.3, 1.0, 3.0]))
        if rng.random() < 0.5:
            obstacles.append(ObstacleState(f"c{k}", "cylinder", pos, vel, radius=float(rng.uniform(0.0, 1.0)),
                                           moving=True))
        else:
            obstacles.append(ObstacleState(f"b{k}", "box", pos, vel, half_size=tuple(rng.uniform(0.0, 1.0, 2)),
                                           yaw=float(rng.uniform(-math.pi, math.pi)), moving=True))
    res = draw(st.sampled_from([0.05, 0.1, 0.25, 0.3]))
    inflation = draw(st.floats(0.0, 0.6))
    horizon = draw(st.sampled_from([0.0, 0.3, 1.0, 2.5]))
    return arena, obstacles, res, inflation, horizon


def numpy_marking(arena, obstacles, res, inflation, horizon) -> np.ndarray:
    """Every sample of every sweep, numpy's signed distance at every cell centre in its window."""
    grid = OccupancyGrid(arena, res)
    cx, cy = (np.arange(grid.shape[0]) + 0.5) * res, (np.arange(grid.shape[1]) + 0.5) * res
    for o in obstacles:
        centres = [np.asarray(o.position, dtype=float)]
        speed = float(np.hypot(*o.velocity))
        if horizon > 0 and speed > 0:
            n = math.ceil(speed * horizon / (0.5 * res))
            velocity = np.asarray(o.velocity, dtype=float)
            centres += [centres[0] + t * velocity for t in np.linspace(0.0, horizon, n + 1)[1:]]
        reach = o.bounding_radius + inflation
        for c in centres:
            i0, i1 = np.searchsorted(cx, c[0] - reach), np.searchsorted(cx, c[0] + reach, side="right")
            j0, j1 = np.searchsorted(cy, c[1] - reach), np.searchsorted(cy, c[1] + reach, side="right")
            points = np.stack(np.meshgrid(cx[i0:i1], cy[j0:j1], indexing="ij"), axis=-1)
            grid.blocked[i0:i1, j0:j1] |= o.distance(points, position=c) < inflation
    return grid.blocked


@settings(max_examples=200, deadline=None)
@given(moving_obstacles())
def test_marking_is_the_same(case):
    arena, obstacles, res, inflation, horizon = case

    def run():
        grid = OccupancyGrid(arena, res)
        for o in obstacles:
            grid.mark(o, inflation, horizon)
        return grid.blocked

    fast, slow = both(run)
    np.testing.assert_array_equal(fast, slow)
    np.testing.assert_array_equal(fast, numpy_marking(arena, obstacles, res, inflation, horizon))


@settings(max_examples=100, deadline=None)
@given(moving_obstacles())
def test_moving_footprints_are_the_rows_of_each_mover(case):
    """The movers' rows from their state arrays and kept columns equal `footprints` row by row, tick after
    tick as the movers move (positions and velocities handed out as rows of one array, as the simulation
    does, or each its own), and with another inflation or horizon."""
    _, obstacles, _, inflation, horizon = case
    rng = np.random.default_rng(len(obstacles))
    for tick in range(4):
        positions, velocities = rng.uniform(-1, 9, (len(obstacles), 2)), rng.normal(size=(len(obstacles), 2))
        movers = [dataclasses.replace(o, position=positions[k] if tick % 2 else positions[k].copy(),
                                      velocity=velocities[k]) for k, o in enumerate(obstacles)]
        for infl, h in ((inflation, horizon), (inflation + 0.1, horizon), (inflation, horizon + 0.5)):
            np.testing.assert_array_equal(grid_module.moving_footprints(movers, infl, h), footprints(movers, infl, h))
    assert grid_module.moving_footprints([], 0.1, 1.0).shape == (0, kernels.FOOTPRINT)


def test_marking_is_the_same_on_the_rim():
    # Centres on the cell lattice and radii that are whole cells: many cell centres lie exactly (to
    # rounding) on an inflated rim, where the marking falls back to the reference's formula.
    for res in (0.1, 0.25):
        for px, py in [(2.05, 2.05), (2.0, 2.0), (2.05, 2.1)]:
            for vx, vy in [(0.0, 0.0), (0.5, 0.0), (0.0, -0.4), (0.3, 0.4), (-0.6, 0.6)]:
                for radius, inflation in [(0.2, 0.2), (0.3, 0.1), (0.25, 0.0)]:
                    o = ObstacleState("c", "cylinder", np.array([px, py]), np.array([vx, vy]), radius=radius,
                                      moving=True)
                    rows = footprints([o], inflation, 1.0)
                    fast, slow = np.zeros((50, 50), dtype=bool), np.zeros((50, 50), dtype=bool)
                    kernels.mark(fast, res, rows)
                    reference.mark(slow, res, rows)
                    np.testing.assert_array_equal(fast, slow)
                    expected = numpy_marking((50 * res, 50 * res), [o], res, inflation, 1.0)
                    np.testing.assert_array_equal(fast, expected)


@settings(max_examples=200, deadline=None)
@given(moving_obstacles(), st.integers(0, 2**32 - 1))
def test_path_check_without_the_grid(case, seed):
    # Asking the path's cells of the static layer and the footprints = checking the marked grid.
    arena, obstacles, res, inflation, horizon = case
    rng = np.random.default_rng(seed)
    static = OccupancyGrid(arena, res)
    static.blocked |= rng.random(static.shape) < 0.05
    rows = footprints(obstacles, inflation, horizon)
    marked = static.copy()
    marked.mark_all(rows)
    nx, ny = static.shape
    cells = [(int(rng.integers(nx)), int(rng.integers(ny)))]
    for _ in range(int(rng.integers(1, 15))):   # a walk of short and long segments
        reach = int(rng.choice([1, 1, 3, 10]))
        i, j = cells[-1]
        cells.append((int(np.clip(i + rng.integers(-reach, reach + 1), 0, nx - 1)),
                      int(np.clip(j + rng.integers(-reach, reach + 1), 0, ny - 1))))
    array = np.array(cells, dtype=np.int64)
    for first in range(len(cells)):
        expected = any(not marked.line_of_sight(cells[k], cells[k + 1], check_start=k > first)
                       for k in range(first, len(cells) - 1))
        assert kernels.path_blocked_among(static.blocked, res, array, first, rows) == expected
        assert reference.path_blocked_among(static.blocked, res, array, first, rows) == expected


# -- searches and line of sight --------------------------------------------------------------------


@st.composite
def grids(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    nx, ny = draw(st.integers(1, 40)), draw(st.integers(1, 40))
    # Low densities too: open grids are where ties abound.
    blocked = rng.random((nx, ny)) < draw(st.sampled_from([0.0, 0.05, 0.2, 0.35, 0.5]))
    start = (int(rng.integers(nx)), int(rng.integers(ny)))
    goal = (int(rng.integers(nx)), int(rng.integers(ny)))
    if draw(st.booleans()):
        blocked[start] = blocked[goal] = False
    res = draw(st.sampled_from([0.1, 0.25]))
    return OccupancyGrid((nx * res, ny * res), res, blocked), start, goal, rng


@settings(max_examples=200, deadline=None)
@given(grids())
def test_searches_are_the_same(case):
    grid, start, goal, _ = case
    for search in (astar, theta_star):
        fast, slow = both(lambda search=search: search(grid, start, goal))
        assert fast == slow


@settings(max_examples=200, deadline=None)
@given(grids())
def test_line_of_sight_and_nearest_free_are_the_same(case):
    grid, start, _, rng = case
    nx, ny = grid.shape
    cells = [(int(rng.integers(-1, nx + 1)), int(rng.integers(-1, ny + 1))) for _ in range(12)]
    pairs = [(a, b, c) for a, b in zip(cells, cells[1:], strict=False) for c in (True, False)]
    fast, slow = both(lambda: ([grid.line_of_sight(a, b, c) for a, b, c in pairs], grid.nearest_free(start)))
    assert fast == slow
    free = np.argwhere(~grid.blocked)
    if len(free) == 0:
        assert fast[1] is None
    else:
        assert fast[1] == tuple(free[np.argmin(((free - start) ** 2).sum(axis=1))])


def test_world_path_is_the_stacked_centres():
    """The follower's path from the robot through the cells' centres to the goal, as first written in numpy
    (np.vstack of the start, OccupancyGrid.centres and the goal), compiled and interpreted, exactly."""
    rng = np.random.default_rng(11)
    reference = interpreted(kernels)
    for _ in range(200):
        grid = OccupancyGrid((10.0, 8.0), float(rng.choice([0.05, 0.1, 0.13, 0.25])))
        cells = rng.integers(0, 80, (int(rng.integers(0, 30)), 2))
        start, goal = rng.uniform(0, 10, 2), tuple(rng.uniform(0, 10, 2).tolist())
        want = np.vstack([start, grid.centres(cells), np.asarray(goal)])
        assert np.array_equal(grid_module.world_path(grid, start, cells, goal), want)
        assert np.array_equal(grid_module.world_path(grid, start, cells.tolist(), goal), want)
        out = np.empty_like(want)
        reference.world_path(cells, grid.resolution, *start.tolist(), *goal, out)
        assert np.array_equal(out, want)


def test_euclid_is_the_correctly_rounded_distance():
    d = np.arange(2000)
    for dx in range(0, 2000, 7):
        expected = np.sqrt(float(dx * dx) + (d * d).astype(float))
        assert [kernels.euclid(0, 0, dx, int(dy)) for dy in d[::13]] == expected[::13].tolist()
        assert [reference.euclid(0, 0, dx, int(dy)) for dy in d[::13]] == expected[::13].tolist()


@settings(max_examples=150, deadline=None)
@given(grids(), st.integers(1, 8))
def test_dstar_lite_is_the_same(case, n_changes):
    grid, start, goal, rng = case
    nx, ny = grid.shape
    # A footprint arriving or leaving, a few scattered cells, and the robot a few steps on.
    changes = []
    for _ in range(n_changes):
        toggle = rng.random((nx, ny)) < 0.05
        i, j, w = int(rng.integers(nx)), int(rng.integers(ny)), int(rng.integers(0, 3))
        toggle[max(0, i - w):i + w + 1, max(0, j - w):j + w + 1] ^= True
        changes.append((toggle, int(rng.integers(0, 4))))

    def run():
        g, s = grid, start
        dstar = DStarLite(g, s, goal)
        states = [(dstar.path(), dstar.cost, dstar.queue_size, dstar.start)]
        for toggle, walk in changes:
            g = OccupancyGrid(g.arena, g.resolution, g.blocked ^ toggle)
            path = dstar.path()
            if path is not None and len(path) > 1:
                s = path[min(walk, len(path) - 2)]
            n = dstar.update(g, s)
            states.append((n, dstar.path(), dstar.cost, dstar.queue_size, dstar.start))
        return states, dstar.g.tolist(), dstar.rhs.tolist()

    fast, slow = both(run)
    assert fast == slow


# -- whole episodes --------------------------------------------------------------------------------


@pytest.mark.parametrize("planner", ["astar", "thetastar", "dstar-lite"])
def test_episode_on_a_swarm_is_the_same(planner):
    from quadplan.flight.sim import run_episode
    from quadplan.worlds.scenario import load_scenario

    def record():
        rec = run_episode(load_scenario("swarm:0"), planner, seed=0, config=None).record
        return {k: rec[k] for k in ("status", "sim_time", "time_to_goal", "collisions", "path_length",
                                    "min_clearance", "control_effort", "planner_ticks")}

    fast, slow = both(record)
    assert fast == slow
