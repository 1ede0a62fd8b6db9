"""The occupancy map (quadplan/perception/occupancy.py) and its kernels: the exact DDA, scans of known
worlds, movers cleared, the box cover, and compiled = interpreted."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from quadplan.kernels import interpreted
from quadplan.kernels import occupancy as kocc
from quadplan.perception.occupancy import MAX_VOXELS, OccupancyMap
from quadplan.worlds.model import Motion, Obstacle, Scenario
from quadplan.worlds.world import build_world

STEP = 1e-4      # of a voxel: the reference traversal's sampling step


# --------------------------------------------------------------------------------------------- the DDA

def chord(lower, resolution, index, start, end) -> float:
    """Length of the segment start -> end inside voxel `index` (slabs, half-open boxes)."""
    t0, t1 = 0.0, 1.0
    for a in range(3):
        lo = lower[a] + index[a] * resolution
        hi = lo + resolution
        d = end[a] - start[a]
        if d == 0.0:
            if not lo <= start[a] < hi:
                return 0.0
            continue
        ta, tb = sorted(((lo - start[a]) / d, (hi - start[a]) / d))
        t0, t1 = max(t0, ta), min(t1, tb)
    return max(t1 - t0, 0.0) * float(np.linalg.norm(end - start))


def sampled(lower, resolution, shape, start, end) -> list[tuple[int, int, int]]:
    """The voxels in the box that points every STEP voxel along the segment fall in, in order."""
    length = float(np.linalg.norm(end - start))
    n = int(math.ceil(length / (STEP * resolution)))
    s = np.append(np.arange(n) * (STEP * resolution) / length, 1.0)[:, None] if length else np.zeros((1, 1))
    cells = np.floor((start + s * (end - start) - lower) / resolution).astype(int)
    cells = cells[np.all((cells >= 0) & (cells < shape), axis=1)]
    keep = np.ones(len(cells), bool)
    keep[1:] = np.any(cells[1:] != cells[:-1], axis=1)
    return [tuple(c) for c in cells[keep]]


def walked(module, lower, resolution, shape, start, end):
    voxels = np.empty(sum(shape) + 1, dtype=np.int64)
    n, inside = module.trace(lower, resolution, np.array(shape), start, end, voxels)
    return [tuple(int(v) for v in np.unravel_index(f, shape)) for f in voxels[:n]], inside


def segments(rng, lower, upper, resolution, n):
    """Random segments, some starting or ending outside the box, then rays along axes (some in voxel
    faces) and rays through voxel corners and along edges."""
    out = []
    for _ in range(n):
        a = rng.uniform(lower - 1.0, upper + 1.0)
        b = a + rng.normal(size=3) * rng.uniform(0.05, 6.0)
        out.append((a, b))
    centre = lower + (np.floor((upper - lower) / resolution / 2) + 0.5) * resolution
    face = lower + np.floor((upper - lower) / resolution / 3) * resolution
    for axis in range(3):
        for sign in (1, -1):
            d = np.zeros(3)
            d[axis] = sign * 2.3
            out += [(centre, centre + d), (face, face + d), (centre + 0.013, centre + 0.013 + d)]
    for d in [(1, 1, 1), (1, -1, 1), (-1, -1, -1), (1, 1, 0), (0, -1, 1), (2, 1, 0)]:
        d = np.array(d, float) * resolution * 7.0
        out += [(centre, centre + d), (face, face + d)]
    return out


@pytest.mark.parametrize("resolution", [0.1, 0.25, 0.2])
def test_the_walk_visits_the_voxels_dense_sampling_finds_in_order(resolution):
    """Each ray's voxels equal, in order, those found by sampling it every 1e-4 voxel, but for voxels it
    crosses for less than two sampling steps (which the sampling may miss); and the walked voxels' chords
    add up to the part of the segment inside the box, so none is skipped or repeated."""
    rng = np.random.default_rng(int(resolution * 100))
    lower = np.array([-1.3, 0.7, 0.0])
    shape = (23, 17, 11)
    upper = lower + np.array(shape) * resolution
    for start, end in segments(rng, lower, upper, resolution, 150):
        got, inside = walked(kocc, lower, resolution, shape, start, end)
        assert inside == bool(np.all((end >= lower) & (end < upper)))
        ref = sampled(lower, resolution, shape, start, end)
        tiny = 2 * STEP * resolution
        assert [v for v in got if chord(lower, resolution, v, start, end) >= tiny] == \
               [v for v in ref if chord(lower, resolution, v, start, end) >= tiny]
        if inside:
            assert got[-1] == tuple(np.floor((end - lower) / resolution).astype(int))
        # The part of the segment within the box, by slabs over the whole box.
        t0, t1 = 0.0, 1.0
        for a in range(3):
            d = end[a] - start[a]
            if d == 0.0:
                t1 = t1 if lower[a] <= start[a] < upper[a] else -1.0
            else:
                ta, tb = sorted(((lower[a] - start[a]) / d, (upper[a] - start[a]) / d))
                t0, t1 = max(t0, ta), min(t1, tb)
        inner = max(t1 - t0, 0.0) * float(np.linalg.norm(end - start))
        assert sum(chord(lower, resolution, v, start, end) for v in got) == pytest.approx(inner, abs=1e-9)
        assert len(set(got)) == len(got)


def test_a_corner_ray_steps_diagonally_and_an_axis_ray_stays_in_its_row():
    lower, shape = np.zeros(3), (10, 10, 10)
    start = np.array([0.05, 0.05, 0.05])
    got, _ = walked(kocc, lower, 0.1, shape, start, start + 0.3)
    assert got == [(0, 0, 0), (1, 1, 1), (2, 2, 2), (3, 3, 3)]
    got, _ = walked(kocc, lower, 0.1, shape, np.array([0.95, 0.25, 0.35]), np.array([0.15, 0.25, 0.35]))
    assert got == [(i, 2, 3) for i in range(9, 0, -1)]


# ---------------------------------------------------------------------------------- integration rules

def test_a_ray_frees_its_path_and_marks_its_end_and_version_follows_the_occupied_set():
    grid = OccupancyMap((0, 0, 0), (2, 1, 1), 0.1)
    origin = np.array([0.05, 0.55, 0.55])
    end = np.array([1.55, 0.55, 0.55])
    grid.integrate(origin, end[None], np.array([True]))
    a = grid.view().array
    assert a[15, 5, 5] == np.float32(0.85) and np.all(a[:15, 5, 5] == np.float32(-0.4))
    assert grid.count == 1 and grid.version == 1
    assert grid.occupied_voxels().tolist() == [[15, 5, 5]]
    # A ray without a return frees up to its end, its end voxel untouched; nothing occupied flips.
    grid.integrate(origin, np.array([[0.55, 0.55, 0.55]]), np.array([False]))
    assert grid.version == 1 and a[5, 5, 5] == np.float32(-0.4) and a[4, 5, 5] == np.float32(-0.8)
    # The clamp: free space saturates at clamp[0], a return at clamp[1].
    for _ in range(10):
        grid.integrate(origin, end[None], np.array([True]))
    assert a[0, 5, 5] == np.float32(-2.0) and a[15, 5, 5] == np.float32(3.5)
    # Passing through the return's voxel clears it after floor(3.5 / 0.4) + 1 = 9 scans, not before.
    beyond = np.array([[1.95, 0.55, 0.55]])
    for scan in range(1, 10):
        grid.integrate(origin, beyond, np.array([False]))
        assert (grid.count == 0) == (scan == 9)
    assert grid.version == 2


def test_the_count_and_version_follow_the_occupied_set_over_random_scans():
    """A voxel updates at most once a scan, so the version moves exactly when the occupied set does."""
    grid = OccupancyMap((0, 0, 0), (2, 2, 1), 0.1)
    rng = np.random.default_rng(7)
    before, changed = set(), 0
    for scan in range(60):
        origin = rng.uniform((0.2, 0.2, 0.2), (1.8, 1.8, 0.8))
        n = 0 if scan % 3 == 2 else 60                      # some scans change nothing
        ends = origin + rng.normal(size=(n, 3)) * 0.7
        version = grid.version
        grid.integrate(origin, ends, rng.random(n) < 0.5)
        after = {tuple(v) for v in grid.occupied_voxels()}
        assert grid.count == len(after)
        assert np.array_equal(grid._columns, (grid.view().array > grid.occupied).sum(axis=2))
        assert grid.version == version + (after != before)
        changed += after != before
        before = after
    assert 20 < changed == grid.version < 60


def test_a_return_takes_precedence_over_free_space_in_its_scan_and_each_voxel_updates_once():
    grid = OccupancyMap((0, 0, 0), (2, 1, 1), 0.1)
    origin = np.array([0.05, 0.55, 0.55])
    ends = np.array([[1.05, 0.55, 0.55], [1.95, 0.55, 0.56], [1.95, 0.55, 0.57], [1.02, 0.58, 0.53]])
    grid.integrate(origin, ends, np.array([True, False, False, True]))
    a = grid.view().array
    assert a[10, 5, 5] == np.float32(0.85)                 # two returns, crossed by two rays: one hit
    assert np.all(a[:10, 5, 5] == np.float32(-0.4))        # crossed by four rays: one miss
    assert a[19, 5, 5] == 0.0                              # the rays' ends without a return


def test_a_ray_that_does_not_walk_marks_its_return_and_clears_nothing():
    grid = OccupancyMap((0, 0, 0), (2, 1, 1), 0.1)
    origin = np.array([0.05, 0.55, 0.55])
    grid.integrate(origin, np.array([[1.05, 0.55, 0.55], [1.95, 0.55, 0.55]]), np.array([True, False]),
                   np.array([False, False]))
    a = grid.view().array
    assert a[10, 5, 5] == np.float32(grid.hit) and np.count_nonzero(a) == 1
    grid.integrate(origin, np.array([[1.05, 0.55, 0.55]]), np.array([True]), np.array([True]))
    assert np.all(a[:10, 5, 5] == np.float32(grid.miss)) and a[10, 5, 5] == np.float32(2 * grid.hit)
    with pytest.raises(ValueError, match="walk"):
        grid.integrate(origin, np.array([[1.05, 0.55, 0.55]]), np.array([True]), np.array([True, False]))


def test_explains_a_point_in_an_occupied_voxel_or_a_face_neighbour():
    grid = OccupancyMap((0, 0, 0), (1, 1, 1), 0.1)
    grid.integrate((0.05, 0.05, 0.05), np.array([[0.55, 0.55, 0.55]]), np.array([True]))
    rng = np.random.default_rng(3)
    points = np.concatenate([rng.uniform(-0.1, 1.1, (4000, 3)), rng.uniform(0.35, 0.75, (4000, 3))])
    cells = np.floor(points / 0.1).astype(int)
    off = np.abs(cells - 5)
    expected = np.all((points >= 0) & (points < 1), axis=1) & (off.sum(axis=1) <= 1)
    assert expected.sum() > 100
    assert np.array_equal(grid.explains(points), expected)
    assert not grid.explains(np.array([[np.nan, 0.55, 0.55]]))[0]


def test_the_view_is_read_only_and_bad_input_is_refused_in_one_line():
    grid = OccupancyMap((0, 0, 0), (1, 1, 1), 0.2)
    view = grid.view()
    assert view.resolution == 0.2 and view.array.shape == (5, 5, 5) and np.array_equal(view.origin, np.zeros(3))
    with pytest.raises(ValueError):
        view.array[0, 0, 0] = 1.0
    side = math.ceil(MAX_VOXELS ** (1 / 3)) * 0.1 + 0.1
    with pytest.raises(ValueError, match=r"^occupancy map: .* voxels at 0.1 m \(at most 8,000,000\)") as e:
        OccupancyMap((0, 0, 0), (side, side, side), 0.1)
    assert "\n" not in str(e.value)
    for bad in [dict(resolution=0.0), dict(resolution=float("nan")), dict(hit=-1.0), dict(clamp=(1.0, 0.5))]:
        with pytest.raises(ValueError, match="^occupancy map: "):
            OccupancyMap((0, 0, 0), (1, 1, 1), **bad)
    with pytest.raises(ValueError, match="^occupancy map: integrate: "):
        grid.integrate((0.1, 0.1, 0.1), np.zeros((3, 2)), np.zeros(3, bool))
    with pytest.raises(ValueError, match="^occupancy map: integrate: ends must be finite"):
        grid.integrate((0.1, 0.1, 0.1), np.full((1, 3), np.inf), np.zeros(1, bool))


# ----------------------------------------------------------------------------------------------- boxes

def cover_count(boxes, lower, resolution, shape) -> np.ndarray:
    """How many of the boxes hold each voxel."""
    count = np.zeros(shape, dtype=int)
    for b in boxes:
        lo = np.rint((b[:3] - lower) / resolution).astype(int)
        hi = np.rint((b[3:] - lower) / resolution).astype(int)
        assert np.allclose(lower + lo * resolution, b[:3]) and np.allclose(lower + hi * resolution, b[3:])
        assert np.all(hi > lo)
        count[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] += 1
    return count


@pytest.mark.parametrize("density", [0.05, 0.4, 0.9])
def test_the_boxes_cover_exactly_the_occupied_voxels_without_overlap(density):
    rng = np.random.default_rng(int(density * 100))
    shape = (14, 11, 7)
    logodds = np.where(rng.random(shape) < density, 1.0, rng.choice([-1.0, 0.0], shape)).astype(np.float32)
    index = np.empty((int((logodds > 0).sum()), 6), dtype=np.int64)
    covered = np.zeros(shape, bool)
    n = kocc.merge_boxes(logodds, 0.0, (logodds > 0).sum(axis=2).astype(np.int32), covered, index)
    assert n > 0 and not covered.any()                  # the scratch is left clear
    lower = np.array([0.3, -2.0, 0.0])
    boxes = np.concatenate([lower, lower]) + index[:n] * 0.2
    assert np.array_equal(cover_count(boxes, lower, 0.2, shape), (logodds > 0).astype(int))
    assert n < index.shape[0] or density < 0.1          # merging does merge
    full = np.ones((6, 5, 4), np.float32)
    assert kocc.merge_boxes(full, 0.0, np.full((6, 5), 4, np.int32), np.zeros(full.shape, bool),
                            np.empty((120, 6), np.int64)) == 1
    # A column counted empty is not visited: its voxels seed no box.
    skipped = np.full((6, 5), 4, np.int32)
    skipped[:, 0] = 0
    index = np.empty((120, 6), np.int64)
    assert kocc.merge_boxes(full, 0.0, skipped, np.zeros(full.shape, bool), index) == 1
    assert index[0].tolist() == [0, 1, 0, 6, 5, 4]


def test_the_maps_boxes_are_cached_by_version():
    grid = OccupancyMap((0, 0, 0), (2, 2, 1), 0.1)
    rng = np.random.default_rng(1)
    origin = np.array([1.0, 1.0, 0.5])
    ends = origin + rng.normal(size=(300, 3)) * 0.6
    grid.integrate(origin, ends, np.ones(300, bool))
    first = grid.boxes()
    assert np.array_equal(cover_count(first, grid.lower, 0.1, grid.shape), grid.view().array > 0)
    assert grid.boxes() is first and not first.flags.writeable
    grid.integrate(origin, ends[:5] * 0 + origin + 0.9, np.zeros(5, bool))
    assert (grid.boxes() is first) == (grid.version == 1)


# ------------------------------------------------------------------------------------------ known worlds

CYLINDER = Obstacle("pillar", "cylinder", (4.0, 5.0), radius=0.5, height=2.0)
BOX = Obstacle("block", "box", (6.0, 3.5), size=(1.2, 0.6), yaw=0.4, height=1.5)


def scenario(*obstacles) -> Scenario:
    return Scenario(name="t", description="", time_limit=10.0, altitude=1.0, arena=(10.0, 10.0), start=(1.0, 1.0),
                    start_heading=0.0, goal=(9.0, 9.0), goal_tolerance=0.3, obstacles=tuple(obstacles))


def surface_distance(points, ob: Obstacle, centre=None) -> np.ndarray:
    """|signed distance| from points to the obstacle's surface, in closed form."""
    cx, cy = ob.position if centre is None else centre
    p = points - (cx, cy, ob.height / 2)
    if ob.shape == "cylinder":
        q = np.stack([np.hypot(p[:, 0], p[:, 1]) - ob.radius, np.abs(p[:, 2]) - ob.height / 2], axis=1)
    else:
        c, s = math.cos(ob.yaw), math.sin(ob.yaw)
        local = np.stack([c * p[:, 0] + s * p[:, 1], -s * p[:, 0] + c * p[:, 1], p[:, 2]], axis=1)
        q = np.abs(local) - (ob.size[0] / 2, ob.size[1] / 2, ob.height / 2)
    return np.abs(np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0))


def sphere(n) -> np.ndarray:
    """n unit vectors spread evenly (a Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = k * math.pi * (3 - math.sqrt(5))
    return np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], axis=1)


def scan(world, origin, directions, reach=8.0):
    """One mj_multiRay cast from `origin`, the quad excluded: the rays' ends (at `reach` without a
    return), whether each returned from an obstacle, and the returns' points."""
    n = len(directions)
    geom, dist = np.empty(n, np.int32), np.empty(n)
    mujoco.mj_multiRay(world.model, world.data, np.asarray(origin, float), directions.reshape(-1), None, True,
                       world.quad_body, geom, dist, None, n, reach)
    solid = np.isin(geom, [h.geom_id for h in world.obstacles]) & (dist >= 0) & (dist <= reach)
    ends = origin + np.where(solid, dist, np.where((dist >= 0) & (dist <= reach), dist, reach))[:, None] * directions
    return ends, solid


@pytest.mark.parametrize("resolution", [0.1, 0.2])
def test_a_known_world_scanned_from_known_poses_gives_its_surfaces(resolution):
    """After scans from sixteen poses around: occupied voxels lie within one voxel of a true surface
    (precision) and the voxels holding the rays' returns are found within one voxel at the end, that is
    explained by the map (recall), both >= 0.95. Strictly (the voxel itself occupied) recall is lower at
    0.1 m (about 0.90): rays grazing the cylinder cross voxels that hold only a sliver of its surface
    and clear them."""
    world = build_world(scenario(CYLINDER, BOX))
    grid = OccupancyMap((0, 0, 0), (10, 10, 4), resolution)
    rays = sphere(20000)
    returned = set()
    for a in np.linspace(0, 2 * math.pi, 8, endpoint=False):
        for z in (0.8, 1.9):
            origin = np.array([5.0 + 3.2 * math.cos(a), 4.2 + 3.2 * math.sin(a), z])
            ends, solid = scan(world, origin, rays)
            grid.integrate(origin, ends, solid)
            returned |= {tuple(c) for c in np.floor(ends[solid] / resolution).astype(int)}
    occupied = grid.occupied_voxels()
    centres = (occupied + 0.5) * resolution
    near = np.minimum(surface_distance(centres, CYLINDER), surface_distance(centres, BOX))
    precision = np.mean(near <= resolution * (1 + math.sqrt(3) / 2))
    returned = (np.array(sorted(returned)) + 0.5) * resolution
    recall = np.mean(grid.explains(returned))
    strict = np.mean(grid.view().array[tuple(np.floor(returned / resolution).astype(int).T)] > 0)
    assert len(occupied) > 200
    assert precision >= 0.95 and recall >= 0.95 and strict >= 0.85, (precision, recall, strict)


def test_a_mover_leaves_no_trace_once_later_rays_pass_where_it_was():
    mover = Obstacle("mover", "cylinder", (5.0, 5.0), radius=0.3, height=2.0,
                     motion=Motion("waypoints", speed=1.0, points=((5.0, 8.0),)))
    world = build_world(scenario(mover))
    handle = world.moving[0]
    grid = OccupancyMap((0, 0, 0), (10, 10, 4), 0.1)
    origin = np.array([2.0, 5.0, 1.0])
    rays = sphere(40000)
    rays = rays[rays[:, 0] > 0.5]                    # towards the mover
    for _ in range(5):
        grid.integrate(origin, *scan(world, origin, rays))
    def near(centre):
        c = (grid.occupied_voxels() + 0.5) * 0.1
        return int(np.sum(surface_distance(c, mover, centre) <= 0.2))
    assert near((5.0, 5.0)) > 50
    world.data.mocap_pos[handle.mocap_id] = (5.0, 8.0, 1.0)
    mujoco.mj_forward(world.model, world.data)
    scans = 0
    while near((5.0, 5.0)) and scans < 30:
        grid.integrate(origin, *scan(world, origin, rays))
        scans += 1
    assert near((5.0, 5.0)) == 0
    assert scans == math.floor(3.5 / 0.4) + 1       # from the clamp (seen 5 times), one miss a scan
    assert near((5.0, 8.0)) > 50                     # seen where it went


# ------------------------------------------------------------------------------- compiled = interpreted

def test_the_kernels_compiled_equal_interpreted_bit_for_bit():
    ref = interpreted(kocc)
    rng = np.random.default_rng(11)
    maps = [OccupancyMap((-0.5, 0.0, 0.0), (3.0, 2.5, 1.5), 0.1) for _ in range(2)]
    for _ in range(4):
        origin = rng.uniform((0.0, 0.5, 0.3), (2.5, 2.0, 1.2))
        ends = origin + rng.normal(size=(250, 3)) * rng.uniform(0.3, 2.5, (250, 1))
        hit = rng.random(250) < 0.6
        walk = rng.random(250) < 0.7
        for grid, module in zip(maps, (kocc, ref), strict=True):
            module.integrate(grid._logodds, grid._stamps, grid._state, grid._columns, grid.lower, grid.resolution,
                             origin, ends, hit, walk, grid.miss, grid.hit, *grid.clamp, grid.occupied)
    a, b = maps
    assert a.count > 0 and a._logodds.tobytes() == b._logodds.tobytes()
    assert np.array_equal(a._stamps, b._stamps) and np.array_equal(a._state, b._state)
    assert np.array_equal(a._columns, b._columns)
    points = rng.uniform(-0.6, 3.1, (500, 3))
    out = [np.empty(500, bool), np.empty(500, bool)]
    for o, module in zip(out, (kocc, ref), strict=True):
        module.explains(a._logodds, a.lower, a.resolution, a.occupied, points, o)
    assert np.array_equal(*out) and out[0].any()
    boxes = [np.zeros((a.count, 6), np.int64) for _ in range(2)]
    n = [module.merge_boxes(a._logodds, a.occupied, a._columns, np.zeros(a.shape, bool), bx)
         for module, bx in zip((kocc, ref), boxes, strict=True)]
    assert n[0] == n[1] and np.array_equal(*boxes)
    for start, end in segments(rng, a.lower, a.upper, 0.1, 30):
        assert walked(kocc, a.lower, 0.1, a.shape, start, end) == walked(ref, a.lower, 0.1, a.shape, start, end)
