"""The voxel searches (quadplan/kernels/voxel_search.py) against an independent Dijkstra, and Theta*'s
any-angle paths against the voxels they cross."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.sparse import csr_array
from scipy.sparse.csgraph import dijkstra

from quadplan import kernels
from quadplan.kernels import voxel_search as vs

S2, S3 = vs.SQRT2, vs.SQRT3


def _world(seed, shape=(14, 12, 8), density=0.22):
    rng = np.random.default_rng(seed)
    blocked = rng.random(shape) < density
    for _ in range(3):                                       # a few walls and slabs as well as scatter
        axis = rng.integers(3)
        at = rng.integers(2, shape[axis] - 2)
        sl = [slice(None)] * 3
        sl[axis] = at
        wall = np.ones([s for a, s in enumerate(shape) if a != axis], dtype=bool)
        wall[rng.integers(wall.shape[0]), rng.integers(wall.shape[1])] = False     # one hole
        blocked[tuple(sl)] |= wall
    return blocked


def _graph(blocked):
    """The 26-connected graph, built here from the rule as stated: a move is allowed when the target
    and every voxel of the move's bounding box are free."""
    nx, ny, nz = blocked.shape
    idx = np.arange(blocked.size).reshape(blocked.shape)
    rows, cols, costs = [], [], []
    for i, j, k in itertools.product(range(nx), range(ny), range(nz)):
        if blocked[i, j, k]:
            continue
        for d in itertools.product((-1, 0, 1), repeat=3):
            if d == (0, 0, 0):
                continue
            a, b, c = i + d[0], j + d[1], k + d[2]
            if not (0 <= a < nx and 0 <= b < ny and 0 <= c < nz):
                continue
            box = blocked[min(i, a):max(i, a) + 1, min(j, b):max(j, b) + 1, min(k, c):max(k, c) + 1]
            if box.any():
                continue
            rows.append(idx[i, j, k])
            cols.append(idx[a, b, c])
            costs.append((1.0, S2, S3)[sum(map(abs, d)) - 1])
    return csr_array((costs, (rows, cols)), shape=(blocked.size, blocked.size))


def _free_pair(blocked, rng):
    free = np.argwhere(~blocked)
    a, b = free[rng.integers(len(free))], free[rng.integers(len(free))]
    return a.astype(np.int64), b.astype(np.int64)


@pytest.mark.parametrize("seed", range(4))
def test_astar_costs_and_the_field_equal_scipys_dijkstra(seed):
    blocked = _world(seed)
    graph = _graph(blocked)
    rng = np.random.default_rng(100 + seed)
    work = vs.search_space(blocked.size)
    for search in range(1, 9):
        a, b = _free_pair(blocked, rng)
        ref = dijkstra(graph, indices=int(np.ravel_multi_index(b, blocked.shape)))
        field = vs.distance_field(blocked, *b)
        assert np.allclose(np.where(np.isinf(ref), -1, ref), np.where(np.isinf(field.reshape(-1)), -1,
                                                                       field.reshape(-1)))
        expect = ref[np.ravel_multi_index(a, blocked.shape)]
        for n, reverse in enumerate((vs.no_reverse(), vs.reverse_search(blocked, b, a))):
            path, cost = vs.voxel_search(blocked, a, b, False, *reverse, *work, 2 * search + n)
            assert cost == pytest.approx(expect, abs=1e-9), (seed, search)
            if math.isfinite(expect):
                steps = np.abs(np.diff(path, axis=0))
                assert (steps.max(axis=1) == 1).all() and not blocked[tuple(path.T)].any()
                assert sum((1.0, S2, S3)[s.sum() - 1] for s in steps) == pytest.approx(cost)
            else:
                assert len(path) == 0


def _segment_voxels_free(blocked, p, q, n=400):
    """Dense samples along the segment between voxel centres, each sample's voxel (and, on a boundary, the
    voxels on both sides) free."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = (p + 0.5) + t * (q - p)
    for off in itertools.product((-1e-9, 1e-9), repeat=3):
        cells = np.floor(pts + np.array(off)).astype(int)
        cells = np.clip(cells, 0, np.array(blocked.shape) - 1)
        if blocked[tuple(cells.T)].any():
            return False
    return True


def test_the_line_of_sight_sees_no_voxel_a_dense_walk_finds_blocked():
    rng = np.random.default_rng(5)
    for seed in range(3):
        blocked = _world(seed, density=0.08)
        for _ in range(300):
            a, b = _free_pair(blocked, rng)
            los = vs.line_of_sight(blocked, *a, *b)
            if los:
                assert _segment_voxels_free(blocked, a, b), (a, b)
    straight = np.zeros((6, 6, 6), dtype=bool)
    assert vs.line_of_sight(straight, 0, 0, 0, 5, 5, 5)
    straight[0, 5, 0] = straight[4, 1, 2] = True      # off the diagonal: not touched
    assert vs.line_of_sight(straight, 0, 0, 0, 5, 5, 5)
    straight[2, 3, 2] = True                   # meets the diagonal only at its corner (3, 3, 3): a tie, blocked
    assert not vs.line_of_sight(straight, 0, 0, 0, 5, 5, 5)
    flat = np.zeros((6, 6, 1), dtype=bool)
    flat[1, 2, 0] = True                       # (0, 0) -> (4, 2) passes (1.5, 1.25): the voxel (1, 1) only
    assert vs.line_of_sight(flat, 0, 0, 0, 4, 2, 0)
    flat[1, 1, 0] = True
    assert not vs.line_of_sight(flat, 0, 0, 0, 4, 2, 0)


def _sight_by_fractions(blocked, a, b) -> bool:
    """The line of sight's rule with exact rational crossing times: the voxels the segment between the centres
    enters, and at an edge or corner crossing every voxel meeting there."""
    from fractions import Fraction

    if blocked[tuple(a)] or blocked[tuple(b)]:
        return False
    d = [abs(int(y) - int(x)) for x, y in zip(a, b, strict=True)]
    step = [int(y > x) - int(y < x) for x, y in zip(a, b, strict=True)]
    times = sorted({Fraction(2 * n + 1, 2 * d[ax]) for ax in range(3) for n in range(d[ax])})
    at = [int(x) for x in a]
    for t in times:
        axes = [ax for ax in range(3) if d[ax] and (t * 2 * d[ax]).denominator == 1 and t * 2 * d[ax] % 2 == 1]
        for corner in itertools.product(*[(0, 1) if ax in axes else (0,) for ax in range(3)]):
            if blocked[tuple(at[ax] + corner[ax] * step[ax] for ax in range(3))]:
                return False
        for ax in axes:
            at[ax] += step[ax]
    return True


def test_the_line_of_sight_equals_its_rule_in_exact_fractions():
    """The walk's integer crossings against rational ones, compiled and interpreted: random segments, and
    segments along axes and diagonals whose crossings tie at edges and corners."""
    ref = kernels.interpreted(vs)
    rng = np.random.default_rng(17)
    for trial in range(60):
        blocked = rng.random((7, 6, 5)) < (0.05, 0.15, 0.3)[trial % 3]
        a = rng.integers(0, (7, 6, 5))
        b = rng.integers(0, (7, 6, 5)) if trial % 2 else np.clip(a + rng.integers(-4, 5) * rng.integers(-1, 2, 3),
                                                                 0, (6, 5, 4))
        want = _sight_by_fractions(blocked, a, b)
        for module in (vs, ref):
            assert bool(module.line_of_sight(blocked, *a.tolist(), *b.tolist())) == want, (trial, a, b)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("guided", [False, True])
def test_lazy_theta_paths_are_free_and_no_longer_than_astars(seed, guided):
    """Guided by the straight line, or (as thetastar3d and vo3d fly it) by the static cost-to-go over
    ANY_ANGLE: its paths are clear and no longer than A*'s."""
    blocked = _world(seed, density=0.1)
    rng = np.random.default_rng(200 + seed)
    work = vs.search_space(blocked.size)
    none = vs.no_reverse()
    for search in range(1, 12):
        a, b = _free_pair(blocked, rng)
        _, astar = vs.voxel_search(blocked, a, b, False, *none, *work, 2 * search)
        guide = vs.reverse_search(blocked, b, a) if guided else none
        path, theta = vs.voxel_search(blocked, a, b, True, *guide, *work, 2 * search + 1)
        if not math.isfinite(astar):
            assert not math.isfinite(theta)
            continue
        assert theta <= astar + 1e-9
        length = sum(math.dist(p, q) for p, q in zip(path[:-1], path[1:], strict=True))
        assert length == pytest.approx(theta)
        for p, q in zip(path[:-1], path[1:], strict=True):
            assert vs.line_of_sight(blocked, *p, *q) and _segment_voxels_free(blocked, p, q)


@pytest.mark.parametrize("theta", [False, True])
def test_a_search_on_a_budget_gives_the_same_answer_or_gives_up(theta):
    """With `budget` expansions a search returns what it returns without one, or gives up (-1): the more
    budget the later it gives up, and with more budget than voxels it never does."""
    blocked = _world(4, density=0.12)
    rng = np.random.default_rng(31)
    work = vs.search_space(blocked.size)
    none = vs.no_reverse()
    number = iter(range(1, 10_000))
    gave_up = kept = 0
    for _ in range(10):
        a, b = _free_pair(blocked, rng)
        path, cost = vs.voxel_search(blocked, a, b, theta, *none, *work, next(number))
        outcomes = []
        for budget in (1, 5, 20, 80, 320, blocked.size + 1):
            got, c = vs.voxel_search(blocked, a, b, theta, *none, *work, next(number), budget)
            outcomes.append(c == -1.0)
            if c == -1.0:
                assert len(got) == 0
            else:
                assert c == cost and np.array_equal(got, path)
        assert outcomes == sorted(outcomes, reverse=True) and not outcomes[-1]   # gives up, then never again
        gave_up, kept = gave_up + sum(outcomes), kept + outcomes.count(False)
    assert gave_up and kept


def test_compiled_kernels_equal_interpreted():
    ref = kernels.interpreted(vs)
    blocked = _world(9, shape=(10, 9, 6))
    a, b = np.array([0, 0, 0]), np.array([9, 8, 5])
    blocked[tuple(a)] = blocked[tuple(b)] = False
    assert np.array_equal(vs.distance_field(blocked, *b), ref.distance_field(blocked, *b))
    for theta in (False, True):
        out = [m.voxel_search(blocked, a, b, theta, *m.reverse_search(blocked, b, a), *m.search_space(blocked.size), 1)
               for m in (vs, ref)]
        assert np.array_equal(out[0][0], out[1][0]) and out[0][1] == out[1][1]


def test_the_static_cost_to_go_stays_an_exact_search_heuristic_when_movers_block_more():
    """A* guided by the static map's cost-to-go on demand (a reverse search kept across searches and
    resumed; admissible and consistent on any grid with more voxels blocked) finds the same costs as
    Dijkstra on the grid with the movers in it, from start after start; the reverse search's closed
    values are the static field's."""
    rng = np.random.default_rng(42)
    static = _world(1, density=0.12)
    work = vs.search_space(static.size)
    a, b = _free_pair(static, rng)
    reverse = vs.reverse_search(static, b, a)
    field = vs.distance_field(static, *b).reshape(-1)
    for search in range(1, 7):
        a = _free_pair(static, rng)[0]
        now = static.copy()
        for _ in range(4):                                   # movers: blocks of 2-3 voxels somewhere
            c = rng.integers(0, np.array(static.shape) - 3)
            now[c[0]:c[0] + 3, c[1]:c[1] + 3, c[2]:c[2] + 2] = True
        now[tuple(a)] = now[tuple(b)] = False
        ref = dijkstra(_graph(now), indices=int(np.ravel_multi_index(b, now.shape)))[np.ravel_multi_index(a, now.shape)]
        _, cost = vs.voxel_search(now, a, b, False, *reverse, *work, search)
        assert cost == pytest.approx(ref, abs=1e-9) or (math.isinf(cost) and math.isinf(ref))
        rg, rclosed = reverse[3], reverse[4]
        assert rclosed.any() and np.array_equal(rg[rclosed], field[rclosed])


@pytest.mark.parametrize("seed", range(3))
def test_a_completed_reverse_search_holds_dijkstras_field_everywhere(seed):
    """As if run to its end (what mppi takes once per static map), the reverse search has closed every voxel
    the goal can be reached from, with scipy's Dijkstra cost, and left the others open at inf: each later
    lookup is one read, the value a search resumed on demand finds."""
    blocked = _world(seed)
    a, b = _free_pair(blocked, np.random.default_rng(7 + seed))
    reverse = vs.completed_reverse(blocked, b)
    rg, rclosed, rn = reverse[3], reverse[4], reverse[8]
    ref = dijkstra(_graph(blocked), indices=int(np.ravel_multi_index(b, blocked.shape)))
    reach = np.isfinite(ref)
    assert rn[0] == 0 and np.array_equal(rclosed, reach)
    assert np.allclose(rg[reach], ref[reach], atol=1e-9) and np.isinf(rg[~reach]).all()
    lazy = vs.reverse_search(blocked, b, a)
    for t in np.random.default_rng(seed).integers(blocked.size, size=40):
        assert vs.cost_to_go(*lazy, int(t)) == vs.cost_to_go(*reverse, int(t))


@pytest.mark.parametrize("seed", range(3))
def test_a_reverse_search_in_reused_arrays_is_a_fresh_one(seed):
    """reverse_search in the arrays of another world's search, resumed all over that world (every array dirty),
    gives the fresh search's cost-to-go everywhere, and as much of it closed after the same lookups; arrays of
    another size are refused."""
    rng = np.random.default_rng(seed)
    other, blocked = _world(seed + 10), _world(seed)
    a, b = _free_pair(other, rng)
    used = vs.reverse_search(other, b, a)
    for t in rng.integers(other.size, size=60):
        vs.cost_to_go(*used, int(t))
    a, b = _free_pair(blocked, rng)
    fresh, reused = vs.reverse_search(blocked, b, a), vs.reverse_search(blocked, b, a, used[3:])
    assert reused[3] is used[3]
    for t in rng.integers(blocked.size, size=60):
        assert vs.cost_to_go(*reused, int(t)) == vs.cost_to_go(*fresh, int(t))
    assert np.array_equal(reused[3], fresh[3]) and np.array_equal(reused[4], fresh[4]) and reused[8][0] == fresh[8][0]
    with pytest.raises(ValueError, match="vertices for a grid"):
        vs.reverse_search(blocked[:-1], b, a, used[3:])


def test_a_static_map_hands_its_reverse_arrays_back_and_two_live_maps_never_share_them():
    """grid3d.REVERSE_SPACES: a StaticMap's reverse arrays go back when it restarts its search or is collected,
    and the next map of that size takes them; two maps alive at once hold different arrays."""
    import gc

    from quadplan.planners.base import Observation, ObstacleState
    from quadplan.planners.grid3d import REVERSE_SPACES, StaticMap

    pillar = ObstacleState("p", "cylinder", np.array([5.0, 5.0]), np.zeros(2), radius=0.5, height=3.0)
    obs = Observation(time=2.0, position=np.array([1.0, 5.0, 1.5]), velocity=np.zeros(3), yaw=0.0,
                      goal=np.array([9.0, 5.0]), goal_tolerance=0.3, arena=(10.0, 10.0), altitude=1.5,
                      quad_radius=0.12, obstacles=(pillar,), goal_z=1.5, arena_height=4.0, dims=3)
    REVERSE_SPACES._free.clear()

    def begun():
        m = StaticMap(obs, 0.2, 0.05, True, "test")
        return m, m.reverse_from(np.array(m.grid.index_of(np.asarray(obs.position, dtype=float))))

    first, r1 = begun()
    second, r2 = begun()
    assert r1[3] is not r2[3] and r1[5] is not r2[5]          # alive together: their own arrays
    kept = r1[3]
    del first, r1
    gc.collect()
    third, r3 = begun()
    assert r3[3] is kept                                      # the collected map's arrays, reused
    assert np.array_equal(r3[3], r2[3]) and np.array_equal(r3[4], r2[4])   # and reset: the same search
    third._restart(obs)
    assert REVERSE_SPACES.take(third.grid.blocked.size)[0] is kept          # handed back at the restart


def _column_world(seed, shape=(16, 14, 6)):
    """Scatter, plus pillars from floor to top (whole columns blocked) and a wall of them with one gap."""
    rng = np.random.default_rng(seed)
    blocked = rng.random(shape) < 0.15
    for _ in range(12):
        blocked[rng.integers(shape[0]), rng.integers(shape[1]), :] = True
    at = rng.integers(3, shape[0] - 3)
    blocked[at, :, :] = True
    blocked[at, rng.integers(shape[1]), rng.integers(shape[2])] = False
    return blocked


@pytest.mark.parametrize("seed", range(3))
def test_the_column_bound_is_scipys_dijkstra_over_the_open_columns(seed):
    blocked = _column_world(seed)
    nx, ny, _ = blocked.shape
    open_ = ~blocked.all(axis=2)
    rows, cols, costs = [], [], []
    for i, j in itertools.product(range(nx), range(ny)):
        for di, dj in itertools.product((-1, 0, 1), repeat=2):
            a, b = i + di, j + dj
            if (di, dj) != (0, 0) and 0 <= a < nx and 0 <= b < ny and open_[i, j] and open_[a, b]:
                rows.append(i * ny + j)
                cols.append(a * ny + b)
                costs.append(S2 if di and dj else 1.0)
    graph = csr_array((costs, (rows, cols)), shape=(nx * ny, nx * ny))
    free = np.argwhere(~blocked)
    for first in free[np.random.default_rng(seed).integers(len(free), size=4)]:
        ref = dijkstra(graph, indices=int(first[0] * ny + first[1]))
        got = vs.column_bound(blocked, first.astype(np.int64))
        assert np.array_equal(np.isinf(got), np.isinf(ref)) and np.allclose(got[np.isfinite(ref)],
                                                                             ref[np.isfinite(ref)], atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_the_reverse_heuristic_is_admissible_and_consistent(seed):
    """On worlds with whole columns blocked (where the column bound is above the octile distance), the
    reverse search's heuristic is at most scipy's exact cost to `first` at every voxel, changes by at most
    a move's cost along every move, and is above the octile distance somewhere (so it does something)."""
    blocked = _column_world(seed)
    graph = _graph(blocked)
    nx, ny, nz = blocked.shape
    first = _free_pair(blocked, np.random.default_rng(seed))[0]
    exact = dijkstra(graph, indices=int(np.ravel_multi_index(first, blocked.shape)))
    columns = vs.column_bound(blocked, first)
    h = np.array([vs.reverse_h(first, columns, ny, i, j, k)
                  for i, j, k in itertools.product(range(nx), range(ny), range(nz))])
    octile = np.array([vs.octile3(i, j, k, *first) for i, j, k in itertools.product(range(nx), range(ny), range(nz))])
    free = ~blocked.reshape(-1)
    assert np.all(h[free] <= exact[free] + 1e-12)
    u, w = graph.nonzero()
    assert np.all(h[u] <= graph[u, w] + h[w] + 1e-12)
    assert np.any(h[free & np.isfinite(exact)] > octile[free & np.isfinite(exact)] + 0.1)


def test_nearest_free_is_the_nearest_by_brute_force():
    rng = np.random.default_rng(8)
    blocked = _world(2, density=0.6)
    free = np.argwhere(~blocked)
    for _ in range(200):
        q = rng.integers(0, blocked.shape)
        d = ((free - q) ** 2).sum(axis=1)
        expect = tuple(free[np.flatnonzero(d == d.min())[0]])    # argwhere is in index order
        assert vs.nearest_free(blocked, *q) == expect
    assert vs.nearest_free(np.ones((3, 3, 3), dtype=bool), 1, 1, 1) == (-1, -1, -1)


def test_a_moves_legality_from_the_block_about_it_is_can_moves():
    """`legal(free_around(...), m)` (one read of the 3 x 3 x 3 block per vertex) against `can_move` (each move's
    bounding box read), compiled and interpreted, for every voxel and move of random grids, at every face,
    edge and corner of the grid and next to blocked voxels."""
    ref = kernels.interpreted(vs)
    rng = np.random.default_rng(21)
    for density in (0.0, 0.2, 0.5, 0.9):
        blocked = rng.random((5, 4, 6)) < density
        for module in (vs, ref):
            for i, j, k in itertools.product(range(5), range(4), range(6)):
                free = module.free_around(blocked, i, j, k)
                got = [bool(module.legal(free, m)) for m in range(26)]
                want = [bool(vs.can_move(blocked, i, j, k, m)) for m in range(26)]
                assert got == want, (density, i, j, k)
