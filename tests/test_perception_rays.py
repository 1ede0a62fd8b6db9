"""Ray sensors (quadplan/perception/rays.py): patterns, the cast against closed forms, and the noise models.

The cast is checked against ray–cylinder, ray–box (yawed), ray–sphere and ray–plane intersections written
here, at random poses of the real airframe in a small 3-D world; the airframe never sees itself; the
pattern turns with the attitude. The noise models are checked statistically against their definitions.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.stats import binomtest, chi2

from quadplan.kernels import interpreted
from quadplan.kernels import rays as krays
from quadplan.perception.rays import DEPTH, LIDAR, RayCaster, depth_directions, lidar_directions
from quadplan.worlds.scenario import parse_scenario
from quadplan.worlds.world import build_world

SOLIDS = [
    {"name": "post", "shape": "cylinder", "position": [3.0, 5.0, 2.0], "radius": 0.6, "height": 2.0},
    {"name": "crate", "shape": "box", "position": [7.0, 5.0, 2.0], "size": [1.0, 2.0, 1.5], "yaw": 30.0},
    {"name": "ball", "shape": "sphere", "position": [5.0, 8.0, 1.5], "radius": 0.7},
]
WALL = [{"name": "wall", "shape": "box", "position": [6.0, 5.0, 2.0], "size": [0.4, 9.0, 4.0]}]


def world_of(obstacles):
    doc = {"name": "rays", "time_limit": 10.0, "arena": {"size": [10.0, 10.0, 4.0]},
           "start": {"position": [5.0, 3.0, 1.5]}, "goal": {"position": [5.0, 6.5, 1.5]},
           "obstacles": [dict(o) for o in obstacles]}
    return build_world(parse_scenario(doc, "rays-test"))


def pose(world, position, quat):
    """Put the quad at `position` with attitude `quat` (w, x, y, z) and recompute the kinematics."""
    a = world.qpos_adr
    world.data.qpos[a:a + 3] = position
    world.data.qpos[a + 3:a + 7] = np.asarray(quat) / np.linalg.norm(quat)
    mujoco.mj_forward(world.model, world.data)


def random_quat(rng):
    return rng.standard_normal(4)


def unit(rng, n):
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# --- closed forms: the distance along a unit ray (o, d) to a shape in its own frame, inf for none ---

def ray_sphere(o, d, r):
    b = o @ d
    disc = b * b - (o @ o - r * r)
    if disc < 0:
        return math.inf
    for t in (-b - math.sqrt(disc), -b + math.sqrt(disc)):
        if t >= 0:
            return t
    return math.inf


def ray_box(o, d, half):
    lo, hi = -math.inf, math.inf
    for k in range(3):
        if d[k] == 0:
            if abs(o[k]) > half[k]:
                return math.inf
            continue
        t1, t2 = sorted(((-half[k] - o[k]) / d[k], (half[k] - o[k]) / d[k]))
        lo, hi = max(lo, t1), min(hi, t2)
    if lo > hi or hi < 0:
        return math.inf
    return lo if lo >= 0 else hi


def ray_cylinder(o, d, r, h):
    """A cylinder along z, radius r, half-height h: its side and its two caps."""
    best = math.inf
    a = d[0] ** 2 + d[1] ** 2
    if a > 0:
        b = o[0] * d[0] + o[1] * d[1]
        disc = b * b - a * (o[0] ** 2 + o[1] ** 2 - r * r)
        if disc >= 0:
            for t in ((-b - math.sqrt(disc)) / a, (-b + math.sqrt(disc)) / a):
                if t >= 0 and abs(o[2] + t * d[2]) <= h:
                    best = min(best, t)
    if d[2] != 0:
        for cap in (-h, h):
            t = (cap - o[2]) / d[2]
            x, y = o[0] + t * d[0], o[1] + t * d[1]
            if t >= 0 and x * x + y * y <= r * r:
                best = min(best, t)
    return best


def ray_plane(o, d, half_x, half_y):
    """A plane z = 0 seen from above, its rectangle |x| <= half_x, |y| <= half_y."""
    if d[2] >= 0 or o[2] < 0:
        return math.inf
    t = -o[2] / d[2]
    x, y = o[0] + t * d[0], o[1] + t * d[1]
    return t if abs(x) <= half_x and abs(y) <= half_y else math.inf


def analytic(world, origin, direction):
    """(distance, geom) of the first surface along the ray among the world's geoms but the quad's."""
    m, d = world.model, world.data
    best, which = math.inf, -1
    for g in range(m.ngeom):
        if g in world.quad_geoms:
            continue
        rot = d.geom_xmat[g].reshape(3, 3)
        o, v = rot.T @ (origin - d.geom_xpos[g]), rot.T @ direction
        size = m.geom_size[g]
        kind = m.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            t = ray_sphere(o, v, size[0])
        elif kind == mujoco.mjtGeom.mjGEOM_BOX:
            t = ray_box(o, v, size)
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            t = ray_cylinder(o, v, size[0], size[1])
        elif kind == mujoco.mjtGeom.mjGEOM_PLANE:
            t = ray_plane(o, v, size[0], size[1])
        else:
            raise AssertionError(f"geom {g}: a type the test has no closed form for")
        if t < best:
            best, which = t, g
    return best, which


# --- the cast against the closed forms ---

def test_distances_equal_the_closed_forms_at_random_poses():
    world = world_of(SOLIDS)
    m = world.model
    crate = m.geom("obstacle:crate").id
    yaw = math.radians(30.0)   # the box really is yawed: its frame is a rotation about z by 30 degrees
    assert np.allclose(world.data.geom_xmat[crate].reshape(3, 3)[:2, :2],
                       [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    rng = np.random.default_rng(7)
    directions = unit(rng, 400)
    caster = RayCaster(m, world.data, world.quad_body, directions, 30.0, rng=np.random.default_rng(0))
    seen = set()
    for _ in range(8):
        pose(world, (rng.uniform(4.0, 6.0), rng.uniform(4.0, 6.0), rng.uniform(0.8, 2.5)), random_quat(rng))
        scan = caster.scan()
        rotation = world.data.xmat[world.quad_body].reshape(3, 3)
        assert np.allclose(scan.origin, world.data.xpos[world.quad_body])
        assert np.allclose(scan.directions, directions @ rotation.T, atol=1e-15)
        for i in range(len(directions)):
            t, g = analytic(world, scan.origin, scan.directions[i])
            if t <= 30.0:
                assert scan.hit[i] and scan.geoms[i] == g, (i, t, g, scan.geoms[i])
                assert abs(scan.distances[i] - t) <= 1e-9, (i, scan.distances[i], t)
                seen.add(g)
            else:
                assert not scan.hit[i] and scan.distances[i] == math.inf and scan.geoms[i] == -1
    # Every kind of surface was met: the three solids and the floor.
    names = {m.geom(g).name for g in seen}
    assert {"obstacle:post", "obstacle:crate", "obstacle:ball", "floor"} <= names, names


def test_the_quad_never_sees_itself():
    world = world_of(SOLIDS)
    m = world.model
    # The airframe is one body: every geom under its root belongs to World.quad_body, so excluding that
    # one body excludes the whole airframe (visual hull, arms, rotors, collision cylinder).
    root = m.body_rootid[world.quad_body]
    tree = {g for g in range(m.ngeom) if m.body_rootid[m.geom_bodyid[g]] == root}
    assert tree == world.quad_geoms and len(tree) >= 9
    rng = np.random.default_rng(3)
    directions = unit(rng, 2000)
    caster = RayCaster(m, world.data, world.quad_body, directions, 30.0, rng=np.random.default_rng(0))
    for _ in range(5):
        pose(world, (5.0, 4.0, rng.uniform(0.5, 2.0)), random_quat(rng))
        scan = caster.scan()
        assert not set(scan.geoms.tolist()) & tree
        # From the same point without the exclusion the rays do hit the airframe (so it is the exclusion).
        geoms, dist = np.empty(len(directions), np.int32), np.empty(len(directions))
        mujoco.mj_multiRay(m, world.data, scan.origin, scan.directions.reshape(-1), None, 1, -1, geoms, dist,
                           None, len(directions), 30.0)
        assert set(geoms.tolist()) & tree


def test_a_sensor_body_with_child_geoms_is_refused():
    model = mujoco.MjModel.from_xml_string("""
        <mujoco><worldbody><body name="a"><freejoint/><geom size="0.1"/>
          <body name="rotor" pos="0.2 0 0"><geom size="0.05"/></body></body></worldbody></mujoco>""")
    with pytest.raises(ValueError, match="child bodies with geoms"):
        RayCaster(model, mujoco.MjData(model), model.body("a").id, [[1.0, 0, 0]], 5.0, rng=np.random.default_rng())


def test_the_pattern_tilts_with_the_attitude():
    world = world_of([])
    rays = depth_directions(5, 3, 60.0, 40.0, 0.0)
    centre = 7                                    # row 1, column 2: straight ahead
    assert np.allclose(rays[centre], (1.0, 0.0, 0.0))
    caster = RayCaster(world.model, world.data, world.quad_body, rays, 20.0, rng=np.random.default_rng(0))
    height, pitch = 1.5, math.radians(25.0)
    # Nose down by 25 degrees about the body's y axis (a positive rotation about y tips +x to -z).
    pose(world, (2.0, 5.0, height), (math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0))
    scan = caster.scan()
    assert np.allclose(scan.directions[centre], (math.cos(pitch), 0.0, -math.sin(pitch)))
    assert scan.geoms[centre] == world.model.geom("floor").id
    assert abs(scan.distances[centre] - height / math.sin(pitch)) <= 1e-9
    # Level, the same ray goes over the floor to nothing within range in an empty arena; yawed by 90
    # degrees it points along +y.
    pose(world, (2.0, 5.0, height), (1.0, 0.0, 0.0, 0.0))
    assert not caster.scan().hit[centre]
    pose(world, (2.0, 5.0, height), (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)))
    assert np.allclose(caster.scan().directions[centre], (0.0, 1.0, 0.0))


def test_points_and_ends():
    world = world_of(WALL)
    pose(world, (2.0, 5.0, 1.5), (1.0, 0.0, 0.0, 0.0))
    rays = lidar_directions(4, 20.0, 36)
    scan = RayCaster(world.model, world.data, world.quad_body, rays, 5.0, rng=np.random.default_rng(0)).scan()
    assert 0 < scan.hit.sum() < len(rays)
    assert scan.points.shape == (scan.hit.sum(), 3)
    assert np.allclose(scan.points[:, 0][scan.points[:, 0] > 5], 5.8)     # the wall's near face, x = 5.8
    assert np.allclose(np.linalg.norm(scan.points - scan.origin, axis=1), scan.distances[scan.hit])
    ends = scan.ends(5.0)
    assert np.allclose(ends[scan.hit], scan.points)
    assert np.allclose(np.linalg.norm(ends[~scan.hit] - scan.origin, axis=1), 5.0)
    assert np.all(np.isinf(scan.distances[~scan.hit])) and np.all(scan.geoms[~scan.hit] == -1)
    assert scan.distances.dtype == np.float64 and scan.geoms.dtype == np.int32 and scan.hit.dtype == bool


def test_nothing_beyond_range_returns():
    world = world_of(WALL)
    pose(world, (3.0, 5.0, 2.0), (1.0, 0.0, 0.0, 0.0))
    rays = depth_directions(16, 12, 87.0, 58.0, 0.0)
    far = RayCaster(world.model, world.data, world.quad_body, rays, 50.0, rng=np.random.default_rng(0)).scan()
    near = RayCaster(world.model, world.data, world.quad_body, rays, 3.5, rng=np.random.default_rng(0)).scan()
    assert far.hit.all() and (far.distances > 3.5).any() and (far.distances <= 3.5).any()
    assert np.array_equal(near.hit, far.distances <= 3.5)
    assert np.array_equal(near.distances[near.hit], far.distances[near.hit])


# --- patterns ---

@pytest.mark.parametrize("width,height,hfov,vfov", [(64, 48, 87.0, 58.0), (7, 5, 120.0, 30.0), (2, 2, 10.0, 170.0)])
def test_depth_pattern(width, height, hfov, vfov):
    rays = depth_directions(width, height, hfov, vfov, 0.0)
    assert rays.shape == (width * height, 3)
    assert np.allclose(np.linalg.norm(rays, axis=1), 1.0)
    image = rays.reshape(height, width, 3)
    # Corners at the field of view's edges: top-left is left (+y) and up (+z).
    for (i, j), (sy, sz) in {(0, 0): (1, 1), (0, -1): (-1, 1), (-1, 0): (1, -1), (-1, -1): (-1, -1)}.items():
        x, y, z = image[i, j]
        assert math.isclose(math.degrees(math.atan2(y, x)), sy * hfov / 2, abs_tol=1e-9)
        assert math.isclose(math.degrees(math.atan2(z, x)), sz * vfov / 2, abs_tol=1e-9)
    # A pinhole: pixels evenly spaced on the image plane x = 1 (tan-spaced in angle).
    plane = image / image[..., :1]
    assert np.allclose(np.diff(plane[..., 1], axis=1), -2 * math.tan(math.radians(hfov / 2)) / (width - 1))
    assert np.allclose(np.diff(plane[..., 2], axis=0), -2 * math.tan(math.radians(vfov / 2)) / (height - 1))


def test_depth_pitch_tilts_down():
    level = depth_directions(9, 7, 87.0, 58.0, 0.0)
    for pitch in (15.0, -10.0, 90.0):
        tilted = depth_directions(9, 7, 87.0, 58.0, pitch)
        p = math.radians(pitch)
        assert np.allclose(tilted[31], (math.cos(p), 0.0, -math.sin(p)))       # the centre pixel
        assert np.allclose(tilted @ tilted.T, level @ level.T)                  # a rigid turn of the pattern
        assert np.allclose(tilted[:, 1], level[:, 1])                           # about the y axis
        # Turned about y, every ray's angle in the x-z plane drops by the pitch.
        assert np.allclose(np.arctan2(tilted[:, 2], tilted[:, 0]), np.arctan2(level[:, 2], level[:, 0]) - p)


def test_lidar_pattern():
    channels, vfov, samples = 16, 30.0, 360
    rays = lidar_directions(channels, vfov, samples)
    assert rays.shape == (channels * samples, 3)
    assert np.allclose(np.linalg.norm(rays, axis=1), 1.0)
    rings = rays.reshape(channels, samples, 3)
    elevation = np.degrees(np.arcsin(rings[..., 2]))
    expected = [vfov / 2 - k * vfov / (channels - 1) for k in range(channels)]   # 15, 13, ..., -15
    assert np.allclose(elevation, np.array(expected)[:, None])
    azimuth = np.degrees(np.arctan2(rings[..., 1], rings[..., 0])) % 360.0
    assert np.allclose(azimuth, np.arange(samples)[None, :] * 360.0 / samples, atol=1e-9)
    one = lidar_directions(1, 30.0, 4)
    assert np.allclose(one, [(1, 0, 0), (0, 1, 0), (-1, 0, 0), (0, -1, 0)], atol=1e-15)


def test_defaults_are_the_documented_sensors():
    assert (DEPTH["width"], DEPTH["height"], DEPTH["hfov"], DEPTH["vfov"], DEPTH["pitch"]) == (64, 48, 87.0, 58.0, 0.0)
    assert (DEPTH["range"], DEPTH["rate"], DEPTH["noise"], DEPTH["dropout"]) == (8.0, 20.0, 0.01, 0.01)
    assert (LIDAR["channels"], LIDAR["vfov"], LIDAR["azimuth_samples"]) == (16, 30.0, 360)
    assert (LIDAR["range"], LIDAR["rate"], LIDAR["noise"], LIDAR["dropout"]) == (15.0, 10.0, 0.003, 0.0)


@pytest.mark.parametrize("call", [
    lambda: depth_directions(0, 4, 60, 40, 0), lambda: depth_directions(4, 4.5, 60, 40, 0),
    lambda: depth_directions(4, 4, 180, 40, 0), lambda: depth_directions(4, 4, 60, 0, 0),
    lambda: depth_directions(4, 4, 60, 40, 91), lambda: lidar_directions(16, -1, 360),
    lambda: lidar_directions(16, 30, 0), lambda: lidar_directions(True, 30, 8),
])
def test_bad_patterns_are_refused(call):
    with pytest.raises(ValueError):
        call()


def test_bad_casters_are_refused():
    world = world_of([])
    m, d, b = world.model, world.data, world.quad_body
    for args, kw in [(([[1, 0]], 5.0), {}), (([[0, 0, 0]], 5.0), {}), (([[1, 0, 0]], 0.0), {}),
                     (([[1, 0, 0]], math.inf), {}), (([[1, 0, 0]], 5.0), {"noise": -0.1}),
                     (([[1, 0, 0]], 5.0), {"dropout": 1.5}), (([[1, 0, 0]], 5.0), {"quantum": -1.0})]:
        with pytest.raises(ValueError):
            RayCaster(m, d, b, *args, rng=np.random.default_rng(), **kw)
    with pytest.raises(TypeError):
        RayCaster(m, d, b, [[1, 0, 0]], 5.0, rng=0)


# --- noise models ---

def wall_scans(count, **noise):
    """`count` scans of the wall from one pose, with the noise-free distances of the same rays."""
    world = world_of(WALL)
    pose(world, (3.0, 5.0, 2.0), (1.0, 0.0, 0.0, 0.0))
    rays = depth_directions(64, 48, 87.0, 58.0, 0.0)
    truth = RayCaster(world.model, world.data, world.quad_body, rays, 8.0, rng=np.random.default_rng(0)).scan()
    caster = RayCaster(world.model, world.data, world.quad_body, rays, 8.0, rng=np.random.default_rng(11),
                       **noise)
    assert truth.hit.all()
    return truth, [caster.scan() for _ in range(count)]


def test_range_noise_is_proportional_to_the_range():
    sigma = 0.01
    truth, scans = wall_scans(4, noise=sigma)
    rel = np.concatenate([(s.distances - truth.distances) / truth.distances for s in scans])
    n = len(rel)
    assert n == 4 * 3072 and all(s.hit.all() for s in scans)
    # The sample variance's 99.9 % interval (chi-square with n - 1 degrees of freedom), and the mean's.
    var = rel.var(ddof=1)
    lo, hi = chi2.ppf([0.0005, 0.9995], n - 1) / (n - 1)
    assert lo <= var / sigma**2 <= hi, var / sigma**2
    assert abs(rel.mean()) <= 3.3 * sigma / math.sqrt(n)
    # Proportional, not constant: the absolute error grows with the range (near rays against far rays).
    err = np.concatenate([s.distances - truth.distances for s in scans])
    d = np.tile(truth.distances, 4)
    assert err[d > np.median(d)].std() > 1.1 * err[d <= np.median(d)].std()


def test_dropout_share_is_within_its_binomial_interval():
    p = 0.05
    truth, scans = wall_scans(5, dropout=p)
    lost = sum(int((~s.hit).sum()) for s in scans)
    ci = binomtest(lost, 5 * 3072, p).proportion_ci(0.999, method="wilson")
    assert ci.low <= p <= ci.high, (lost, ci)
    for s in scans:   # a dropped return is no return; the others are exact
        assert np.all(np.isinf(s.distances[~s.hit])) and np.all(s.geoms[~s.hit] == -1)
        assert np.array_equal(s.distances[s.hit], truth.distances[s.hit])


def test_quantisation():
    q = 0.05
    truth, (scan,) = wall_scans(1, quantum=q)
    steps = scan.distances / q
    assert np.allclose(steps, np.round(steps), atol=1e-9)
    assert np.all(np.abs(scan.distances - truth.distances) <= q / 2 + 1e-12)
    assert len(np.unique(scan.distances)) < len(np.unique(truth.distances))


def test_seeds_and_a_fixed_number_of_draws():
    world = world_of(WALL)
    rays = depth_directions(32, 24, 87.0, 58.0, 0.0)

    def scans(seed, **noise):
        caster = RayCaster(world.model, world.data, world.quad_body, rays, 8.0, rng=np.random.default_rng(seed),
                           **noise)
        return caster, [caster.scan() for _ in range(2)]

    pose(world, (3.0, 5.0, 2.0), (1.0, 0.0, 0.0, 0.0))
    _, a = scans(5, noise=0.01, dropout=0.1)
    _, b = scans(5, noise=0.01, dropout=0.1)
    _, c = scans(6, noise=0.01, dropout=0.1)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.distances, y.distances) and np.array_equal(x.geoms, y.geoms)
    assert not np.array_equal(a[0].distances, c[0].distances)
    assert not np.array_equal(a[0].distances, a[1].distances)
    # Two scans draw 2 x (N normals + N uniforms), whatever is on and whatever the rays hit: facing the
    # wall or the empty sky, noise-free or noisy.
    reference = np.random.default_rng(5)
    for _ in range(2):
        reference.standard_normal(len(rays))
        reference.random(len(rays))
    for noise, up in [({}, False), ({"noise": 0.01, "dropout": 0.1}, False), ({"quantum": 0.1}, True)]:
        pose(world, (3.0, 5.0, 2.0), (1.0, 0.0, 0.0, 0.0) if not up else (math.cos(-math.pi / 4), 0.0,
                                                                            math.sin(-math.pi / 4), 0.0))
        caster, done = scans(5, **noise)
        assert done[0].hit.any() != up
        assert caster.rng.bit_generator.state == reference.bit_generator.state


# --- the kernels ---

def test_the_ray_kernels_equal_numpy_and_interpreted():
    """returns and ends against the numpy they replaced (the scan's formulas, op for op), compiled and
    interpreted, on random casts: misses (-1), hits beyond range, every sensor model on and off."""
    reference = interpreted(krays)
    rng = np.random.default_rng(5)
    for trial in range(12):
        n, reach = int(rng.integers(1, 400)), 8.0
        geoms = np.where(rng.random(n) < 0.3, -1, rng.integers(0, 9, n)).astype(np.int32)
        raw = np.where(geoms >= 0, rng.uniform(0, 1.2 * reach, n), -1.0)
        z, u = rng.standard_normal(n), rng.random(n)
        noise, dropout, quantum = [(0.0, 0.0, 0.0), (0.01, 0.1, 0.0), (0.05, 0.5, 0.1)][trial % 3]
        hit = (geoms >= 0) & (raw <= reach) & (u >= dropout)
        dist = raw + noise * raw * z
        if quantum > 0:
            dist = np.round(dist / quantum) * quantum
        dist = np.where(hit, np.clip(dist, 0.0, reach), np.inf)
        origin, directions = rng.normal(size=3), rng.normal(size=(n, 3))
        want_ends = origin + np.where(hit, dist, reach)[:, None] * directions
        for k in (krays, reference):
            g, d, h = geoms.copy(), raw.copy(), np.empty(n, bool)
            k.returns(g, d, z, u, reach, noise, dropout, quantum, h)
            assert np.array_equal(h, hit) and np.array_equal(d, dist) and np.array_equal(g, np.where(hit, geoms, -1))
            out = np.empty((n, 3))
            k.ends(origin, directions, d, h, reach, out)
            assert np.array_equal(out, want_ends)


def test_the_kept_returns_kernel_equals_numpy_and_interpreted():
    """kept_returns against the numpy it replaced in the pipeline (ends, then the returns' rows whose height is
    within [floor, top], in ray order), compiled and interpreted; a return exactly at floor or top is kept."""
    reference = interpreted(krays)
    rng = np.random.default_rng(8)
    for trial in range(12):
        n, reach = int(rng.integers(1, 400)), 8.0
        origin, directions = rng.normal(size=3), rng.normal(size=(n, 3))
        hit = rng.random(n) < 0.6
        dist = np.where(hit, rng.uniform(0, reach, n), np.inf)
        floor, top = sorted(rng.uniform(-3, 3, 2))
        ends = np.empty((n, 3))
        krays.ends(origin, directions, dist, hit, reach, ends)
        if trial % 2 and hit.any():          # returns exactly at the bounds
            i = np.flatnonzero(hit)
            floor, top = ends[i[0], 2], max(ends[i[-1], 2], ends[i[0], 2])
        rays = np.flatnonzero(hit)
        rays = rays[(ends[rays, 2] >= floor) & (ends[rays, 2] <= top)]
        for k in (krays, reference):
            out, got_rays, got_points = np.empty((n, 3)), np.empty(n, np.int64), np.empty((n, 3))
            m = k.kept_returns(origin, directions, dist, hit, reach, floor, top, out, got_rays, got_points)
            assert np.array_equal(out, ends)
            assert np.array_equal(got_rays[:m], rays) and np.array_equal(got_points[:m], ends[rays])
