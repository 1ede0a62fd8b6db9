"""D* Lite stays equal to a fresh A* while cells are blocked and freed and the robot moves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadplan.planners.astar import astar
from quadplan.planners.dstar_lite import DStarLite
from quadplan.planners.grid import OccupancyGrid


def check_against_astar(dstar: DStarLite, grid: OccupancyGrid) -> list | None:
    _, expected = astar(grid, dstar.start, dstar.goal)
    path = dstar.path()
    if math.isinf(expected):
        assert math.isinf(dstar.cost) and path is None
        return None
    assert dstar.cost == pytest.approx(expected, abs=1e-9)
    assert path[0] == dstar.start and path[-1] == dstar.goal
    steps = [grid.move_cost(u, v) for u, v in zip(path, path[1:], strict=False)]
    assert sum(steps) * grid.resolution == pytest.approx(expected, abs=1e-9)   # legal moves (finite) of optimal total
    return path


@st.composite
def scenarios(draw):
    """A grid, start and goal, then a sequence of (cells to toggle, steps the robot walks)."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    nx, ny = draw(st.integers(3, 16)), draw(st.integers(3, 16))
    blocked = rng.random((nx, ny)) < draw(st.floats(0.0, 0.4))
    start = (int(rng.integers(nx)), int(rng.integers(ny)))
    goal = (int(rng.integers(nx)), int(rng.integers(ny)))
    blocked[start] = blocked[goal] = False
    changes = []
    for _ in range(draw(st.integers(1, 8))):
        # Toggle a random patch (a footprint arriving or leaving) plus a few scattered cells.
        toggle = np.zeros((nx, ny), dtype=bool)
        i, j = int(rng.integers(nx)), int(rng.integers(ny))
        w = int(rng.integers(0, 3))
        toggle[max(0, i - w):i + w + 1, max(0, j - w):j + w + 1] = rng.random() < 0.7
        toggle |= rng.random((nx, ny)) < draw(st.floats(0.0, 0.15))
        changes.append((toggle, draw(st.integers(0, 4))))
    res = draw(st.sampled_from([0.1, 1.0]))
    return OccupancyGrid((nx * res, ny * res), res, blocked), start, goal, changes


@settings(max_examples=250, deadline=None)
@given(scenarios())
def test_dstar_lite_matches_fresh_astar(case):
    grid, start, goal, changes = case
    dstar = DStarLite(grid, start, goal)
    path = check_against_astar(dstar, grid)
    for toggle, walk in changes:
        # The robot walks along its current path, stopping short of the goal.
        if path is not None:
            start = path[min(walk, len(path) - 2)] if len(path) > 1 else start
        grid = OccupancyGrid(grid.arena, grid.resolution, grid.blocked ^ toggle)
        n = dstar.update(grid, start)
        assert n == int(toggle.sum())
        assert dstar.start == start
        path = check_against_astar(dstar, grid)


def test_freed_cells_reopen_the_short_way():
    # A wall with one gap; closing the gap forces a detour, opening it again restores the short path.
    blocked = np.zeros((20, 20), dtype=bool)
    blocked[10, :] = True
    blocked[10, 10] = False
    grid = OccupancyGrid((20.0, 20.0), 1.0, blocked)
    dstar = DStarLite(grid, (2, 10), (18, 10))
    assert dstar.cost == pytest.approx(16.0)
    closed = grid.copy()
    closed.blocked[10, 10] = True
    dstar.update(closed, (2, 10))
    assert math.isinf(dstar.cost)
    dstar.update(grid, (3, 10))
    assert dstar.cost == pytest.approx(15.0)
    assert (10, 10) in dstar.path()
