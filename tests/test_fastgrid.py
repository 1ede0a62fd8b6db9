"""The compiled grid planners (quadplan/_fastgrid.c) against the Python reference, to the bit.

Same occupancy from the footprint marking, same line of sight, and the same paths, costs and queue
sizes from A*, Theta* and D* Lite (same tie-breaking), on random grids and whole episodes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("quadplan._fastgrid")

from quadplan.planners import grid as grid_module  # noqa: E402
from quadplan.planners.astar import astar  # noqa: E402
from quadplan.planners.base import ObstacleState  # noqa: E402
from quadplan.planners.dstar_lite import CompiledDStarLite, DStarLite, make_dstar_lite  # noqa: E402
from quadplan.planners.grid import (  # noqa: E402
    COMPILED_MAX_CELLS,
    SQRT2,
    OccupancyGrid,
    compiled_grid,
    footprint_args,
)
from quadplan.planners.thetastar import theta_star  # noqa: E402

fast = compiled_grid(True)


def test_constants_and_selection(monkeypatch):
    assert fast.SQRT2 == SQRT2
    monkeypatch.delenv("QUADPLAN_PURE_PYTHON", raising=False)
    assert compiled_grid() is fast
    assert compiled_grid(shape=(COMPILED_MAX_CELLS + 1, 10)) is None
    assert compiled_grid(False) is None
    monkeypatch.setenv("QUADPLAN_PURE_PYTHON", "1")
    assert compiled_grid() is None
    assert compiled_grid(True) is fast
    grid = OccupancyGrid((2.0, 2.0), 0.1)
    assert isinstance(make_dstar_lite(grid, (0, 0), (5, 5)), DStarLite)
    monkeypatch.delenv("QUADPLAN_PURE_PYTHON")
    assert isinstance(make_dstar_lite(grid, (0, 0), (5, 5)), CompiledDStarLite)


def test_euclid_is_math_hypot_on_every_integer_offset():
    # The compiled Theta* takes sqrt(dx^2 + dy^2), Python math.hypot(dx, dy): equal below the limit.
    d = np.arange(COMPILED_MAX_CELLS)
    for dx in range(COMPILED_MAX_CELLS):
        expected = np.array([math.hypot(dx, dy) for dy in range(COMPILED_MAX_CELLS)])
        np.testing.assert_array_equal(np.sqrt(float(dx * dx) + (d * d).astype(float)), expected)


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


@settings(max_examples=300, deadline=None)
@given(moving_obstacles())
def test_marking_is_the_same(case):
    arena, obstacles, res, inflation, horizon = case
    py, c = OccupancyGrid(arena, res), OccupancyGrid(arena, res)
    for o in obstacles:
        py.mark(o, inflation, horizon, compiled=False)
        c.mark(o, inflation, horizon, compiled=True)
    np.testing.assert_array_equal(c.blocked, py.blocked)


def test_marking_is_the_same_on_the_rim():
    # Centres on the cell lattice and radii that are whole cells: many cell centres lie exactly (to
    # rounding) on an inflated rim, where the compiled marking falls back to the reference's formula.
    for res in (0.1, 0.25):
        for px, py in [(2.05, 2.05), (2.0, 2.0), (2.05, 2.1)]:
            for vx, vy in [(0.0, 0.0), (0.5, 0.0), (0.0, -0.4), (0.3, 0.4), (-0.6, 0.6)]:
                for radius, inflation in [(0.2, 0.2), (0.3, 0.1), (0.25, 0.0)]:
                    o = ObstacleState("c", "cylinder", np.array([px, py]), np.array([vx, vy]), radius=radius,
                                      moving=True)
                    py_grid, c_grid = OccupancyGrid((5.0, 5.0), res), OccupancyGrid((5.0, 5.0), res)
                    py_grid.mark(o, inflation, 1.0, compiled=False)
                    c_grid.mark(o, inflation, 1.0, compiled=True)
                    np.testing.assert_array_equal(c_grid.blocked, py_grid.blocked)


@settings(max_examples=300, deadline=None)
@given(moving_obstacles(), st.integers(0, 2**32 - 1))
def test_path_check_without_the_grid_is_the_same(case, seed):
    # Asking the path's cells of the static layer and the footprints = checking the marked grid.
    arena, obstacles, res, inflation, horizon = case
    rng = np.random.default_rng(seed)
    static = OccupancyGrid(arena, res)
    static.blocked |= rng.random(static.shape) < 0.05
    marked = static.copy()
    for o in obstacles:
        marked.mark(o, inflation, horizon, compiled=False)
    nx, ny = static.shape
    cells = [(int(rng.integers(nx)), int(rng.integers(ny)))]
    for _ in range(int(rng.integers(1, 15))):   # a walk of short and long segments
        reach = int(rng.choice([1, 1, 3, 10]))
        i, j = cells[-1]
        cells.append((int(np.clip(i + rng.integers(-reach, reach + 1), 0, nx - 1)),
                      int(np.clip(j + rng.integers(-reach, reach + 1), 0, ny - 1))))
    footprints = [footprint_args(o, inflation, horizon) for o in obstacles]
    for first in range(len(cells)):
        assert (fast.path_blocked_among(static.blocked, res, cells, first, footprints)
                == fast.path_blocked(marked.blocked, cells, first))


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


@settings(max_examples=400, deadline=None)
@given(grids())
def test_searches_are_the_same(case):
    grid, start, goal, _ = case
    for search in (astar, theta_star):
        cells, cost = search(grid, start, goal, compiled=True)
        assert (cells, cost) == search(grid, start, goal, compiled=False)


@settings(max_examples=200, deadline=None)
@given(grids())
def test_line_of_sight_and_path_check_are_the_same(case):
    grid, _, _, rng = case
    nx, ny = grid.shape
    cells = [(int(rng.integers(-1, nx + 1)), int(rng.integers(-1, ny + 1))) for _ in range(12)]
    for a, b in zip(cells, cells[1:], strict=False):
        for check_start in (True, False):
            assert fast.line_of_sight(grid.blocked, a, b, check_start) == grid.line_of_sight(a, b, check_start)
    for first in range(len(cells)):
        expected = any(not grid.line_of_sight(cells[k], cells[k + 1], check_start=k > first)
                       for k in range(first, len(cells) - 1))
        assert fast.path_blocked(grid.blocked, cells, first) == expected


@settings(max_examples=250, deadline=None)
@given(grids(), st.integers(1, 8))
def test_dstar_lite_is_the_same(case, n_changes):
    grid, start, goal, rng = case
    py, c = DStarLite(grid, start, goal), CompiledDStarLite(grid, start, goal)
    nx, ny = grid.shape
    for k in range(n_changes + 1):
        assert c.path() == py.path()
        assert c.cost == py.cost and c.queue_size == py.queue_size and c.start == py.start
        if k == n_changes:
            break
        # A footprint arriving or leaving, a few scattered cells, and the robot a few steps on.
        toggle = rng.random((nx, ny)) < 0.05
        i, j, w = int(rng.integers(nx)), int(rng.integers(ny)), int(rng.integers(0, 3))
        toggle[max(0, i - w):i + w + 1, max(0, j - w):j + w + 1] ^= True
        grid = OccupancyGrid(grid.arena, grid.resolution, grid.blocked ^ toggle)
        path = py.path()
        if path is not None and len(path) > 1:
            start = path[min(int(rng.integers(0, 4)), len(path) - 2)]
        assert c.update(grid, start) == py.update(grid, start)


# -- whole episodes --------------------------------------------------------------------------------


@pytest.mark.parametrize("planner", ["astar", "thetastar", "dstar-lite"])
def test_episode_on_a_swarm_is_the_same(planner, monkeypatch):
    from quadplan.scenario import load_scenario
    from quadplan.sim import run_episode

    def record(pure: bool) -> dict:
        if pure:
            monkeypatch.setattr(grid_module, "_fastgrid", None)
        else:
            monkeypatch.setattr(grid_module, "_fastgrid", fast)
        rec = run_episode(load_scenario("swarm:0"), planner, seed=0).record
        return {k: rec[k] for k in ("status", "sim_time", "time_to_goal", "collisions", "path_length",
                                    "min_clearance", "control_effort", "planner_ticks")}

    assert record(pure=False) == record(pure=True)


@settings(max_examples=200, deadline=None)
@given(grids())
def test_nearest_free_is_the_same(case):
    grid, start, _, _ = case
    try:
        grid_module._fastgrid = None
        expected = grid.nearest_free(start)
    finally:
        grid_module._fastgrid = fast
    assert grid.nearest_free(start) == expected
