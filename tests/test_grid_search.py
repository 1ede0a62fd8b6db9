"""Occupancy grid, line of sight, A* and Theta* against independent references.

The searches are the kernels of quadplan/kernels/grid.py under this process's backend (compiled, or
interpreted with QUADPLAN_BACKEND=python); tests/test_kernels_grid.py checks that both agree.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from quadplan.planners.astar import astar
from quadplan.planners.base import Observation, ObstacleState
from quadplan.planners.grid import OccupancyGrid
from quadplan.planners.thetastar import theta_star
from quadplan.worlds.geometry import footprint_distance

# -- independent references ------------------------------------------------------------------------


def reference_costs(blocked: np.ndarray, goal, resolution: float) -> np.ndarray:
    """Exhaustive Dijkstra from `goal` on the 8-connected grid without corner cutting, built from
    whole-array edge masks (not from OccupancyGrid.neighbours). Returns costs (nx, ny), inf = unreachable."""
    nx, ny = blocked.shape
    free = ~blocked
    index = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, costs = [], [], []
    for di, dj in [(1, 0), (0, 1), (1, 1), (1, -1)]:     # each undirected edge once
        i0, i1 = max(0, -di), nx - max(0, di)
        j0, j1 = max(0, -dj), ny - max(0, dj)
        a = (slice(i0, i1), slice(j0, j1))
        b = (slice(i0 + di, i1 + di), slice(j0 + dj, j1 + dj))
        ok = free[a] & free[b]
        if di and dj:
            ok &= free[i0 + di:i1 + di, j0:j1] & free[i0:i1, j0 + dj:j1 + dj]
        rows.append(index[a][ok])
        cols.append(index[b][ok])
        costs.append(np.full(ok.sum(), math.hypot(di, dj) * resolution))
    r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(costs)
    graph = coo_matrix((w, (r, c)), shape=(nx * ny, nx * ny)).tocsr()
    dist = dijkstra(graph, directed=False, indices=index[goal])
    return dist.reshape(nx, ny)


def touched_cells_free(blocked: np.ndarray, a, b) -> bool:
    """Whether every cell whose closed square meets the segment between the centres of a and b is
    free, by a separating-axis test of the segment against each cell's square (in cell units)."""
    p, q = np.asarray(a) + 0.5, np.asarray(b) + 0.5
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    ii, jj = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
    corners = np.stack([np.stack([ii + dx, jj + dy], -1) for dx in (0, 1) for dy in (0, 1)], -2)
    d = q - p
    side = d[0] * (corners[..., 1] - p[1]) - d[1] * (corners[..., 0] - p[0])
    meets = (side.min(-1) <= 1e-12) & (side.max(-1) >= -1e-12)   # the line meets the closed square
    return not np.any(blocked[ii[meets], jj[meets]])


@st.composite
def random_grids(draw):
    nx, ny = draw(st.integers(2, 18)), draw(st.integers(2, 18))
    density = draw(st.floats(0.0, 0.45))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    blocked = rng.random((nx, ny)) < density
    start = (int(rng.integers(nx)), int(rng.integers(ny)))
    goal = (int(rng.integers(nx)), int(rng.integers(ny)))
    blocked[start] = blocked[goal] = False
    res = draw(st.sampled_from([0.1, 0.25, 1.0]))
    return OccupancyGrid((nx * res, ny * res), res, blocked), start, goal


def legal_path(grid: OccupancyGrid, cells) -> bool:
    return all(grid.move_cost(u, v) < math.inf for u, v in zip(cells, cells[1:], strict=False))


# -- A* and Theta* ---------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(case=random_grids())
def test_astar_is_optimal(case):
    grid, start, goal = case
    expected = reference_costs(grid.blocked, goal, grid.resolution)[start]
    cells, cost = astar(grid, start, goal)
    if math.isinf(expected):
        assert cells is None and math.isinf(cost)
        return
    assert cells is not None
    assert cells[0] == start and cells[-1] == goal
    assert legal_path(grid, cells)
    assert cost == pytest.approx(expected, abs=1e-9)
    assert grid.path_cost(cells) == pytest.approx(cost, abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(case=random_grids())
def test_theta_star_never_longer_than_astar_and_segments_visible(case):
    grid, start, goal = case
    a_cells, a_cost = astar(grid, start, goal)
    t_cells, t_cost = theta_star(grid, start, goal)
    assert (a_cells is None) == (t_cells is None)
    if t_cells is None:
        return
    assert t_cells[0] == start and t_cells[-1] == goal
    assert t_cost <= a_cost + 1e-9
    assert t_cost >= math.dist(start, goal) * grid.resolution - 1e-9
    assert grid.path_cost(t_cells) == pytest.approx(t_cost, abs=1e-9)
    for u, v in zip(t_cells, t_cells[1:], strict=False):
        assert touched_cells_free(grid.blocked, u, v)


def test_theta_star_is_straight_on_an_empty_grid():
    grid = OccupancyGrid((5.0, 3.0), 0.1)
    cells, cost = theta_star(grid, (0, 0), (49, 29))
    assert cells == [(0, 0), (49, 29)]
    assert cost == pytest.approx(math.hypot(4.9, 2.9))
    assert astar(grid, (0, 0), (49, 29))[1] > cost + 0.1


def test_blocked_endpoints_are_unreachable():
    blocked = np.zeros((5, 5), dtype=bool)
    blocked[2, 2] = True
    grid = OccupancyGrid((5.0, 5.0), 1.0, blocked)
    for search in (astar, theta_star):
        assert search(grid, (2, 2), (0, 0))[0] is None
        assert search(grid, (0, 0), (2, 2))[0] is None


def test_no_corner_cutting():
    # Two blocked cells touching at a corner: the diagonal between the other two is closed.
    blocked = np.zeros((2, 2), dtype=bool)
    blocked[1, 0] = blocked[0, 1] = True
    grid = OccupancyGrid((2.0, 2.0), 1.0, blocked)
    assert astar(grid, (0, 0), (1, 1))[0] is None
    assert not grid.line_of_sight((0, 0), (1, 1))


# -- line of sight ---------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(random_grids(), st.integers(0, 2**32 - 1))
def test_line_of_sight_matches_the_segment_test(case, seed):
    grid, _, _ = case
    rng = np.random.default_rng(seed)
    for _ in range(20):
        a = (int(rng.integers(grid.shape[0])), int(rng.integers(grid.shape[1])))
        b = (int(rng.integers(grid.shape[0])), int(rng.integers(grid.shape[1])))
        expected = touched_cells_free(grid.blocked, a, b)
        assert grid.line_of_sight(a, b) == expected
        assert grid.line_of_sight(b, a) == expected


# -- the occupancy grid ----------------------------------------------------------------------------


@st.composite
def obstacle_sets(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    arena = (float(rng.uniform(2, 8)), float(rng.uniform(2, 8)))
    obstacles = []
    for k in range(draw(st.integers(1, 5))):
        pos = rng.uniform([-1, -1], [arena[0] + 1, arena[1] + 1])   # some reach over the edge
        vel = rng.normal(size=2) if k % 2 else np.zeros(2)
        if rng.random() < 0.5:
            obstacles.append(ObstacleState(f"o{k}", "cylinder", pos, vel, radius=float(rng.uniform(0.05, 1.0)),
                                           moving=bool(k % 2)))
        else:
            obstacles.append(ObstacleState(f"o{k}", "box", pos, vel,
                                           half_size=tuple(rng.uniform(0.05, 1.0, 2)),
                                           yaw=float(rng.uniform(-math.pi, math.pi)), moving=bool(k % 2)))
    res = draw(st.sampled_from([0.05, 0.1, 0.3]))
    inflation = draw(st.floats(0.0, 0.6))
    return arena, obstacles, res, inflation


@settings(max_examples=150, deadline=None)
@given(obstacle_sets())
def test_cell_blocked_iff_centre_within_inflation(case):
    arena, obstacles, res, inflation = case
    grid = OccupancyGrid.from_obstacles(arena, obstacles, inflation, res)   # no sweep
    nx, ny = grid.shape
    assert nx == math.ceil(arena[0] / res - 1e-9) and ny == math.ceil(arena[1] / res - 1e-9)
    centres = np.stack(np.meshgrid((np.arange(nx) + 0.5) * res, (np.arange(ny) + 0.5) * res,
                                   indexing="ij"), -1)
    d = np.min([footprint_distance(centres, o.shape, o.position, o.radius, o.half_size, o.yaw)
                for o in obstacles], axis=0)
    outside = (centres[..., 0] > arena[0]) | (centres[..., 1] > arena[1])
    np.testing.assert_array_equal(grid.blocked, (d < inflation) | outside)


def test_sweep_covers_the_path_of_a_moving_obstacle():
    o = ObstacleState("m", "cylinder", np.array([2.0, 5.0]), np.array([1.5, 0.0]), radius=0.5, moving=True)
    swept = OccupancyGrid.from_obstacles((10.0, 10.0), [o], 0.4, 0.1, sweep_horizon=2.0)
    now = OccupancyGrid.from_obstacles((10.0, 10.0), [o], 0.4, 0.1)
    assert np.all(swept.blocked >= now.blocked) and swept.blocked.sum() > now.blocked.sum()
    # Blocked along the whole capsule from x = 2 to x = 5, and nothing beyond it.
    c = swept.centres(np.argwhere(np.ones(swept.shape, dtype=bool))).reshape(*swept.shape, 2)
    along = np.clip(c[..., 0], 2.0, 5.0)
    capsule = np.hypot(c[..., 0] - along, c[..., 1] - 5.0) - 0.5
    assert np.all(swept.blocked[capsule < 0.4 - 0.01])
    assert not np.any(swept.blocked[capsule >= 0.4])
    # From an observation: inflation = quad radius + margin; the static layer alone leaves it out.
    obs = Observation(time=0.0, position=np.array([8.0, 8.0, 1.0]), velocity=np.zeros(3), yaw=0.0,
                      goal=np.array([9.0, 9.0]), goal_tolerance=0.3, arena=(10.0, 10.0), altitude=1.0,
                      quad_radius=0.25, obstacles=(o,))
    full = OccupancyGrid.from_observation(obs, resolution=0.1, margin=0.15, sweep_horizon=2.0)
    np.testing.assert_array_equal(full.blocked, swept.blocked)
    assert not OccupancyGrid.from_observation(obs, include_moving=False).blocked.any()


def test_world_cell_conversions_and_nearest_free():
    grid = OccupancyGrid((10.0, 5.0), 0.1)
    assert grid.shape == (100, 50)
    for cell in [(0, 0), (37, 12), (99, 49)]:
        assert grid.cell_of(grid.centre(cell)) == cell
    assert grid.cell_of((10.0, 5.0)) == (99, 49)       # the far edge belongs to the last cell
    assert grid.cell_of((-0.3, 7.0)) == (0, 49)
    o = ObstacleState("c", "cylinder", np.array([5.0, 2.5]), np.zeros(2), radius=0.5)
    grid.mark(o, 0.3)
    inside = grid.cell_of((5.2, 2.5))
    assert not grid.is_free(inside)
    nearest = grid.nearest_free(inside)
    free = np.argwhere(~grid.blocked)
    best = np.min(np.hypot(*(free - np.asarray(inside)).T))
    assert grid.is_free(nearest) and math.dist(nearest, inside) == pytest.approx(best)
    assert grid.nearest_free((1, 1)) == (1, 1)
