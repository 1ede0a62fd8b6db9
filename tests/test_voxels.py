"""The voxel grid (quadplan/planners/voxels.py) and its kernel: solids inflated anisotropically."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadplan.kernels import interpreted
from quadplan.kernels import voxel as kvoxel
from quadplan.planners.base import ObstacleState
from quadplan.planners.voxels import VoxelGrid, solid_rows
from quadplan.worlds.geometry import solid_distance
from quadplan.worlds.model import Obstacle

H, V = 0.42, 0.19      # the feasibility inflation: QUAD_RADIUS + 0.15, the quad's half-height + 0.15
SIZE = (4.0, 3.0, 2.5)


def random_solids(rng, n):
    out = []
    for k in range(n):
        shape = ("cylinder", "box", "sphere")[k % 3]
        x, y = rng.uniform(0.5, 3.5), rng.uniform(0.5, 2.5)
        if shape == "sphere":
            r = rng.uniform(0.1, 0.5)
            out.append(Obstacle(f"s{k}", shape, (x, y), radius=r, height=2 * r, z=rng.uniform(0.6, 2.0)))
        elif shape == "box":
            out.append(Obstacle(f"b{k}", shape, (x, y), size=tuple(rng.uniform(0.1, 1.2, 2)),
                                yaw=rng.uniform(0, math.pi), height=rng.uniform(0.1, 1.0), z=rng.uniform(0.6, 2.0)))
        else:
            out.append(Obstacle(f"c{k}", shape, (x, y), radius=rng.uniform(0.05, 0.4), height=rng.uniform(0.5, 2.0)))
    return out


def quad_samples(step: float = 0.02):
    """Points covering the quad's inflated cylinder (radius H, half-height V) with covering radius < step."""
    zs = np.linspace(-V, V, int(math.ceil(2 * V / step)) + 1)
    pts = [(0.0, 0.0)]
    for r in np.linspace(step, H, int(math.ceil(H / step))):
        n = int(math.ceil(2 * math.pi * r / step))
        a = np.linspace(0, 2 * math.pi, n, endpoint=False)
        pts += list(zip(r * np.cos(a), r * np.sin(a), strict=True))
    disc = np.array(pts)
    return np.array([(x, y, z) for z in zs for x, y in disc])


def test_the_kernel_compiled_equals_interpreted():
    rng = np.random.default_rng(5)
    rows = solid_rows(random_solids(rng, 12))
    ref = interpreted(kvoxel)
    shape = (40, 30, 25)
    a, b = np.zeros(shape, bool), np.zeros(shape, bool)
    changed = [np.empty(a.size, np.int64) for _ in range(2)]
    counts = [kvoxel.mark(a, np.zeros(3), 0.1, rows, H, V, changed[0]), ref.mark(b, np.zeros(3), 0.1, rows, H, V,
                                                                                changed[1])]
    assert counts[0] == counts[1] == a.sum() and np.array_equal(changed[0][:counts[0]], changed[1][:counts[1]])
    cleared = a.copy()
    kvoxel.unmark(cleared, changed[0], counts[0])
    assert not cleared.any()
    assert a.any() and not a.all()
    assert np.array_equal(a, b)
    kvoxel.mark_slabs(a, np.zeros(3), 0.1, 0.0, 2.5, V)
    ref.mark_slabs(b, np.zeros(3), 0.1, 0.0, 2.5, V)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("seed", range(3))
def test_a_voxel_is_blocked_exactly_when_the_inflated_quad_there_touches_the_solid(seed):
    """Brute force with solid_distance: a free voxel's centre has every point of the quad's inflated
    cylinder outside every solid; a blocked one has a point of it within the sampling's covering radius
    of some solid (solid_distance is 1-Lipschitz)."""
    rng = np.random.default_rng(seed)
    solids = random_solids(rng, 6)
    grid = VoxelGrid.from_obstacles(SIZE, solids, H, V, 0.1)
    samples = quad_samples()
    idx = np.argwhere(np.ones(grid.shape, bool))[rng.choice(np.prod(grid.shape), 600, replace=False)]
    for index in idx:
        c = grid.centre(index)
        if c[2] < V:           # the floor's slab, below
            assert grid.blocked[tuple(index)]
            continue
        pts = c + samples
        d = min(float(np.min(solid_distance(pts, o.shape, o.origin, o.radius, o.half_size, o.yaw, o.half_height)))
                for o in solids)
        if grid.blocked[tuple(index)]:
            assert d <= 0.02 + 1e-9, (index, d)
        else:
            assert d > 0.0, (index, d)


def test_inflation_is_anisotropic():
    """A ball of radius 0.3 at (2, 1.5, 1.2): blocked out to 0.3 + H across and 0.3 + V up, not further."""
    ball = Obstacle("ball", "sphere", (2.0, 1.5), radius=0.3, height=0.6, z=1.2)
    grid = VoxelGrid.from_obstacles(SIZE, [ball], H, V, 0.01)
    assert not grid.free((2.0 + 0.3 + H - 0.01, 1.5, 1.2)) and grid.free((2.0 + 0.3 + H + 0.01, 1.5, 1.2))
    assert not grid.free((2.0, 1.5, 1.2 + 0.3 + V - 0.01)) and grid.free((2.0, 1.5, 1.2 + 0.3 + V + 0.01))
    # Diagonally the bound is the ball grown by the flat cylinder: (H, V) plus 0.3 m at 45°.
    e = 0.3 * math.sqrt(0.5)
    assert not grid.free((2.0 + H + e - 0.02, 1.5, 1.2 + V + e - 0.02))
    assert grid.free((2.0 + H + e + 0.02, 1.5, 1.2 + V + e + 0.02))


def test_obstacle_states_mark_the_same_voxels_as_obstacles():
    rng = np.random.default_rng(9)
    solids = random_solids(rng, 9)
    states = [ObstacleState(o.name, o.shape, np.array(o.position), np.zeros(2), o.radius, o.half_size, o.yaw,
                            o.height, False, o.center_z) for o in solids]
    a = VoxelGrid.from_obstacles(SIZE, solids, H, V)
    b = VoxelGrid.from_obstacles(SIZE, states, H, V)
    assert np.array_equal(a.blocked, b.blocked)


def test_world_and_index_conversions_and_bounds():
    grid = VoxelGrid((4.0, 3.0, 2.5), 0.1, origin=(1.0, -1.0, 0.0))
    assert grid.shape == (40, 30, 25)
    assert grid.index_of((1.05, -0.95, 0.05)) == (0, 0, 0)
    assert grid.index_of((4.99, 1.99, 2.49)) == (39, 29, 24)
    assert np.allclose(grid.centre((3, 4, 5)), (1.35, -0.55, 0.55))
    for index in [(0, 0, 0), (7, 11, 13), (39, 29, 24)]:
        assert grid.index_of(grid.centre(index)) == index
    assert grid.free((2.0, 0.0, 1.0)) and not grid.free((0.9, 0.0, 1.0)) and not grid.free((2.0, 0.0, 2.6))


def test_connectivity_is_26_connected_and_sees_walls_floor_and_ceiling():
    size = (3.0, 1.0, 2.0)
    wall = Obstacle("wall", "box", (1.5, 0.5), size=(0.2, 2.0), height=2.0)
    a, b = (0.5, 0.5, 1.0), (2.5, 0.5, 1.0)
    assert VoxelGrid.from_obstacles(size, [], H, V).connected(a, b)
    assert not VoxelGrid.from_obstacles(size, [wall], H, V).connected(a, b)
    # 0.3 m below the top: over it in an open arena; under a ceiling the gap is less than 2 V.
    low = Obstacle("wall", "box", (1.5, 0.5), size=(0.2, 2.0), height=1.7)
    assert VoxelGrid.from_obstacles(size, [low], H, V).connected(a, b)
    assert not VoxelGrid.from_obstacles(size, [low], H, V, ceiling=True).connected(a, b)
    lower = Obstacle("wall", "box", (1.5, 0.5), size=(0.2, 2.0), height=1.5)   # a 0.5 m gap > 2 V
    assert VoxelGrid.from_obstacles(size, [lower], H, V, ceiling=True).connected(a, b)
    # Two free voxels touching only at a corner are joined (26-connectivity).
    grid = VoxelGrid((0.3, 0.3, 0.3), 0.1)
    grid.blocked[:] = True
    grid.blocked[0, 0, 0] = grid.blocked[1, 1, 1] = False
    assert grid.connected((0.05, 0.05, 0.05), (0.15, 0.15, 0.15))
    assert not grid.connected((0.05, 0.05, 0.05), (0.25, 0.25, 0.25))
