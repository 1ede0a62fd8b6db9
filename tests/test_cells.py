"""Cell decomposition and the FCD / FCDAPF weight maps (quadplan/planners/cells.py)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadplan.kernels import cells as cell_kernels
from quadplan.kernels import interpreted
from quadplan.planners import packing
from quadplan.planners.base import ObstacleState
from quadplan.planners.cells import (
    CLIP,
    FCD_GAINS,
    FCDAPF_GAINS,
    NEIGHBOUR_OFFSETS,
    CellGrid,
    CellMap,
    Gains,
    PaddedPart,
)

R_QUAD = 0.27


def cylinder(x, y, r, moving=False, velocity=(0.0, 0.0), name="c"):
    return ObstacleState(name, "cylinder", np.array([x, y], float), np.array(velocity, float), radius=r,
                         moving=moving)


def box(x, y, sx, sy, yaw=0.0, name="b"):
    return ObstacleState(name, "box", np.array([x, y], float), np.zeros(2), half_size=(sx / 2, sy / 2), yaw=yaw)


PAPER_STATIC = (cylinder(3, 3, 0.5), cylinder(3, 6, 0.5), cylinder(6, 2.5, 0.5), cylinder(6, 7, 0.5))
GRID = CellGrid((10.0, 10.0), 0.1)


# -- the grid -----------------------------------------------------------------------------------

def test_grid_convention():
    assert GRID.shape == (100, 100)
    assert CellGrid((10.0, 6.0), 0.25).shape == (40, 24)
    assert CellGrid((1.0, 1.0), 0.3).shape == (4, 4)          # a partial last cell is a cell
    assert GRID.cell_of((0.0, 0.0)) == (0, 0)
    assert GRID.cell_of((0.05, 0.19)) == (0, 1)
    assert GRID.cell_of((9.0, 10.0)) == (90, 99)              # the far boundary belongs to the last cell
    assert GRID.cell_of((-1.0, 11.0)) == (0, 99)
    assert GRID.centre((0, 0)) == pytest.approx((0.05, 0.05))
    assert GRID.centre((90, 99)) == pytest.approx((9.05, 9.95))
    n = GRID.neighbours((5, 7))
    assert [tuple(c) for c in n] == [(6, 7), (6, 8), (5, 8), (4, 8), (4, 7), (4, 6), (5, 6), (6, 6)]
    # Offsets point at 0°, 45°, …, 315° in order.
    for k, (di, dj) in enumerate(NEIGHBOUR_OFFSETS):
        assert math.atan2(dj, di) % (2 * math.pi) == pytest.approx(k * math.pi / 4)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 10.0), st.floats(0.0, 10.0), st.sampled_from([0.025, 0.05, 0.1, 0.2, 0.3]))
def test_cell_of_contains_the_point(x, y, k):
    grid = CellGrid((10.0, 10.0), k)
    i, j = grid.cell_of((x, y))
    cx, cy = grid.centre((i, j))
    nx, ny = grid.shape
    assert 0 <= i < nx and 0 <= j < ny
    assert abs(x - cx) <= k / 2 + 1e-9 and abs(y - cy) <= k / 2 + 1e-9


# -- the formulas -------------------------------------------------------------------------------

def test_fcd_value_is_goal_distance_plus_inverse_obstacle_distances():
    goal = (9.0, 10.0)
    for distance in ("centre", "surface"):
        cmap = CellMap.fcd(GRID, goal, PAPER_STATIC, distance=distance, quad_radius=R_QUAD)
        for cell in [(10, 10), (25, 25), (45, 60), (80, 95), (0, 99)]:
            x, y = (cell[0] + 0.5) * 0.1, (cell[1] + 0.5) * 0.1
            expected = math.hypot(x - goal[0], y - goal[1])
            for o in PAPER_STATIC:
                r = math.hypot(x - o.position[0], y - o.position[1])
                r = r if distance == "centre" else r - o.radius - R_QUAD
                expected = expected + 1.0 / r if r > 0 else math.inf      # (25, 25) is inside
            assert cmap.value(cell) == pytest.approx(min(expected, CLIP), rel=1e-12)


def test_fcdapf_formula_with_separate_static_and_moving_gains():
    goal = (9.0, 10.0)
    static, mover = cylinder(5, 7, 0.5), cylinder(4, 4, 0.3, moving=True, velocity=(1.0, 0.0))
    gains = Gains(k_a=1.5, k_rs=0.7, k_rd=4.0)
    cmap = CellMap.fcdapf(GRID, goal, (static,), (mover,), gains, distance="surface", quad_radius=R_QUAD)
    x, y = 2.05, 3.05
    expected = (1.5 * math.hypot(x - 9, y - 10) + 0.7 / (math.hypot(x - 5, y - 7) - 0.5 - R_QUAD)
                + 4.0 / (math.hypot(x - 4, y - 4) - 0.3 - R_QUAD))
    assert cmap.value((20, 30)) == pytest.approx(expected, rel=1e-12)


def test_unit_gains_without_movers_make_fcdapf_the_fcd_map():
    for distance in ("centre", "surface"):
        fcd = CellMap.fcd(GRID, (9, 10), PAPER_STATIC, distance=distance).array()
        apf = CellMap.fcdapf(GRID, (9, 10), PAPER_STATIC, (), Gains(1, 1, 1), distance=distance).array()
        assert np.array_equal(fcd, apf)
        default = CellMap.fcdapf(GRID, (9, 10), PAPER_STATIC, (), distance=distance).array()
        same = FCDAPF_GAINS[distance].k_rs == FCD_GAINS.k_rs and FCDAPF_GAINS[distance].k_a == FCD_GAINS.k_a
        assert np.array_equal(fcd, default) == same
    assert not np.array_equal(CellMap.fcd(GRID, (9, 10), PAPER_STATIC).array(),
                              CellMap.fcdapf(GRID, (9, 10), PAPER_STATIC, ()).array())


def test_empty_arena_map_is_the_goal_distance_with_its_minimum_in_the_goal_cell():
    goal = (3.33, 7.77)
    a = CellMap.fcd(GRID, goal, ()).array()
    assert np.unravel_index(np.argmin(a), a.shape) == GRID.cell_of(goal)
    assert a.min() <= 0.1 / math.sqrt(2)
    xs = (np.arange(100) + 0.5) * 0.1
    expected = np.hypot(xs[:, None] - goal[0], xs[None, :] - goal[1])   # [i, j] = [x, y]
    assert np.allclose(a, expected, rtol=0, atol=1e-12)


def test_singularity_and_clip():
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # no division warnings either
        wall = box(5.0, 5.0, 0.4, 4.0, yaw=0.3)
        surface = CellMap.fcd(GRID, (9, 9), (wall,), distance="surface", quad_radius=R_QUAD)
        a = surface.array()
        centres = GRID.centres(np.stack(np.meshgrid(np.arange(100), np.arange(100), indexing="ij"), -1))
        inflated = wall.distance(centres) - R_QUAD <= 0
        assert inflated.sum() > 100
        assert np.all(a[inflated] == CLIP)
        assert np.all(a <= CLIP) and np.all(np.isfinite(a))
        # Centre distance: only the centre itself is singular; a cell centred on it is clipped.
        pillar = cylinder(5.05, 5.05, 0.5)
        centre = CellMap.fcd(GRID, (9, 9), (pillar,), distance="centre")
        assert centre.value((50, 50)) == CLIP
        assert centre.value((45, 50)) == pytest.approx(math.hypot(4.55 - 9, 5.05 - 9) + 1 / 0.5)


def test_neighbours_outside_the_arena_are_walls():
    cmap = CellMap.fcd(GRID, (9, 10), PAPER_STATIC)
    u = cmap.neighbour_values((0, 99))      # top-left corner: only 0°, 270° and 315° are inside
    inside = [0, 6, 7]
    for k in range(8):
        assert (u[k] == CLIP) == (k not in inside)
    assert max(u[k] for k in inside) < 20


@pytest.mark.parametrize("distance", ["centre", "surface"])
@pytest.mark.parametrize("k", [0.2, 0.1, 0.05])
def test_neighbour_evaluation_equals_the_full_map_exactly(distance, k):
    grid = CellGrid((10.0, 8.0), k)
    obstacles = (*PAPER_STATIC[:2], box(7.0, 4.0, 1.0, 2.0, yaw=0.5))
    movers = (cylinder(2.0, 7.0, 0.3, moving=True, velocity=(0.5, -1.0)),)
    cmap = CellMap.fcdapf(grid, (9.0, 8.0), obstacles, movers, distance=distance, lookahead=0.4)
    full = cmap.array()
    nx, ny = grid.shape
    rng = np.random.default_rng(3)
    cells = [(0, 0), (nx - 1, ny - 1), (0, ny - 1)] + [tuple(c) for c in rng.integers(0, (nx, ny), (300, 2))]
    for cell in cells:
        u = cmap.neighbour_values(cell)
        for (di, dj), value in zip(NEIGHBOUR_OFFSETS, u, strict=True):
            i, j = cell[0] + di, cell[1] + dj
            assert value == (full[i, j] if 0 <= i < nx and 0 <= j < ny else CLIP)
        assert cmap.value(cell) == full[cell]


def test_moving_obstacle_enters_at_its_observed_position_or_with_lookahead():
    mover_now = cylinder(4.0, 4.0, 0.3, moving=True, velocity=(1.0, 0.5))
    mover_later = cylinder(4.5, 4.25, 0.3, moving=True, velocity=(1.0, 0.5))
    look = CellMap.fcdapf(GRID, (9, 9), (), (mover_now,), lookahead=0.5).array()
    moved = CellMap.fcdapf(GRID, (9, 9), (), (mover_later,)).array()
    now = CellMap.fcdapf(GRID, (9, 9), (), (mover_now,)).array()
    assert np.allclose(look, moved, rtol=0, atol=1e-12)
    assert not np.allclose(look, now)
    # k_rd scales only the moving term.
    strong = CellMap.fcdapf(GRID, (9, 9), (), (mover_now,), Gains(1, 1, 6)).array()
    empty = CellMap.fcd(GRID, (9, 9), ()).array()
    near = (slice(30, 50), slice(30, 50))
    rise, strong_rise = (now - empty)[near], (strong - empty)[near]
    unclipped = strong[near] < CLIP
    assert np.all(rise > 0)
    assert np.allclose(strong_rise[unclipped], 6 / FCDAPF_GAINS["surface"].k_rd * rise[unclipped])


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError):
        CellMap(GRID, (1, 1), distance="edge")
    with pytest.raises(ValueError):
        Gains(k_a=0)
    with pytest.raises(ValueError):
        CellGrid((10, 10), 0.0)
    with pytest.raises(ValueError):
        CellMap(GRID, (1, 1), lookahead=-1)


def test_static_part_kept_for_a_moved_mover_gives_the_same_floats():
    mover = cylinder(2.0, 7.0, 0.3, moving=True, velocity=(0.5, -1.0))
    earlier = CellMap.fcdapf(GRID, (9.0, 8.0), PAPER_STATIC, (mover,), lookahead=0.4)
    moved = cylinder(3.5, 4.0, 0.3, moving=True, velocity=(0.5, -1.0))
    later = CellMap.fcdapf(GRID, (9.0, 8.0), PAPER_STATIC, (moved,), lookahead=0.4)
    assert later.same_static(earlier)
    part = earlier.static_array()
    assert np.array_equal(later.array(part), later.array())
    assert not np.array_equal(later.array(), earlier.array())
    # Patches, also across the arena edge (walls), are the same floats as without the kept part.
    rng = np.random.default_rng(5)
    for centre in [(0, 0), (99, 99), (0, 57)] + [tuple(c) for c in rng.integers(0, 100, (50, 2))]:
        cells = np.asarray(centre) + np.stack(np.meshgrid(np.arange(-4, 5), np.arange(-4, 5), indexing="ij"), -1)
        assert np.array_equal(later.values(cells, part), later.values(cells))
    # Anything but the moving obstacles differs: not the same static part.
    others = [CellMap.fcdapf(GRID, (9.0, 7.0), PAPER_STATIC, (moved,), lookahead=0.4),
              CellMap.fcdapf(GRID, (9.0, 8.0), PAPER_STATIC[:3], (moved,), lookahead=0.4),
              CellMap.fcdapf(GRID, (9.0, 8.0), tuple(cylinder(*o.position, o.radius) for o in PAPER_STATIC), (moved,),
                             lookahead=0.4),
              CellMap.fcdapf(GRID, (9.0, 8.0), PAPER_STATIC, (moved,), Gains(1, 1, 1)),
              CellMap.fcdapf(CellGrid((10.0, 10.0), 0.2), (9.0, 8.0), PAPER_STATIC, (moved,), lookahead=0.4),
              CellMap.fcdapf(GRID, (9.0, 8.0), PAPER_STATIC, (moved,), lookahead=0.4, quad_radius=0.3),
              CellMap.fcdapf(GRID, (9.0, 8.0), PAPER_STATIC, (moved,), FCDAPF_GAINS["surface"], distance="centre",
                             lookahead=0.4)]
    for other in others:
        assert not other.same_static(later) and not later.same_static(other)


def test_a_remade_map_is_the_map_the_constructor_makes():
    mover = cylinder(2.0, 7.0, 0.3, moving=True, velocity=(0.5, -1.0))
    for gains, kw in ((None, dict()), (None, dict(distance="centre", lookahead=0.4, clip=50.0)),
                      (Gains(2.0, 0.5, 4.0), dict())):
        first = CellMap.fcdapf(GRID, (9.0, 8.0), PAPER_STATIC, (mover,), gains, **kw)
        for goal, static, moving, r in [((1.0, 2.0), PAPER_STATIC[1:], (), 0.3), ((9.0, 8.0), (), (mover,), R_QUAD)]:
            want = CellMap.fcdapf(GRID, goal, static, moving, first.gains, **{**kw, "quad_radius": r})
            got = first.remade(goal, static, moving, r)
            assert type(got) is CellMap and list(vars(got)) == list(vars(want))
            assert all(getattr(got, f) is getattr(want, f) or getattr(got, f) == getattr(want, f) for f in vars(want))
            assert np.array_equal(got.array(), want.array())


@pytest.mark.parametrize("cell", [0.1, 0.3, 0.07])
def test_patches_sliced_from_the_padded_part_are_the_same_floats(cell):
    """CellMap.patch (what the planners call once the static part is kept) against CellMap.values, with and
    without movers, at the arena's edges and corners (walls) and for every radius up to the padding."""
    grid = CellGrid((10.0, 8.0), cell)
    nx, ny = grid.shape
    mover = cylinder(2.0, 7.0, 0.3, moving=True, velocity=(0.5, -1.0))
    crate = ObstacleState("m", "box", np.array([4.0, 3.0]), np.array([-0.7, 0.2]), half_size=(0.4, 0.9), yaw=0.6,
                          moving=True)
    maps = [CellMap.fcdapf(grid, (9.0, 7.5), PAPER_STATIC + (box(5, 4, 1.0, 2.0, 0.3),), (mover,), lookahead=0.4),
            CellMap.fcdapf(grid, (9.0, 7.5), PAPER_STATIC, ()),
            CellMap.fcd(grid, (1.0, 1.0), PAPER_STATIC + (mover,), distance="centre"),
            CellMap.fcdapf(grid, (2.0, 7.5), PAPER_STATIC[:2], (mover, crate), lookahead=0.0),
            CellMap.fcdapf(grid, (2.0, 7.5), PAPER_STATIC[:2], (crate, mover), distance="centre", lookahead=1.3),
            CellMap.fcdapf(grid, (2.0, 7.5), (), (crate,), Gains(2.0, 0.5, 0.7), clip=50.0)]
    rng = np.random.default_rng(7)
    centres = [(0, 0), (nx - 1, ny - 1), (0, ny - 1), (nx - 1, 0), (1, 2)] + [
        tuple(map(int, c)) for c in rng.integers(0, (nx, ny), (40, 2))]
    for cmap in maps:
        part = cmap.static_array()
        padded = PaddedPart(grid, part, 4, cmap.clip)
        goal_only = PaddedPart(grid, cmap.goal_array(), 4, cmap.clip, static=False)   # statics added per patch
        whole = cmap.array()
        for part_ in (padded, goal_only):       # the whole map sliced from either
            assert np.array_equal(cmap.whole(part_), whole)
        for centre in centres:
            for radius in (1, 3, 4):
                steps = np.arange(-radius, radius + 1)
                cells = np.asarray(centre) + np.stack(np.meshgrid(steps, steps, indexing="ij"), -1)
                want = cmap.values(cells, part)
                assert want.tolist() == cmap.patch(centre, radius, padded)
                assert want.tolist() == cmap.patch(centre, radius, goal_only)
                assert np.array_equal(want, cmap.values(cells))
    with pytest.raises(ValueError):
        PaddedPart(grid, np.zeros((3, 3)), 2)


def _obstacle(rng, k, moving):
    if rng.random() < 0.5:
        return ObstacleState(f"o{k}", "box", rng.uniform(0, 10, 2), rng.uniform(-1, 1, 2) * moving,
                             half_size=tuple(rng.uniform(0.05, 1.0, 2)), yaw=float(rng.uniform(-3, 3)), moving=moving)
    return cylinder(*rng.uniform(0, 10, 2), rng.uniform(0.05, 1.0), moving=moving,
                    velocity=tuple(rng.uniform(-1, 1, 2) * moving), name=f"o{k}")


def _patch_cells(centre, radius):
    steps = np.arange(-radius, radius + 1)
    return np.asarray(centre) + np.stack(np.meshgrid(steps, steps, indexing="ij"), -1)


def test_patches_on_random_obstacles_are_numpys_floats():
    """CellMap.patch (the window kernel) against CellMap.values in numpy: random movers and static obstacles
    (kept in the part, or added per patch to the goal term, as under noise), both distance modes, lookahead."""
    rng = np.random.default_rng(9)
    grid = CellGrid((10.0, 10.0), 0.1)
    for trial in range(60):
        statics = tuple(_obstacle(rng, k, False) for k in range(int(rng.integers(0, 5))))
        movers = tuple(_obstacle(rng, k, True) for k in range(int(rng.integers(0, 5))))
        cmap = CellMap.fcdapf(grid, tuple(rng.uniform(0, 10, 2)), statics, movers,
                              distance=str(rng.choice(["surface", "centre"])), lookahead=float(rng.choice([0, 0.5])),
                              clip=float(rng.choice([CLIP, 40.0])))
        for padded in (PaddedPart(grid, cmap.static_array(), 4, cmap.clip),
                       PaddedPart(grid, cmap.goal_array(), 4, static=False)):
            for _ in range(5):
                centre = tuple(map(int, rng.integers(0, 100, 2)))
                for radius in (1, 3, 4):
                    want = cmap.values(_patch_cells(centre, radius)).tolist()
                    assert cmap.patch(centre, radius, padded) == want, trial


def test_the_window_kernel_compiled_is_the_interpreted():
    """quadplan.kernels.cells.window, compiled and interpreted, on random parts, centres, obstacle rows (NaN
    and inf among them), gains and modes."""
    slow = interpreted(cell_kernels)
    rng = np.random.default_rng(12)
    for trial in range(80):
        h, w = int(rng.integers(3, 12)), int(rng.integers(3, 12))
        part = rng.uniform(0, 20, (h, w))
        centres = rng.uniform(-1, 11, (h, w, 2))
        inside = rng.random((h, w)) < 0.8
        statics = [_obstacle(rng, k, False) for k in range(int(rng.integers(0, 4)))]
        statics = (*packing.states(statics), packing.shapes(statics).copy())
        movers = [_obstacle(rng, k, True) for k in range(int(rng.integers(0, 4)))]
        movers = (*packing.states(movers), packing.shapes(movers).copy())
        if trial % 10 == 0 and len(movers[0]):
            movers[0][0, 0] = np.nan
        if trial % 10 == 5:
            part[0, 0] = np.inf
        rows, cols = int(rng.integers(1, h + 1)), int(rng.integers(1, w + 1))
        i0, j0 = int(rng.integers(0, h - rows + 1)), int(rng.integers(0, w - cols + 1))
        args = (part, centres, inside, i0, j0)
        rest = (statics, float(rng.uniform(0, 2)), movers, float(rng.uniform(0, 5)), float(rng.choice([0.0, 0.7])),
                bool(rng.random() < 0.5), 0.17, float(rng.choice([CLIP, 30.0])))
        fast_out, slow_out = np.empty((rows, cols)), np.empty((rows, cols))
        cell_kernels.window(*args, fast_out, *rest)
        slow.window(*args, slow_out, *rest)
        assert np.array_equal(fast_out, slow_out, equal_nan=True), trial
        fast_part, slow_part = np.empty((h, w)), np.empty((h, w))
        cell_kernels.static_terms(part, centres, statics, rest[1], rest[5], 0.17, fast_part)
        slow.static_terms(part, centres, statics, rest[1], rest[5], 0.17, slow_part)
        assert np.array_equal(fast_part, slow_part, equal_nan=True), trial


def test_patches_read_obstacles_as_numpy_does():
    """Positions given as lists or float32 arrays, and a half size given as a list (not hashable: the footprint
    cache is bypassed), read as CellMap.values reads them."""
    grid = CellGrid((10.0, 10.0), 0.1)
    statics = (ObstacleState("s", "box", [4.0, 5.5], [0.0, 0.0], half_size=[0.3, 0.7], yaw=0.4),
               ObstacleState("t", "cylinder", np.array([6.1, 4.9], dtype=np.float32), np.zeros(2), radius=0.4))
    movers = (ObstacleState("m", "cylinder", (5.0, 3.8), np.array([0.3, 0.9], dtype=np.float32), radius=0.3,
                            moving=True),)
    cmap = CellMap.fcdapf(grid, (9.0, 9.0), statics, movers, lookahead=0.5)
    padded = PaddedPart(grid, cmap.goal_array(), 4, static=False)
    for centre in ((50, 50), (45, 48), (0, 99)):
        assert cmap.patch(centre, 4, padded) == cmap.values(_patch_cells(centre, 4)).tolist()


@pytest.mark.parametrize("distance", ["surface", "centre"])
def test_static_array_is_numpys_floats(distance):
    rng = np.random.default_rng(11)
    for size, cell in (((10.0, 10.0), 0.1), ((7.3, 12.0), 0.25), ((4.0, 3.0), 0.05)):
        grid = CellGrid(size, cell)
        statics = tuple(
            box(*rng.uniform(0, 7, 2), *rng.uniform(0.1, 2.0, 2), float(rng.uniform(-3, 3))) if rng.random() < 0.5
            else cylinder(*rng.uniform(0, 7, 2), rng.uniform(0.05, 0.8)) for _ in range(9))
        for cmap in (CellMap.fcdapf(grid, (3.0, 2.0), statics, (), distance=distance),
                     CellMap.fcd(grid, (1.0, 2.5), statics, distance=distance),
                     CellMap.fcdapf(grid, (0.5, 0.5), statics[:1], (), Gains(2.5, 0.3, 1.0), distance=distance),
                     CellMap.fcd(grid, (1.0, 2.5), (), distance=distance)):
            assert np.array_equal(cmap.static_array(), cmap._goal_and_static(cmap._all_centres()))
            assert np.array_equal(cmap.array(cmap.static_array()), cmap.array())
