"""D* Lite stays equal to a fresh A* while cells are blocked and freed and the robot moves.

Checked against A* and against an oracle written here with its own move set (not the kernels' moves),
so a move dropped from the grid fails.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadplan.planners.astar import astar
from quadplan.planners.dstar_lite import DStarLite
from quadplan.planners.grid import OccupancyGrid

# -- an independent oracle -------------------------------------------------------------------------

# Every king's move, listed here: the 8-connected grid without corner cutting, true sqrt(2) diagonals.
ORACLE_MOVES = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)]


def oracle_step(blocked: np.ndarray, u, v) -> float:
    """Cost of one move u -> v in cells (inf if illegal): both ends free and inside, and a diagonal
    needs both cells beside it free."""
    nx, ny = blocked.shape
    di, dj = v[0] - u[0], v[1] - u[1]
    inside = all(0 <= c[0] < nx and 0 <= c[1] < ny for c in (u, v))
    if (di, dj) not in ORACLE_MOVES or not inside or blocked[u] or blocked[v]:
        return math.inf
    if di and dj and (blocked[u[0] + di, u[1]] or blocked[u[0], u[1] + dj]):
        return math.inf
    return math.hypot(di, dj)


def oracle_cost(blocked: np.ndarray, start, goal) -> float:
    """Dijkstra from start over ORACLE_MOVES, in cells (inf if unreachable)."""
    if blocked[start] or blocked[goal]:
        return math.inf
    dist, queue = {start: 0.0}, [(0.0, start)]
    while queue:
        d, u = heapq.heappop(queue)
        if u == goal:
            return d
        if d > dist[u]:
            continue
        for di, dj in ORACLE_MOVES:
            v = (u[0] + di, u[1] + dj)
            c = oracle_step(blocked, u, v)
            if d + c < dist.get(v, math.inf):
                dist[v] = d + c
                heapq.heappush(queue, (d + c, v))
    return math.inf


def check_against_astar(dstar, grid: OccupancyGrid) -> list | None:
    _, expected = astar(grid, dstar.start, dstar.goal)
    independent = oracle_cost(grid.blocked, dstar.start, dstar.goal) * grid.resolution
    path = dstar.path()
    if math.isinf(independent):
        assert math.isinf(expected) and math.isinf(dstar.cost) and path is None
        return None
    # The grid's diagonal is sqrt(2) to 30 bits: 5e-10 cells per diagonal move apart from the oracle's.
    assert dstar.cost == pytest.approx(independent, rel=1e-8)
    assert dstar.cost == pytest.approx(expected, abs=1e-9)
    assert path[0] == dstar.start and path[-1] == dstar.goal
    steps = [oracle_step(grid.blocked, u, v) for u, v in zip(path, path[1:], strict=False)]
    assert sum(steps) * grid.resolution == pytest.approx(independent, rel=1e-8)   # legal moves, optimal total
    return path


def test_oracle_sees_every_move():
    # An open 3 x 3 grid: each of the 8 neighbours of the centre is one move away, at its own cost.
    blocked = np.zeros((3, 3), dtype=bool)
    for di, dj in ORACLE_MOVES:
        assert oracle_cost(blocked, (1, 1), (1 + di, 1 + dj)) == math.hypot(di, dj)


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
@given(case=scenarios())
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


def test_ties_run_along_the_plateau_as_astar_does():
    """In open space every cell between the start and the goal ties on k1 (about 40 x 20 = 800 here);
    broken towards the larger g, the search expands about the path (k2 = min(g, rhs) expanded 440)."""
    grid = OccupancyGrid((50.0, 50.0), 1.0, np.zeros((50, 50), dtype=bool))
    dstar = DStarLite(grid, (5, 5), (45, 25))
    path = check_against_astar(dstar, grid)
    assert np.isfinite(dstar.g).sum() <= len(path)
