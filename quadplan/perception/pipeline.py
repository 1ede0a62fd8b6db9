"""Perception behind one `Observation`: the quad's sensor, the voxel map and the tracker (SPEC §8).

`Perception(condition, world, planner_rate, seed).capture(truth)` turns the episode's true observation at a
planner tick into what perception produced; the ego state, goal and arena stay the truth's (the Sensor,
quadplan/flight/sensing.py, puts the ego noise and the latency on top). Per capture:

1. Scan when due: the sensor (`sensing.source = depth | lidar`, its `depth.*` or `lidar.*` keys) takes frame
   k = floor(tick × rate / planner_rate) at the first tick of that frame, so a 20 Hz camera scans every 20 Hz
   tick, a 10 Hz LiDAR every other one and a sensor faster than the planner once a tick. The rays
   (quadplan.perception.rays) leave the quad's body with its attitude and draw their noise from the
   perception stream of the episode seed (`SENSOR_STREAMS["perception"]`).
2. Returns dropped: on the floor (z below one voxel) and above the arena's top (an open top: above its
   height; a solid ceiling, known to every planner: within one voxel of it; a 2-D world: above the map's
   top, where nothing can be mapped, so the tops of tall pillars would reach the tracker unexplained and
   pass for movers as their seen part slides). Their rays still clear the free space up to them.
3. `explained = map.explains(points)`, except within a voxel of a moving track's cylinder (predicted to the
   scan): the map's voxels there are the mover's trace, or where it stood before it moved, and a mover whose
   points the map explained would be hit there every scan, the map growing along with it, and lost to its
   track. The rest go to the tracker, `moving = tracker.update(t, rest)`;
   `map.integrate(origin, ends, hit)` with the hits of the points that are neither moving nor on probation
   (within a track not yet settled, `Track.settled`: else a mover's first scans, its speed not yet known,
   would enter the map, and the map would explain it from then on); their rays clear the free space
   before them and leave no mark, rays without a return clear up to the sensor's range. A new static
   obstacle thus enters the map once its track has settled (6 scans of a 20 Hz camera, 4 of a 10 Hz LiDAR).
   A dropped return is a ray without one: it clears free space up to the range, as a real sensor's
   missing pixel does not (a voxel's log-odds outvote the rare miss).
   Free space is cleared by a thinned set of the rays (every CLEAR_STRIDE-th column and row of the depth image,
   every CLEAR_STRIDE-th azimuth of each LiDAR ring; at the default 64 x 48 and 0.2 m voxels they are still
   under a voxel apart within 4 m), every return marks its voxel, and a miss weighs MISS: slanted surfaces are
   then kept (recall), and map and tracking cost 1.0 ms a 64 x 48 scan on forest:0 against 1.75 ms with every
   ray walked at a miss of -0.4 (benchmarks/perception_cost.py, side by side). Those rays take turns, so that
   each walks at CLEAR_RATE: a sensor at rate r walks every (r / CLEAR_RATE)-th of the thinned columns a scan,
   the next scans the ones between (the 20 Hz camera every 8th column, in four phases; the 10 Hz LiDAR every
   other azimuth every scan). The walk was the map's largest cost, most of it in the voxels far from the
   sensor that few rays reach (walking the near voxels, which many rays cross, from fewer rays saved under
   15 %); in four phases it costs under half (on forest:0 0.12-0.15 ms a scan against 0.30-0.44 before,
   side by side). benchmarks/perception_quality.py kept its figures or bettered
   them: maps' precision >= 0.999, recall 0.956-1.000 against 0.955-0.990 with every thinned ray each scan;
   the movers' tracks on crossing seeds 0-9 under depth 0.080 m and 0.211 m/s RMS against 0.080 and 0.214,
   11.7 % untracked against 13.4 %; and over 180 flights under depth (astar, astar3d, vo on dense and
   crossing, seeds 0-29) 114 successes against 109. The LiDAR in two phases lost on its tracks (0.080 m and
   0.262 m/s against 0.068 and 0.220), so it keeps every scan.
4. The observation: `obstacles` = the map's occupied voxels merged into boxes (`ObstacleState(shape="box")`
   named `map:i,j,k` by their lowest voxel, rebuilt only when the map's `version` changes), then the moving
   tracks predicted to the tick (`track:ID`, moving, their filtered velocity): a cylinder of the track's
   radius and height, or in a 3-D world a sphere of radius max(radius, half_height) when the two agree
   within SPHERE_RATIO (a ball seen from any side spreads as far across as up); extents are at least one
   voxel. `points` = the last scan's kept returns (M x 3, world frame), `occupancy` = the map's read-only view.

The map covers the arena: [0, size_x] x [0, size_y] x [0, top], top the arena's height in a 3-D world and
twice the flight altitude in a 2-D one (whose obstacles are prisms through the flight band), at
`map.resolution`. Perception knows the quad's true pose (the map is in the world frame, no drift); only
the planner's view of its own state takes `noise.ego_*`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from types import MappingProxyType

import numpy as np

from quadplan.common.frozen import evolve, make
from quadplan.flight.sensing import SENSOR_STREAMS
from quadplan.kernels import clusters as _kclusters
from quadplan.kernels import rays as _krays
from quadplan.perception.occupancy import Occupancy, OccupancyMap
from quadplan.perception.rays import RayCaster, depth_directions, lidar_directions
from quadplan.perception.tracking import Tracker
from quadplan.planners.base import Observation, ObstacleState

CLEAR_STRIDE = 2        # free space from every 2nd column and row of a depth image, every 2nd azimuth of a LiDAR
# Hz: each of those rays walks at this rate, the rays taking turns over rate / CLEAR_RATE scans (a 20 Hz camera's
# over 4, a 10 Hz LiDAR's every scan: at 5 Hz its tracks on crossing came out worse, module docstring)
CLEAR_RATE = MappingProxyType({"depth": 5.0, "lidar": 10.0})
# A miss weighs half the map's default: a surface seen at a slant is crossed by rays that end beyond it as often
# as it is hit, and at -0.4 it went free (benchmarks/perception_quality.py, recall 0.85-0.94 at -0.4 against
# 0.95-0.99 at -0.2 on most worlds, precision unchanged); from the clamp's 3.5 a voxel then turns free in 18 scans.
MISS = -0.2
SPHERE_RATIO = 1.25     # 3-D: a track whose radius and half-height are within this factor is a ball
_STILL = np.zeros(2)
_STILL.flags.writeable = False


class Perception:
    """One episode's perception (module docstring). `snapshot`: hand out a copy of the map per scan instead of
    the live view, for an observation that is delivered later (latency)."""

    def __init__(self, condition, world, planner_rate: float, seed: int, *, snapshot: bool = False):
        c, s = condition, world.scenario
        source = c.source
        if source == "depth":
            directions = depth_directions(c["depth.width"], c["depth.height"], c["depth.hfov"], c["depth.vfov"],
                                          c["depth.pitch"])
            rows, columns = np.divmod(np.arange(len(directions)), c["depth.width"])
            thinned = rows % CLEAR_STRIDE == 0
        elif source == "lidar":
            directions = lidar_directions(c["lidar.channels"], c["lidar.vfov"], c["lidar.azimuth_samples"])
            columns = np.arange(len(directions)) % c["lidar.azimuth_samples"]
            thinned = np.ones(len(directions), bool)
        else:
            raise ValueError(f"perception needs sensing.source depth or lidar, not {source!r}")
        stream = np.random.SeedSequence(seed).spawn(len(SENSOR_STREAMS))[SENSOR_STREAMS["perception"]]
        self.range = float(c[f"{source}.range"])
        self.caster = RayCaster(world.model, world.data, int(world.quad_body), directions, self.range,
                                noise=float(c[f"{source}.noise"]), dropout=float(c[f"{source}.dropout"]),
                                rng=np.random.default_rng(stream))
        self.rate, self.planner_rate = float(c[f"{source}.rate"]), float(planner_rate)
        self.resolution = res = float(c["map.resolution"])
        # The rays that clear free space, by scan: of every CLEAR_STRIDE-th column, one scan takes every
        # phases-th, the next scans the ones between (module docstring, step 3); never more phases than columns.
        thinned_columns = -(-(int(columns.max()) + 1) // CLEAR_STRIDE)
        phases = max(1, min(round(float(c[f"{source}.rate"]) / CLEAR_RATE[source]), thinned_columns))
        self._walks = tuple(thinned & (columns % (phases * CLEAR_STRIDE) == k * CLEAR_STRIDE) for k in range(phases))
        self._scans = 0
        self.dims = int(s.dims)
        top = s.arena_height if s.arena_height is not None else 2.0 * s.altitude
        self.map = OccupancyMap(np.zeros(3), np.array([s.arena[0], s.arena[1], top], dtype=float), res, miss=MISS)
        # A track moves by its horizontal speed, in 3-D worlds too: every mover of the families moves across
        # (dodge's balls at 2 m/s and more), while the seen part of a standing structure slides up and down as it
        # comes out from behind others or as the map explains some of it. Counted in 3-D, forest:2's tree-7 read
        # as a mover rising at 1.3 m/s for over a second, was kept out of the map and never entered it (recall
        # 0.85 under depth; 0.96 with this).
        # The circle fit of a cluster's centre holds for upright prisms, the obstacles of a 2-D world.
        self.tracker = Tracker(vertical=False, circles=self.dims == 2)
        # Returns kept: above the floor's voxel and below the arena's top (a ceiling: its voxel too).
        self._floor = res
        self._top = top if s.arena_height is None else s.arena_height - (res if s.ceiling else 0.0)
        self._snapshot = snapshot
        self._frame = -1
        self.last_scan = None                   # the newest Scan (quadplan.perception.rays)
        self.points = np.empty((0, 3))          # its kept returns
        self._boxes: tuple[ObstacleState, ...] = ()
        # The boxes' obstacles of the last rebuild, keyed by their packed corners in voxels (ascending): a box's
        # corners [i0, j0, k0, i1, j1, k1] (i1 <= nx) packed into one int64 (mixed radix n + 1 per corner: at most
        # ((nx + 1)(ny + 1)(nz + 1))^2 <= (8 MAX_VOXELS)^2, well inside int64), so that keys sort as the rows do.
        self._keys = np.zeros(0, np.int64)
        self._made = np.empty(0, object)
        radix = [n + 1 for n in self.map.shape] * 2
        self._pack = np.array([math.prod(radix[a + 1:]) for a in range(6)], dtype=np.int64)
        self._version = None
        self._occupancy: Occupancy = self.map.view()

    def capture(self, truth: Observation) -> Observation:
        """What perception gives the planner at this tick (module docstring)."""
        t = float(truth.time)
        frame = math.floor(round(t * self.planner_rate) * self.rate / self.planner_rate + 1e-9)
        if frame > self._frame:
            self._frame = frame
            tracks = self._scan(t)
        else:
            tracks = self.tracker.tracks(t)
        movers = tuple(self._mover(k) for k in tracks if k.moving)
        return evolve(truth, obstacles=self._static() + movers, points=self.points, occupancy=self._occupancy)

    def _scan(self, t: float) -> list:
        """Scan, track and map (module docstring, steps 1-3); return the tracks at t."""
        scan = self.last_scan = self.caster.scan()
        n = len(scan.hit)
        ends, rays, points = np.empty((n, 3)), np.empty(n, np.int64), np.empty((n, 3))
        kept = _krays.kept_returns(scan.origin, scan.directions, scan.distances, scan.hit, self.range, self._floor,
                                   self._top, ends, rays, points)
        rays, points = rays[:kept], points[:kept]
        explained = self.map.explains(points)
        # a moving track's points stay the tracker's where the map explains them (its trace, or where it was
        # mapped before it moved): else the map, hit there, follows the mover and takes it from its track
        movers = [k for k in self.tracker.tracks(t) if k.moving]
        explained &= ~_within(points, movers, self.resolution)
        fresh = ~explained
        held = np.zeros(len(points), bool)          # kept out of the map this scan
        held[fresh] = self.tracker.update(t, points[fresh], origin=scan.origin)
        tracks = self.tracker.tracks(t)
        held[fresh] |= self._on_probation(points[fresh], tracks)
        hit = np.zeros(n, bool)
        hit[rays[~held]] = True
        self.map.integrate(scan.origin, ends, hit, self._walks[self._scans % len(self._walks)])
        self._scans += 1
        self.points = points
        if self._snapshot:                          # else the live view made at the start stays the map's
            view = self.map.view()
            array = view.array.copy()
            array.flags.writeable = False
            self._occupancy = replace(view, array=array)
        return tracks

    def _on_probation(self, points: np.ndarray, tracks: list) -> np.ndarray:
        """Per point, whether it lies in one of the `tracks` not yet settled (moving or not): a mover's first
        scans would otherwise enter the map before its track has a speed, and the map would then explain (and
        hide) it."""
        return _within(points, [k for k in tracks if not k.settled], self.tracker.link)

    def _static(self) -> tuple[ObstacleState, ...]:
        """The map's boxes as obstacles, rebuilt when the occupied set changed."""
        if self.map.version != self._version:
            self._version = self.map.version
            cells = self.map.box_cells()
            # A scan flips a few voxels: most boxes are those of the last rebuild, reused (ObstacleState is
            # frozen); only the new ones are built. The cover lists its boxes by their lowest voxel in memory
            # order, that is by key: the last keys are searched, not hashed.
            keys, known = cells @ self._pack, self._keys
            at = np.minimum(np.searchsorted(known, keys), max(len(known) - 1, 0))
            kept = known[at] == keys if len(known) else np.zeros(len(keys), bool)
            made = np.empty(len(keys), object)
            made[kept] = self._made[at[kept]]
            new = np.flatnonzero(~kept)
            if len(new):
                made[new] = _boxes(cells[new, :3], self.map.boxes()[new])
            self._keys, self._made = keys, made
            self._boxes = tuple(made.tolist())
        return self._boxes

    def _mover(self, track) -> ObstacleState:
        """A moving track as an obstacle: a cylinder, or in 3-D a ball when it is about as tall as wide."""
        p, v = track.position, track.velocity
        r, h = max(track.radius, self.resolution), max(track.half_height, self.resolution)
        if self.dims == 3 and max(r, h) <= SPHERE_RATIO * min(r, h):
            r = h = max(r, h)
            shape = "sphere"
        else:
            shape = "cylinder"
        return make(ObstacleState, name=f"track:{track.id}", shape=shape, position=p[:2].copy(), velocity=v[:2].copy(),
                    radius=r, half_size=(0.0, 0.0), yaw=0.0, height=2.0 * h, moving=True, z=float(p[2]),
                    vz=float(v[2]))


def _boxes(voxels: np.ndarray, boxes: np.ndarray) -> list[ObstacleState]:
    """The map boxes whose lowest voxels are `voxels` (B, 3) [i, j, k] and whose corners are `boxes` (B, 6)
    [xlo, ylo, zlo, xhi, yhi, zhi] (rows of OccupancyMap.boxes()) as obstacles: their centres, half sides,
    heights and mid-heights computed for all at once (the same IEEE operations per box)."""
    lower, upper = boxes[:, :3], boxes[:, 3:]
    centres = (lower[:, :2] + upper[:, :2]) / 2.0
    halves = ((upper[:, :2] - lower[:, :2]) / 2.0).tolist()
    heights = (2.0 * ((upper[:, 2] - lower[:, 2]) / 2.0)).tolist()
    mids = ((lower[:, 2] + upper[:, 2]) / 2.0).tolist()
    return [make(ObstacleState, name=f"map:{i},{j},{k}", shape="box", position=position, velocity=_STILL, radius=0.0,
                 half_size=(half[0], half[1]), yaw=0.0, height=height, moving=False, z=z, vz=0.0)
            for (i, j, k), position, half, height, z in zip(voxels.tolist(), centres, halves, heights, mids,
                                                             strict=True)]


def _within(points: np.ndarray, tracks: list, reach: float) -> np.ndarray:
    """Per point (N, 3), whether it lies within `reach` of the cylinder of one of the `tracks`."""
    out = np.zeros(len(points), bool)
    if tracks:
        cylinders = np.array([(*k.position.tolist(), k.radius + reach, k.half_height + reach) for k in tracks])
        _kclusters.within(points, cylinders, out)
    return out
