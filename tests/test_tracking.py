"""Tracking (quadplan/perception/tracking.py, kernels in quadplan/kernels/clusters.py).

The clusters against scipy's single linkage (an independent O(N^2) reference) and compiled against
interpreted; the filter against a textbook 6-state Kalman filter written here in matrices; tracks of
scripted movers sampled as a sensor sees them (rays cast at a cylinder in closed form, the near side
only, range-proportional noise) against their truth; and tracks of a `crossing` world's movers from
real MuJoCo depth scans (quadplan.perception.rays).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.cluster.hierarchy import fcluster, linkage

from quadplan.kernels import clusters as kclusters
from quadplan.kernels import interpreted
from quadplan.perception.rays import DEPTH, RayCaster, depth_directions
from quadplan.perception.tracking import Tracker, cluster
from quadplan.worlds.families import generate
from quadplan.worlds.geometry import solid_distance
from quadplan.worlds.world import build_world

reference = interpreted(kclusters)
RATE = 20.0                      # Hz, the scans
STEP = math.radians(1.4)         # a 64-pixel row over 90 degrees
SENSOR = np.array([0.0, 0.0, 1.0])


def same_partition(a, b) -> bool:
    """Whether labelings a and b group the points alike (a bijection between their labels)."""
    pairs = set(zip(a.tolist(), b.tolist(), strict=True))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def clouds(rng):
    """Random clouds of several kinds: uniform, clumped, on a line (chains), with duplicates."""
    yield rng.uniform(0, 3, (300, 3))
    centres = rng.uniform(-5, 5, (8, 3))
    yield (centres[rng.integers(0, 8, 400)] + rng.normal(0, 0.2, (400, 3)))
    yield np.column_stack([np.cumsum(rng.uniform(0, 0.5, 200)), rng.normal(0, 0.05, (200, 2))])
    p = rng.uniform(-1, 1, (100, 3))
    yield np.concatenate([p, p[:30]])


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("link", [0.1, 0.3, 0.7])
def test_clusters_are_single_linkage_at_link(seed, link):
    rng = np.random.default_rng(seed)
    for points in clouds(rng):
        labels = cluster(points, link)
        truth = fcluster(linkage(points, "single"), t=link, criterion="distance")
        assert same_partition(labels, truth)
        assert 1 < labels.max() + 1 < len(points) or link == 0.7      # neither all one nor all apart
        first = [int(np.flatnonzero(labels == k)[0]) for k in range(labels.max() + 1)]
        assert first == sorted(first)                                # numbered by first point


def test_clusters_at_exactly_link_apart_across_cells():
    """Pairs `link` apart up to rounding (some joined, some just beyond, by the kernel's own rounded arithmetic),
    along the axes and in random directions, so from cells of every offset: joined or not as single linkage
    by brute force says, compiled and interpreted (the cells' and the bounding boxes' pruning must never drop
    a pair at the limit)."""
    rng = np.random.default_rng(21)
    link = 0.3
    outcomes = set()
    for trial in range(90):
        base = rng.uniform(-2, 2, 3)
        direction = np.eye(3)[trial // 3 % 3] if trial % 3 == 0 else rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        other = base + link * direction
        d = other - base
        outcomes.add(float(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) <= link * link)
        points = np.vstack([base, base + rng.uniform(-0.05, 0.05, (5, 3)), other, other + 2 * link * direction])
        within = np.array([[float(np.sum((p - q) ** 2)) <= link * link for q in points] for p in points])
        for k in range(len(points)):            # single linkage: the transitive closure of the pairs within link
            within |= within[:, [k]] & within[[k], :]
        for module in (kclusters, reference):
            labels = module.label(points, link)
            assert np.array_equal(labels[:, None] == labels[None, :], within), trial
    assert outcomes == {True, False}


def test_the_cluster_kernels_compiled_equal_interpreted():
    rng = np.random.default_rng(7)
    for points in clouds(rng):
        a, b = kclusters.label(points, 0.3), reference.label(points, 0.3)
        assert np.array_equal(a, b)
        count = int(a.max()) + 1
        for push in (0.0, math.pi / 4):
            fast = kclusters.extents(points, a, count, np.array([-6.0, 1.0, 0.5]), push)
            slow = reference.extents(points, a, count, np.array([-6.0, 1.0, 0.5]), push)
            for x, y in zip(fast, slow, strict=True):
                assert x.dtype == y.dtype and np.array_equal(x, y)


def split_reference(points, labels, count, axes, radii, link):
    """The split in numpy (the tracker's before its kernel): each point's gap to every track, the clusters that
    reach two or more, their points by least gap, the extra holders' labels from `count` on."""
    labels = labels.copy()
    gap = np.linalg.norm(points[:, None, :2] - axes[None], axis=2) - radii
    near = gap <= link
    for c in np.unique(labels[near.any(axis=1)]):
        inside = np.flatnonzero(labels == c)
        holders = np.flatnonzero(near[inside].any(axis=0))
        if len(holders) < 2:
            continue
        owner = holders[np.argmin(gap[np.ix_(inside, holders)], axis=1)]
        for h in holders[1:]:
            labels[inside[owner == h]] = count
            count += 1
    return labels, count


def test_the_split_kernel_equals_numpy_and_interpreted():
    rng = np.random.default_rng(11)
    for trial in range(40):
        points = rng.uniform(0, 3, (int(rng.integers(0, 300)), 3))
        if trial % 4 == 0:
            points = np.round(points, 1)            # ties between tracks' gaps
        labels = kclusters.label(points, 0.3)
        count = int(labels.max()) + 1 if len(labels) else 0
        m = int(rng.integers(1, 6))
        axes = rng.uniform(0, 3, (m, 2)) if trial % 4 else np.round(rng.uniform(0, 3, (m, 2)), 1)
        radii = rng.uniform(0, 0.6, m) if trial % 4 else np.full(m, 0.2)
        want, total = split_reference(points, labels, count, axes, radii, 0.3)
        for k in (kclusters, reference):
            got = labels.copy()
            assert k.split(points, got, count, axes, radii, 0.3) == total
            assert np.array_equal(got, want)


def test_the_span_kernel():
    rng = np.random.default_rng(3)
    for points in clouds(rng):
        assert kclusters.span(points) == reference.span(points) == float(np.max(np.ptp(points, axis=0)))
    assert kclusters.span(np.zeros((0, 3))) == reference.span(np.zeros((0, 3))) == 0.0
    for bad in (np.nan, np.inf, -np.inf):
        points = rng.uniform(0, 1, (5, 3))
        points[3, 1] = bad
        assert kclusters.span(points) == reference.span(points) == -1.0


def test_cluster_edge_cases():
    assert cluster(np.zeros((0, 3)), 0.3).shape == (0,)
    assert cluster(np.zeros((1, 3)), 0.3).tolist() == [0]
    # points exactly link apart chain; a hair more does not (the cells' boundaries do not matter)
    line = np.array([[0.0, 0, 0], [0.25, 0, 0], [0.5, 0, 0], [0.75 + 1e-9, 0, 0]])
    assert cluster(line, 0.25).tolist() == [0, 0, 0, 1]
    far = np.array([[0.0, 0, 0], [1e4, 0, 0], [1e4, 0.1, 0]])
    assert cluster(far, 0.3).tolist() == [0, 1, 1]
    for bad in (np.zeros((3, 2)), np.array([[0.0, 0, np.nan]])):
        with pytest.raises(ValueError, match="cluster: points"):
            cluster(bad, 0.3)
    with pytest.raises(ValueError, match="cluster: link"):
        cluster(np.zeros((2, 3)), 0.0)
    with pytest.raises(ValueError, match="cluster: the points span more than"):      # 2**21 cells an axis
        cluster(np.array([[0.0, 0, 0], [1e6, 0, 0]]), 0.3)


def test_the_extents_of_a_cluster():
    """Centroid, horizontal radius and half-height around it, by hand; the push along the line of sight by
    push x sqrt(3) x the points' standard deviation across it."""
    pts = np.array([[2.0, 0, 0], [2.0, 1, 0], [2.0, 0, 1], [2.0, 1, 1]])
    centres, sizes, radii, half = kclusters.extents(pts, np.zeros(4, np.int64), 1, np.zeros(3), 0.0)
    assert np.allclose(centres, [[2.0, 0.5, 0.5]]) and sizes.tolist() == [4]
    assert np.allclose(radii, [0.5]) and np.allclose(half, [0.5])
    origin = np.array([2.0 - 3.0, 0.5 - 4.0, 7.0])          # the line of sight along (3, 4) / 5
    centres, _, radii, _ = kclusters.extents(pts, np.zeros(4, np.int64), 1, origin, 0.5)
    # across (-4, 3) / 5 the points lie in two pairs 3/5 apart: std 0.3, a half-width of sqrt(3) x that
    across = math.sqrt(3) * 0.3
    assert np.allclose(centres, [[2.0 + 0.5 * across * 3 / 5, 0.5 + 0.5 * across * 4 / 5, 0.5]])


# --- the scripted movers, seen by a sensor --------------------------------------------------------------


def hit_distance(sensor, u, centre, radius):
    """The horizontal distance along unit u (2,) from the sensor to an upright cylinder's side: the nearest
    root of |o + s u - c|^2 = r^2, or inf."""
    rel = np.asarray(centre[:2], float) - sensor[:2]
    b = float(u @ rel)
    disc = b * b - (float(rel @ rel) - radius * radius)
    return b - math.sqrt(disc) if disc >= 0 and b > 0 else math.inf


def cylinder_points(centre, radius, z_lo, z_hi, noise, rng, sensor=SENSOR, others=()):
    """The points a scanner at `sensor` gets from an upright cylinder: rays every STEP in azimuth and
    elevation (a grid fixed in the world), each hitting the cylinder's side (hit_distance), kept where the
    hit's height is on the cylinder and no other cylinder ((centre, radius) in `others`) is nearer on the
    same azimuth; range noise of std noise x range."""
    rel = np.asarray(centre[:2], float) - sensor[:2]
    d = float(np.hypot(*rel))
    bearing, half = math.atan2(rel[1], rel[0]), math.asin(radius / d)
    out = []
    for phi in np.arange(math.ceil((bearing - half) / STEP), math.floor((bearing + half) / STEP) + 1) * STEP:
        u = np.array([math.cos(phi), math.sin(phi)])
        s = hit_distance(sensor, u, centre, radius)
        if not s < min([hit_distance(sensor, u, c, r) for c, r in others], default=math.inf):
            continue
        lo, hi = math.atan2(z_lo - sensor[2], s), math.atan2(z_hi - sensor[2], s)
        for theta in np.arange(math.ceil(lo / STEP), math.floor(hi / STEP) + 1) * STEP:
            reach = s / math.cos(theta) * (1 + noise * rng.standard_normal())
            out.append(sensor + reach * np.array([math.cos(theta) * u[0], math.cos(theta) * u[1], math.sin(theta)]))
    return np.array(out).reshape(-1, 3)


def turning_path(t):
    """A mover at 1 m/s: 2 s along +y from (4, -2), then a quarter turn to the left at 1 rad/s (radius
    1 m), then along -x. (position (2,), velocity (2,))."""
    if t <= 2.0:
        return np.array([4.0, -2.0 + t]), np.array([0.0, 1.0])
    a = t - 2.0
    if a <= math.pi / 2:
        return (np.array([3.0 + math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)]))
    return np.array([3.0 - (a - math.pi / 2), 1.0]), np.array([-1.0, 0.0])


def still(x, y):
    return lambda t: (np.array([x, y]), np.zeros(2))


def run(tracker, movers, duration, noise=0.01, seed=0, with_origin=True, sensor=lambda t: SENSOR):
    """Scan the movers ((path, radius) each; path(t) -> position (2,), velocity (2,)) from sensor(t) at RATE
    for `duration` s; yield (t, truths [(position (3,), velocity (3,), points seen)], moving mask, points)."""
    rng = np.random.default_rng(seed)
    for n in range(int(duration * RATE) + 1):
        t = n / RATE
        origin = sensor(t)
        at = [(path(t), radius) for path, radius in movers]
        truths, clouds_ = [], []
        for m, ((p, v), radius) in enumerate(at):
            others = [(q, r) for k, ((q, _), r) in enumerate(at) if k != m]
            clouds_.append(cylinder_points(p, radius, 0.5, 1.5, noise, rng, origin, others))
            truths.append((np.array([p[0], p[1], 1.0]), np.array([v[0], v[1], 0.0]), len(clouds_[-1])))
        points = np.concatenate(clouds_)
        mask = tracker.update(t, points, origin=origin if with_origin else None)
        yield t, truths, mask, points


def nearest(tracks, position):
    return min(tracks, key=lambda k: float(np.linalg.norm(k.position - position)))


def test_a_turning_mover_is_tracked_within_the_bounds():
    tracker = Tracker()
    pos_err, vel_err, ids = [], [], set()
    for t, [(p, v, _)], mask, points in run(tracker, [(turning_path, 0.3)], 5.0):
        assert len(points) > 20
        [track] = tracker.tracks(t)
        ids.add(track.id)
        if track.settled:
            assert track.moving and mask.all()
            pos_err.append(np.linalg.norm(track.position - p))
            vel_err.append(np.linalg.norm(track.velocity - v))
        else:
            assert not mask.any()
    assert ids == {0} and len(pos_err) > 90
    assert 5 <= 101 - len(pos_err) <= 7           # settled once its velocity std is <= moving_speed: 6 scans
    pos_rms, vel_rms = math.sqrt(np.mean(np.square(pos_err))), math.sqrt(np.mean(np.square(vel_err)))
    assert pos_rms <= 0.05 and vel_rms <= 0.2, (pos_rms, vel_rms)      # the circle fit: 0.017 m, 0.12 m/s
    assert 0.25 <= track.radius <= 0.45 and 0.45 <= track.half_height <= 0.6


def test_the_centre_correction_removes_the_near_side_bias():
    """Without the sensor's origin the centroid lies about pi/4 r = 0.24 m toward the sensor; with it, under
    0.04 m. Across the line of sight the ray grid's phase shifts the points by up to half a spacing (0.06 m
    at 5 m)."""
    def errors(with_origin):
        tracker = Tracker()
        out = []
        for t, [(p, _, _)], _, _ in run(tracker, [(still(5.0, 0.0), 0.3)], 2.0, with_origin=with_origin):
            out.append(tracker.tracks(t)[0].position - p)
        return np.mean(out, axis=0)
    bias, corrected = errors(False), errors(True)
    assert -0.3 < bias[0] < -0.15 and abs(bias[1]) < 0.07
    assert abs(corrected[0]) < 0.04 and abs(corrected[1]) < 0.07 and abs(corrected[2]) < 0.02


def test_the_circle_fit_finds_the_centre_of_a_cylinder_seen_close():
    """From 1.0 m a 0.3 m cylinder shows less than its half (the tangents at 73 degrees from the line of
    sight) to a camera's rays; the pushed centroid then lies over 0.05 m short of the axis, the circle fit of
    one scan (its radius free, held by a light prior: the extent about the pushed centre) within 0.035 m, and
    its radius within 0.035 m of the truth."""
    sensor = np.array([0.0, 0.0, 1.0])
    rng = np.random.default_rng(5)
    for bearing in np.linspace(0.0, 1.0, 5):
        centre = 1.0 * np.array([math.cos(bearing), math.sin(bearing)])
        points = cylinder_points(centre, 0.3, 0.5, 1.5, 0.01, rng, sensor)
        labels = np.zeros(len(points), np.int64)
        pushed, _, radii, _ = kclusters.extents(points, labels, 1, sensor, math.pi / 4)
        fitted = pushed.copy()
        [r] = kclusters.fit_circles(points, labels, 1, fitted, radii, 0.1, sensor, 5)
        slow = pushed.copy()
        assert reference.fit_circles(points, labels, 1, slow, radii, 0.1, sensor, 5) == pytest.approx([r])
        assert np.allclose(slow, fitted)
        assert np.linalg.norm(pushed[0, :2] - centre) > 0.05
        assert np.linalg.norm(fitted[0, :2] - centre) < 0.035 and abs(r - 0.3) < 0.035, (bearing, fitted, r)


def test_a_track_settles_when_its_velocity_is_known():
    """A track's points wait (neither moving nor still) until its velocity std is at most moving_speed, or has
    stopped falling: at 20 Hz with the default noise, 6 scans; with a filter whose steady std stays above
    moving_speed, when it is steady."""
    pts = cylinder_points(np.array([3.0, 0.0]), 0.3, 0.5, 1.5, 0.0, np.random.default_rng(0))
    for tracker, settles in ((Tracker(), 6), (Tracker(accel_std=20.0), None)):
        for n in range(40):
            tracker.update(n / RATE, pts, origin=SENSOR)
            [track] = tracker.tracks(n / RATE)
            if track.settled:
                break
        assert not track.moving
        if settles is not None:
            assert track.hits == settles
        else:
            assert track.settled and tracker.confirm <= track.hits < 40   # its std never gets to 0.3 m/s


def test_a_static_cluster_is_never_moving():
    tracker = Tracker()
    for t, _, mask, _ in run(tracker, [(still(3.0, 1.0), 0.3)], 10.0, noise=0.02):
        assert not mask.any()
        [track] = tracker.tracks(t)
        assert not track.moving and track.id == 0
    assert track.hits == 201 and np.linalg.norm(track.velocity) < 0.1


def test_without_vertical_a_cluster_only_climbing_is_not_moving():
    """A 2-D world's tracker (vertical=False) judges motion by the horizontal speed: a static pillar whose seen
    part slides up the view does not become a mover; a 3-D world's does count the climb (a thrown ball)."""
    rng = np.random.default_rng(3)
    trackers = {True: Tracker(), False: Tracker(vertical=False)}
    for n in range(20):
        t = n / RATE
        points = cylinder_points((3.0, 1.0), 0.3, 0.5 + 1.0 * t, 1.5 + 1.0 * t, 0.01, rng)
        masks = {v: k.update(t, points, origin=SENSOR) for v, k in trackers.items()}
    assert masks[True].all() and not masks[False].any()
    [climbing], [still_] = trackers[True].tracks(t), trackers[False].tracks(t)
    assert climbing.moving and not still_.moving and climbing.velocity[2] == pytest.approx(1.0, abs=0.2)


@pytest.mark.parametrize("with_origin", [True, False])
def test_a_static_cylinder_flown_past_settles_still(with_origin):
    """The sensor flies past a static cylinder at 2 m/s, 2.5 m off. The centroid's bias turns with the line
    of sight, and the corrected centre jitters by a few cm as the rays' grid slides over the cylinder
    (5-7 rays across it), so the velocity of 3 updates can read above moving_speed for a scan; from the
    tenth update on the track is still and, with the correction, on the cylinder (within 0.1 m)."""
    tracker = Tracker()
    moving = 0
    for t, [(p, _, _)], mask, _ in run(tracker, [(still(4.0, 0.0), 0.3)], 3.0, with_origin=with_origin,
                                       sensor=lambda t: np.array([1.0 + 2.0 * t, -2.5, 1.0])):
        [track] = tracker.tracks(t)
        assert track.id == 0 and mask.all() == track.moving and not (mask.any() and not mask.all())
        moving += track.moving
        if track.hits >= 10:
            assert not track.moving and np.linalg.norm(track.velocity) < 0.25
            if with_origin:
                assert np.linalg.norm(track.position[:2] - p[:2]) < 0.1
    assert moving <= 2


def test_two_movers_crossing_keep_their_ids():
    """Two movers whose paths cross at right angles through (5, 0), 1.0 m apart at the closest, the near
    one hiding the far one for a third of a second after that: while both are in view each has a track on it,
    the two distinct, and each keeps its id through the occlusion."""
    def diagonal(ux, uy, delay):
        return lambda t: (np.array([5.0, 0.0]) + (t - 2.0 - delay) * np.array([ux, uy]), np.array([ux, uy]))
    h = math.sqrt(0.5)
    movers = [(diagonal(h, h, 0.0), 0.3), (diagonal(h, -h, math.sqrt(2.0)), 0.3)]
    tracker = Tracker()
    first, both_seen, hidden = {}, 0, 0
    for t, truths, _, _ in run(tracker, movers, 5.0):
        if min(seen for _, _, seen in truths) < 10 or t < 0.2:
            hidden += t >= 0.2
            continue
        both_seen += 1
        tracks = tracker.tracks(t)
        on = [nearest(tracks, p) for p, _, _ in truths]
        for m, ((p, _, _), track) in enumerate(zip(truths, on, strict=True)):
            assert np.linalg.norm(track.position - p) < 0.3, (t, m)
            assert first.setdefault(m, track.id) == track.id, (t, m)
        assert on[0].id != on[1].id
    assert both_seen > 80 and hidden >= 5


def test_two_movers_passing_closer_than_link_stay_apart():
    """Two movers side by side at the same range close in to 0.06 m apart (surface to surface) and part:
    their points form one cluster for about a second, which is split between their tracks, so that both
    stay tracked (within 0.3 m at every scan), keep their ids and their velocity RMS error stays <= 0.3 m/s."""
    def lane(side):
        return lambda t: (np.array([3.0 + 0.5 * t, side * (0.33 + 0.25 * (t - 2) ** 2)]),
                          np.array([0.5, side * 0.5 * (t - 2)]))
    tracker = Tracker()
    first, vel_err, merged = {}, [], 0
    for t, truths, _, points in run(tracker, [(lane(1), 0.3), (lane(-1), 0.3)], 4.0):
        merged += len(set(cluster(points, tracker.link).tolist())) == 1
        if t < 0.3:
            continue
        tracks = tracker.tracks(t)
        for m, (p, v, _) in enumerate(truths):
            track = nearest(tracks, p)
            assert np.linalg.norm(track.position[:2] - p[:2]) < 0.3, (t, m)
            assert first.setdefault(m, track.id) == track.id, (t, m)
            vel_err.append(np.linalg.norm(track.velocity - v))
    assert merged >= 15 and first[0] != first[1]
    assert math.sqrt(np.mean(np.square(vel_err))) <= 0.3


def test_an_unseen_track_is_dropped_after_miss_time():
    tracker = Tracker(miss_time=0.5)
    pts = cylinder_points(np.array([3.0, 0.0]), 0.3, 0.5, 1.5, 0.0, np.random.default_rng(0))
    tracker.update(0.0, pts)
    tracker.update(0.05, pts)
    assert [k.hits for k in tracker.tracks(0.05)] == [2]
    tracker.update(0.3, np.zeros((0, 3)))
    assert len(tracker.tracks(0.55)) == 1 and tracker.tracks(0.551) == []
    tracker.update(0.6, pts + [0.0, 0.0, 0.0])                      # back, but as a new track
    assert [(k.id, k.hits) for k in tracker.tracks(0.6)] == [(1, 1)]


def test_small_clusters_are_ignored_and_the_mask_is_per_point():
    tracker = Tracker(min_points=3)
    blob = cylinder_points(np.array([3.0, 0.0]), 0.3, 0.5, 1.5, 0.0, np.random.default_rng(0))
    speck = np.array([[0.0, 5.0, 1.0], [0.0, 5.1, 1.0]])          # two points: too few
    for n in range(6):
        mask = tracker.update(n / RATE, np.concatenate([blob + [0.0, n / RATE, 0.0], speck]))
    assert len(tracker.tracks(n / RATE)) == 1
    assert mask[:len(blob)].all() and not mask[len(blob):].any()


def test_the_filter_is_the_textbook_kalman_filter():
    """The track's estimate equals a 6-state constant-velocity Kalman filter in matrices, fed the same
    centroids at irregular times (no origin, so the measurement is the centroid itself)."""
    accel_std, meas_std = 1.5, 0.07
    tracker = Tracker(accel_std=accel_std, meas_std=meas_std, gate=2.0)
    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(0.02, 0.15, 25))
    blob = rng.normal(0, 0.05, (12, 3))
    x, P = None, None
    for t_prev, t in zip(np.concatenate([[np.nan], times[:-1]]), times, strict=True):
        z = np.array([1.0 + 0.8 * t, -0.5 * t, 1.0]) + rng.normal(0, 0.03, 3)
        points = z + blob - blob.mean(axis=0)
        tracker.update(float(t), points)
        z = points.mean(axis=0)
        if x is None:
            x = np.concatenate([z, np.zeros(3)])
            P = np.diag([meas_std ** 2] * 3 + [4.0] * 3)
        else:
            dt = t - t_prev
            F = np.eye(6)
            F[:3, 3:] = dt * np.eye(3)
            G = np.vstack([dt * dt / 2 * np.eye(3), dt * np.eye(3)])
            x, P = F @ x, F @ P @ F.T + accel_std ** 2 * G @ G.T
            H = np.hstack([np.eye(3), np.zeros((3, 3))])
            S = H @ P @ H.T + meas_std ** 2 * np.eye(3)
            K = P @ H.T @ np.linalg.inv(S)
            x, P = x + K @ (z - H @ x), (np.eye(6) - K @ H) @ P
        [track] = tracker.tracks(float(t))
        assert np.allclose(track.position, x[:3], atol=1e-12) and np.allclose(track.velocity, x[3:], atol=1e-12)
    assert track.hits == 25 and track.moving


def test_tracking_is_deterministic():
    def history():
        tracker = Tracker()
        out = []
        for t, _, mask, _ in run(tracker, [(turning_path, 0.3)], 2.0, seed=4):
            out.append((mask.tolist(), [(k.id, k.position.tolist(), k.velocity.tolist(), k.radius)
                                        for k in tracker.tracks(t)]))
        return out
    assert history() == history()


def test_bad_input():
    with pytest.raises(ValueError, match="Tracker: gate"):
        Tracker(gate=-1.0)
    with pytest.raises(ValueError, match="Tracker: confirm"):
        Tracker(confirm=0)
    tracker = Tracker()
    tracker.update(1.0, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="Tracker.update: time"):
        tracker.update(0.5, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="Tracker.update: points"):
        tracker.update(2.0, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="Tracker.update: origin"):
        tracker.update(2.0, np.zeros((4, 3)), origin=np.zeros(2))


def test_the_movers_of_a_crossing_world_tracked_from_depth_scans():
    """Real MuJoCo scans: `crossing` seed 0, the quad hovering at the start facing the goal, the default
    depth camera (64 x 48, range noise and dropout) at 20 Hz for 12 s while both movers cross its view.
    The points off the floor and off the static obstacles (their true geometry) go to the tracker. Every
    mover in view (10 returns or more) has a confirmed moving track on it, but for the first scans of
    its view (a track is reported once settled, 6 scans); every track is on a mover; the tracks' horizontal
    position RMS error <= 0.1 m and their velocity RMS error <= 0.25 m/s (the movers are prisms taller than
    the view, so their centre's height is not seen)."""
    scenario = generate("crossing", 0)
    world = build_world(scenario)
    start, goal = np.array([*scenario.start, scenario.start_altitude]), np.array(scenario.goal)
    yaw = math.atan2(goal[1] - start[1], goal[0] - start[0])
    world.data.qpos[world.qpos_adr:world.qpos_adr + 7] = [*start, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    camera = RayCaster(world.model, world.data, world.quad_body,
                       depth_directions(64, 48, DEPTH["hfov"], DEPTH["vfov"], DEPTH["pitch"]), DEPTH["range"],
                       noise=DEPTH["noise"], dropout=DEPTH["dropout"], rng=np.random.default_rng(0))
    statics = [h.spec for h in world.obstacles if h.mocap_id < 0]
    tracker = Tracker()
    pos_err, vel_err, in_view, untracked = [], [], 0, 0
    for n in range(int(12 * RATE)):
        t = n / RATE
        world.move_obstacles(t)
        mujoco.mj_forward(world.model, world.data)
        scan = camera.scan()
        points = scan.points
        keep = points[:, 2] > 0.1
        for o in statics:
            keep &= solid_distance(points, o.shape, o.origin, o.radius, o.half_size, o.yaw, o.half_height) > 0.05
        tracker.update(t, points[keep], origin=scan.origin)
        tracks = tracker.tracks(t)
        truths = [(h.spec.position3_at(t), h.spec.velocity3_at(t), int(np.sum(scan.geoms == h.geom_id)))
                  for h in world.moving]
        for track in tracks:
            assert min(np.linalg.norm(track.position[:2] - p[:2]) for p, _, _ in truths) < 0.8, (t, track)
        for p, v, returns in truths:
            if returns < 10:
                continue
            in_view += 1
            on = [k for k in tracks if k.moving and np.linalg.norm(k.position[:2] - p[:2]) < tracker.gate]
            if not on:
                untracked += 1
                continue
            track = min(on, key=lambda k: float(np.linalg.norm(k.position[:2] - p[:2])))
            pos_err.append(np.linalg.norm(track.position[:2] - p[:2]))
            vel_err.append(np.linalg.norm(track.velocity - v))
    assert in_view > 300 and untracked <= 0.05 * in_view, (in_view, untracked)     # 15 of 388: 6 scans each to settle
    pos_rms, vel_rms = math.sqrt(np.mean(np.square(pos_err))), math.sqrt(np.mean(np.square(vel_err)))
    assert pos_rms <= 0.1 and vel_rms <= 0.25, (pos_rms, vel_rms)      # 0.066 m, 0.18 m/s


def _numpy_associate(centres, predicted, gate):
    """The association as the tracker wrote it in numpy: pairs by numpy's norm, nearest first (a stable sort)."""
    owner = [-1] * len(centres)
    distance = np.linalg.norm(centres[:, None, :] - predicted[None, :, :], axis=2)
    taken = np.zeros(len(predicted), bool)
    for flat in np.argsort(distance, axis=None, kind="stable"):
        j, k = divmod(int(flat), len(predicted))
        if distance[j, k] > gate:
            break
        if owner[j] < 0 and not taken[k]:
            owner[j], taken[k] = k, True
    return owner


def test_the_association_kernel_equals_numpy_and_interpreted():
    """Gated nearest-first association against numpy's norms and stable sort, compiled and interpreted, ties
    included (two tracks at one place, a cluster on a track)."""
    rng = np.random.default_rng(12)
    for trial in range(400):
        centres = rng.normal(size=(int(rng.integers(1, 8)), 3))
        predicted = rng.normal(size=(int(rng.integers(1, 6)), 3))
        if trial % 3 == 0:
            predicted[0] = centres[0]
        if trial % 5 == 0 and len(predicted) > 1:
            predicted[1] = predicted[0]
        want = _numpy_associate(centres, predicted, 1.0)
        for module in (kclusters, reference):
            assert module.associate(centres, predicted, 1.0).tolist() == want, trial


def test_the_within_kernel_equals_numpy_and_interpreted():
    """Points within cylinders [x, y, z, radius, half_height] against numpy's hypot and abs, boundaries too."""
    rng = np.random.default_rng(13)
    for trial in range(40):
        points = rng.uniform(-2, 2, (int(rng.integers(0, 300)), 3))
        cylinders = np.column_stack([rng.uniform(-2, 2, (4, 3)), rng.uniform(0.1, 1, (4, 2))])[:int(rng.integers(0, 5))]
        if len(points) and len(cylinders):   # a point on a cylinder's rim and one on its top
            points[0] = cylinders[0, :3] + [cylinders[0, 3], 0.0, 0.0]
            points[-1] = cylinders[0, :3] + [0.0, 0.0, cylinders[0, 4]]
        if trial % 2 and len(points) > 2 and len(cylinders):   # points within a few ulps of the rim, all around
            a = rng.uniform(0, 2 * math.pi, len(points) - 2)
            scale = 1.0 + rng.integers(-4, 5, len(a)) * np.finfo(float).eps
            points[1:-1, :2] = cylinders[0, :2] + (cylinders[0, 3] * scale)[:, None] * np.column_stack([np.cos(a),
                                                                                                   np.sin(a)])
            points[1:-1, 2] = cylinders[0, 2]
        want = np.zeros(len(points), bool)
        for c in cylinders:
            want |= (np.hypot(points[:, 0] - c[0], points[:, 1] - c[1]) <= c[3]) & (np.abs(points[:, 2] - c[2]) <= c[4])
        for module in (kclusters, reference):
            got = np.zeros(len(points), bool)
            module.within(points, cylinders, got)
            assert np.array_equal(got, want), trial


def test_a_track_is_the_one_the_dataclass_makes():
    """`tracks` sets a Track's fields at once (quadplan.common.frozen.make): every field in the instance's own
    dict (a field left out would read the class default, `settled` True), of the types Track(...) is given,
    and the track still frozen."""
    from dataclasses import fields

    from quadplan.perception.tracking import Track

    tracker = Tracker()
    mover = (lambda t: (np.array([3.0 + 0.8 * t, 0.5]), np.array([0.8, 0.0])), 0.3)
    last = max(t for t, _, _, _ in run(tracker, [mover], 1.0))
    tracks = tracker.tracks(last + 0.02)
    assert tracks and any(k.moving for k in tracks)
    for got in tracks:
        assert list(vars(got)) == [f.name for f in fields(Track)]
        assert type(got.position) is np.ndarray and got.position.dtype == float and got.position.shape == (3,)
        assert type(got.velocity) is np.ndarray and got.velocity.dtype == float and got.velocity.shape == (3,)
        assert all(type(getattr(got, n)) is float for n in ("radius", "half_height", "age"))
        assert type(got.id) is int and type(got.hits) is int and type(got.moving) is bool
        assert type(got.settled) is bool
        with pytest.raises(AttributeError):
            got.radius = 0.0
