"""Moving obstacles tracked from points: Euclidean clusters associated over scans, a constant-velocity filter each.

The pipeline (quadplan/perception/pipeline.py) hands `Tracker.update` the points of a scan that the static
map does not explain. They are clustered (`cluster`: single linkage at `link`, quadplan/kernels/clusters.py);
clusters of fewer than `min_points` points are ignored. A cluster that reaches two or more confirmed tracks
(movers passing closer than `link` merge into one) is first split between them (`_split`). Each remaining
cluster is summarised by a centre and an extent, and associated to a track by gated nearest neighbour:
the cluster-track pairs closer than `gate` (the cluster's centre against the track's position predicted
to the scan's time) are taken greedily, nearest first, each cluster and track at most once. A cluster that
matches no track starts one; a track unseen for longer than `miss_time` is dropped.

Each track runs a constant-velocity Kalman filter on (x, y, z, vx, vy, vz): white-acceleration process noise
(a piecewise-constant acceleration of std `accel_std` per step, so Q = accel_std^2 G G^T with G = (dt^2/2,
dt) per axis) and the cluster's centre as the measurement, std `meas_std` per axis. The three axes share
their transition, noise and measurement model, so the 6 x 6 covariance is three copies of one 2 x 2 block,
and the filter keeps that block alone (`_Filter`). The new track starts at rest with a velocity std of
INITIAL_SPEED_STD, so the first two measurements give it about their difference's velocity.

A track is `settled` once confirmed (at least `confirm` updates) and its velocity known well enough to tell
whether it moves: its velocity std at most `moving_speed`, or no longer falling (by under 1 % an update: the
filter's steady state, for a filter whose noise keeps it above). At 20 Hz with the defaults that is 6 updates
(the std after 3 is 0.67 m/s, so a mover at 0.7 m/s could read as still), at 10 Hz 4. A settled track is
`moving` with a filtered speed of at least `moving_speed` (its horizontal speed with `vertical=False`, as
perception's pipeline uses it: the seen part of a pillar sliding up or down the view is then no motion);
`update` returns, per point, whether it went to a moving track, so that the pipeline keeps those points out
of the static map, and the pipeline keeps the points of an unsettled track out of it too. (Settling at 3
updates, a mover read as still went into the map for a scan, and the map then explained it, hit by its
points, and followed it: crossing seeds 10-19, 41 % of the movers' returns in view taken by the map, half
of the tracks' position error.) A static object seen from a moving sensor (its centre jittering by a few
cm as the rays' grid slides over it) can read as moving for a scan or two after settling, and settles still
within about half a second (tests/test_tracking.py).

The centre of a cluster. A sensor sees only the near side of a surface, so the centroid of
the points lies toward the sensor: for an upright cylinder of radius r seen from the side, by r times the
mean of cos(a) over the visible half (a the angle from the line of sight), pi/4 r = 0.79 r when the points
are spread evenly across the silhouette, as the rays of a pinhole camera or of a LiDAR from a few radii
away spread them (2/pi r = 0.64 r in the limit of points spread evenly in angle around the axis); for a
ball seen so, 2/3 r. Given the sensor's `origin`, `update` corrects it in two steps. First the centroid is
pushed horizontally away from the origin by PUSH = pi/4 times the cluster's half-width across the line of
sight, estimated as sqrt(3) x the points' standard deviation across it (a silhouette's half-width when the
points spread evenly across it). That is exact only for a whole silhouette seen from afar: seen from a few
radii, the near side is less than half the circle, and a partly hidden object shows a narrower silhouette,
so the pushed centre stays short of the axis (on crossing seeds 10-19 under depth by 0.09 m on average,
0.15 m RMS, most of it within 2 m). Then a circle is fitted to the points, horizontally
(`kclusters.fit_circles`: Gauss-Newton on the centre and radius from the pushed centroid, the residuals the
points' distances to the circle, with a prior pulling the radius toward the track's fitted radius, or for a
new track the extent about the pushed centre, of the weight of PRIOR_SHARE of the points, so that a short
arc, whose curvature the noise hides, keeps the known radius). The fit is kept when its radius is within
(0, 2 x the prior) and its centre lies beyond the centroid from the sensor, else the pushed centroid stays.
On a mover's own returns the fit is within 0.04 m RMS of its axis against 0.15 m for the pushed centroid.
With `circles=False` the fit is skipped (perception's pipeline in a 3-D world, whose movers are balls: a
ball's points do not lie on one upright circle). Without `origin` the centroid is used as it is (biased by
up to r). The correction is horizontal only: a cylinder's height is seen whole.

Extent: a track's `radius` is the largest horizontal distance of its cluster's points from the (corrected)
centre, its `half_height` the largest vertical one, each smoothed over updates (EXTENT_SMOOTHING), so
they bound the seen points (noise included) rather than fit the surface; the fitted circle's radius is
smoothed so too and is only the next fit's prior.

No random numbers are drawn: the same scans give the same tracks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadplan.common.frozen import make
from quadplan.kernels import clusters as kclusters

PUSH = math.pi / 4          # the centre lies this many half-widths beyond the centroid (see above)
PRIOR_SHARE = 0.1           # the circle fit's radius prior weighs as this share of the cluster's points
FIT_ITERATIONS = 5          # Gauss-Newton steps of the circle fit, from the pushed centroid
STEADY = 0.99               # a velocity variance that falls by less than this factor in an update is settled
INITIAL_SPEED_STD = 2.0     # m/s: a new track's velocity prior (at rest), wide enough for any mover here
EXTENT_SMOOTHING = 0.3      # the weight of a new cluster's radius and half-height in a track's


def cluster(points: np.ndarray, link: float) -> np.ndarray:
    """Cluster labels (N,) int of points (N, 3): points at most `link` apart are in one cluster, and
    clusters chain (single linkage); the clusters are numbered 0, 1, ... in the order of their first point."""
    if not (math.isfinite(link) and link > 0):
        raise ValueError(f"cluster: link must be a positive number of metres, not {link!r}")
    return kclusters.label(_points(points, float(link), "cluster"), float(link))


@dataclass(frozen=True)
class Track:
    """A tracked obstacle at some time: its filtered position and velocity predicted to then (world frame,
    m and m/s), its bounding cylinder's radius and half-height, whether it moves, how many scans updated
    it and how long ago it was first seen (s), and whether it is settled: its velocity known well enough to
    tell whether it moves (until then its points belong neither to a mover nor to the static map)."""

    id: int
    position: np.ndarray
    velocity: np.ndarray
    radius: float
    half_height: float
    moving: bool
    hits: int
    age: float
    settled: bool = True


class _Filter:
    """Constant-velocity Kalman filter on three axes with one shared 2 x 2 covariance [[a, b], [b, c]]
    (position variance a, position-velocity covariance b, velocity variance c, the same on every axis). The
    state is kept in Python floats (position and velocity lists): per axis the same IEEE operations numpy's
    elementwise ones would do, without a small array's cost per operation."""

    def __init__(self, position: list[float], meas_var: float):
        self.position = list(position)
        self.velocity = [0.0, 0.0, 0.0]
        self.a, self.b, self.c = meas_var, 0.0, INITIAL_SPEED_STD ** 2

    def at(self, dt: float) -> list[float]:
        """The position predicted dt later."""
        return [p + dt * v for p, v in zip(self.position, self.velocity, strict=True)]

    def predict(self, dt: float, accel_var: float) -> None:
        """x <- F x, P <- F P F^T + Q, F = [[1, dt], [0, 1]], Q = accel_var [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]."""
        self.position = self.at(dt)
        a, b, c = self.a, self.b, self.c
        self.a = a + 2 * dt * b + dt * dt * c + accel_var * dt ** 4 / 4
        self.b = b + dt * c + accel_var * dt ** 3 / 2
        self.c = c + accel_var * dt * dt

    def correct(self, measured: list[float], meas_var: float) -> None:
        """The update with a measured position: gain K = (a, b) / (a + meas_var)."""
        a, b, c = self.a, self.b, self.c
        s = a + meas_var
        ka, kb = a / s, b / s
        innovation = [m - p for m, p in zip(measured, self.position, strict=True)]
        self.position = [p + ka * e for p, e in zip(self.position, innovation, strict=True)]
        self.velocity = [v + kb * e for v, e in zip(self.velocity, innovation, strict=True)]
        self.a, self.b, self.c = a * meas_var / s, b * meas_var / s, c - b * b / s


class _Track:
    """A live track: its filter, extent and bookkeeping (times of the last update and of the first)."""

    def __init__(self, ident: int, t: float, centre: list[float], radius: float, half_height: float,
                 meas_var: float):
        self.id = ident
        self.filter = _Filter(centre, meas_var)
        self.radius, self.half_height = radius, half_height
        self.circle = 0.0       # the fitted circle's radius, smoothed (0 until a fit holds)
        self.hits = 1
        self.born = self.seen = t
        self.moving = False     # kept by the tracker: it changes only when the track is updated
        self.settled = False    # likewise
        self.steady = False     # the velocity variance has stopped falling


class Tracker:
    """Tracks of the obstacles seen in points that the static map does not explain (see the module's doc)."""

    def __init__(self, *, link: float = 0.3, min_points: int = 3, gate: float = 0.8, confirm: int = 3,
                 moving_speed: float = 0.3, miss_time: float = 0.5, accel_std: float = 2.0, meas_std: float = 0.05,
                 vertical: bool = True, circles: bool = True):
        for name, value in (("link", link), ("gate", gate), ("meas_std", meas_std)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"Tracker: {name} must be a positive number, not {value!r}")
        for name, value in (("moving_speed", moving_speed), ("miss_time", miss_time), ("accel_std", accel_std)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"Tracker: {name} must be a number >= 0, not {value!r}")
        for name, value in (("min_points", min_points), ("confirm", confirm)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"Tracker: {name} must be an integer >= 1, not {value!r}")
        self.link, self.min_points, self.gate, self.confirm = float(link), min_points, float(gate), confirm
        self.moving_speed, self.miss_time = float(moving_speed), float(miss_time)
        self.accel_var, self.meas_var = float(accel_std) ** 2, float(meas_std) ** 2
        self._axes = 3 if vertical else 2     # the velocity components that make a track moving
        self._circles = circles
        self._tracks: list[_Track] = []
        self._next_id = 0
        self._t = -math.inf

    def update(self, t: float, points: np.ndarray, *, origin: np.ndarray | None = None) -> np.ndarray:
        """Take the unexplained points (N, 3) of the scan at time t (s, not before the last scan's) and return
        per point whether it belongs to a moving track. `origin` (3,): the sensor's position at the scan;
        given, the clusters' centres are corrected for seeing only their near side (module doc)."""
        points = _points(points, self.link, "Tracker.update")
        if not math.isfinite(t) or t < self._t:
            raise ValueError(f"Tracker.update: time {t!r} is before the last scan's ({self._t})")
        if origin is not None:
            origin = np.asarray(origin, dtype=np.float64)
            if origin.shape != (3,) or not all(map(math.isfinite, origin.tolist())):
                raise ValueError(f"Tracker.update: origin must be 3 finite numbers, not {origin.tolist()}")
        self._t = t
        self._tracks = [k for k in self._tracks if t - k.seen <= self.miss_time]
        labels = kclusters.label(points, self.link)
        count = int(labels.max()) + 1 if len(labels) else 0
        count = self._split(t, points, labels, count)
        centres, sizes, radii, half_heights = kclusters.extents(
            points, labels, count, np.zeros(3) if origin is None else origin, 0.0 if origin is None else PUSH)
        kept = np.flatnonzero(sizes >= self.min_points)
        owner = self._associate(t, centres[kept])
        circles = np.zeros(count)
        if origin is not None and self._circles and len(kept):
            # the circle fit, its radius prior the track's fitted one (or, new, the extent about the pushed centre)
            prior = np.zeros(count)
            for j, k in enumerate(kept):
                prior[k] = owner[j].circle if owner[j] is not None and owner[j].circle > 0 else radii[k]
            circles = kclusters.fit_circles(points, labels, count, centres, prior, PRIOR_SHARE, origin,
                                            FIT_ITERATIONS)
            radii, half_heights = kclusters.spread(points, labels, count, centres)
        track_of = np.full(count, -1)
        for j, k in enumerate(kept):
            track = owner[j]
            if track is None:
                track = _Track(self._next_id, t, centres[k].tolist(), float(radii[k]), float(half_heights[k]),
                               self.meas_var)
                track.circle = float(circles[k])
                self._next_id += 1
                self._tracks.append(track)
            else:
                variance = track.filter.c
                track.filter.predict(t - track.seen, self.accel_var)
                track.filter.correct(centres[k].tolist(), self.meas_var)
                track.steady = track.filter.c > STEADY * variance
                track.radius += EXTENT_SMOOTHING * (float(radii[k]) - track.radius)
                track.half_height += EXTENT_SMOOTHING * (float(half_heights[k]) - track.half_height)
                if circles[k] > 0:
                    track.circle = float(circles[k]) if track.circle <= 0 else \
                        track.circle + EXTENT_SMOOTHING * (float(circles[k]) - track.circle)
                track.hits += 1
                track.seen = t
            track.settled = track.hits >= self.confirm and \
                (track.steady or math.sqrt(track.filter.c) <= self.moving_speed)
            track.moving = self._moving(track)
            if track.moving:
                track_of[k] = track.id
        return track_of[labels] >= 0 if count else np.zeros(len(points), bool)

    def tracks(self, t: float) -> list[Track]:
        """The live tracks (unseen for at most `miss_time` at t), by id, predicted to time t."""
        out = []
        for k in self._tracks:
            if t - k.seen <= self.miss_time:
                f = k.filter
                out.append(make(Track, id=k.id, position=np.array(f.at(t - k.seen)), velocity=np.array(f.velocity),
                                radius=k.radius, half_height=k.half_height, moving=k.moving, hits=k.hits,
                                age=t - k.born, settled=k.settled))
        return out

    def _split(self, t: float, points: np.ndarray, labels: np.ndarray, count: int) -> int:
        """Split, in `labels`, every cluster that reaches two or more confirmed tracks (movers passing closer
        than `link` merge into one cluster) between them: each of its points goes to the track whose
        predicted axis is nearest, horizontally, less the track's radius; a point reaches a track within
        `link` of that cylinder. Returns the new number of labels."""
        confirmed = [k for k in self._tracks if k.hits >= self.confirm]
        if len(confirmed) < 2 or not count:
            return count
        axes = np.array([k.filter.at(t - k.seen)[:2] for k in confirmed])
        return kclusters.split(points, labels, count, axes, np.array([k.radius for k in confirmed]), self.link)

    def _moving(self, track: _Track) -> bool:
        # the speed as numpy's norm sums it (in order, then the root), in Python floats
        return track.settled and \
            math.sqrt(sum(v * v for v in track.filter.velocity[:self._axes])) >= self.moving_speed

    def _associate(self, t: float, centres: np.ndarray) -> list[_Track | None]:
        """Per cluster centre, its track (or None): the pairs within `gate` of a track's predicted position,
        nearest first, each cluster and each track taken once."""
        owner: list[_Track | None] = [None] * len(centres)
        if not self._tracks or not len(centres):
            return owner
        predicted = np.array([k.filter.at(t - k.seen) for k in self._tracks])
        for j, k in enumerate(kclusters.associate(centres, predicted, self.gate).tolist()):
            if k >= 0:
                owner[j] = self._tracks[k]
        return owner


def _points(points: np.ndarray, link: float, where: str) -> np.ndarray:
    """Checked points (N, 3), float64 in C order: finite, their span within the cluster kernel's cell coordinates."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{where}: points must be an (N, 3) array, not shape {points.shape}")
    span = kclusters.span(points)
    if span < 0:
        raise ValueError(f"{where}: points must be finite")
    cells = kclusters.CELLS - 2 * kclusters.REACH - 1
    if span / (kclusters.SIDE * link) >= cells:
        raise ValueError(f"{where}: the points span more than {cells} cells of {kclusters.SIDE * link:g} m")
    return points
