"""Seeded 3-D scenario generators: `FAMILY[key=value,...]:SEED` (SPEC §2, §7).

Each family declares its parameters as planners do (`Family.declared`: `planners.params.Param`), draws
its worlds from the same `family_rng` as the 2-D families and is registered in `families.REGISTRY`.
Every world has `dims` = 3, an arena height, the start and the goal at one altitude ALTITUDE = 1.5 m
(so a 2-D planner flying at its altitude can reach the goal; `altitude` is that altitude), the start
heading pointing at the goal, the flight along x. Values are rounded to millimetres (yaws to 0.01°)
so that a saved TOML file reads back to the same scenario.

Feasible by construction, for a 3-D planner at the 3-D planners' inflation:
- start and goal keep CLEARANCE horizontally from every obstacle at every height (so the take-off column
  is clear too), over the whole episode (a mover: from every point of its path's horizontal shadow);
- on a voxel grid over the arena's volume (`planners.voxels.VoxelGrid`, 0.1 m), the solids inflated
  horizontally by QUAD_RADIUS + FEASIBILITY_MARGIN and vertically by the quad's half-height
  QUAD_HALF_HEIGHT + FEASIBILITY_MARGIN (the floor, and a solid ceiling, likewise), the start and goal
  voxels are free and 26-connected. The grid holds the static obstacles and the movers at rest for good
  (a `once` mover at its last point, a thrown one where it lands). A failed draw is thrown away and the
  next draw tried.

The families (every parameter: `quadplan scenarios FAMILY`):
- `forest`: trees (cylinders standing on the floor, radius 0.6-1.4 x `radius`, 3-5 m tall) placed by
  Poisson-disc dart throwing in a 24 x 14 x 6 m open arena, start and goal 22 m apart. `spacing` is the
  trees' mean nearest-neighbour distance: the disc's exclusion radius is spacing / NN_RATIO (the
  measured ratio of a saturated dart throwing's mean nearest-neighbour distance to its exclusion
  radius, edges included), and a draw whose achieved mean is more than 10 % off `spacing` is thrown
  away. Why this arena: at the agile-autonomy spacings (2-7 m) the route still crosses three or more
  rows of trees at 7 m, and the forest reaches at least one spacing beyond the route on both sides, so
  going round the forest is no way out; 6 m leaves room above the tallest trees.
- `windows`: `walls` walls 0.2 m thick across a 16 x 8 x 4 m arena with a solid ceiling, each with one
  opening `width` x `height` m at a random lateral position and a random sill height (0.3 m up to
  the ceiling less the opening less 0.3 m): through the windows only.
- `canopy`: `trees` trunks (radius 0.15-0.3 m, 3.5-4.8 m tall) each with `branches` horizontal boxes
  (1-2.5 m long, 0.15-0.25 m thick) at 1-3 m sticking out of it, and `beams` floating horizontal
  beams (3-8 m long, 0.2-0.3 m square, at 0.9-2.6 m) across the route within 30° of square to it, in a
  16 x 10 x 5 m open arena: under, over or around.
- `urban`: up to `blocks` box buildings (as many as fit; sides 1.2-3 m, yaw within ±15°, 0.6 m to
  `height_max` tall, streets of at least 0.8 m between their bounding circles) in a 16 x 12 x 5 m
  arena below a solid ceiling: over or around.
- `dodge`: spheres thrown (ballistic) across the straight-line route of a 16 x 10 x 6 m open arena,
  crossing it at 20-80 % of its length at 60-120° to it, at 1.5 m ± 0.3 m, just when the nominal
  ego (CRUISE_SPEED along the line, from TAKEOFF_TIME_3D) gets there; thrown from 0.5-1.5 m up, with
  horizontal speed, count and radius set by `level` (LEVELS), landing inside the arena.
  TAKEOFF_TIME_3D = 1.95 s is measured in MuJoCo with the `straight` planner (start at 1.5 m): the climb
  ends at about 1.7 s and the point 7 m along the line is passed at 8.95 s.
"""

from __future__ import annotations

import math
from types import MappingProxyType

import numpy as np

from quadplan.flight.airframe import QUAD_RADIUS
from quadplan.planners.params import Param
from quadplan.planners.voxels import DEFAULT_RESOLUTION, VoxelGrid
from quadplan.worlds import families as _f
from quadplan.worlds.families import CLEARANCE, CRUISE_SPEED, FEASIBILITY_MARGIN, Family, _r, _snap_yaw, _yaw
from quadplan.worlds.model import Obstacle
from quadplan.worlds.motion import GRAVITY, Motion, min_center_distance

ALTITUDE = 1.5              # m: start and goal, and `altitude`
QUAD_HALF_HEIGHT = 0.04     # m: the quad's collision cylinder (World.quad_half_height)
HORIZONTAL = QUAD_RADIUS + FEASIBILITY_MARGIN
VERTICAL = QUAD_HALF_HEIGHT + FEASIBILITY_MARGIN
TAKEOFF_TIME_3D = 1.95      # s: when a 1 m/s cruise along the line would have begun, climbing to 1.5 m (measured)
TIME_LIMIT = 60.0
NN_RATIO = 1.14             # mean nearest-neighbour distance / exclusion radius of saturated dart throwing
LEVELS = {                  # dodge: throws, horizontal speed (m/s), radius (m)
    "easy": (2, (2.0, 3.0), (0.25, 0.35)),
    "medium": (4, (3.5, 5.0), (0.2, 0.3)),
    "hard": (6, (5.5, 7.5), (0.15, 0.25)),
}


# ------------------------------------------------------------------------------------------- helpers

def at_rest(o: Obstacle) -> Obstacle | None:
    """Where an obstacle stays for good, as a static obstacle: itself when static, a `once` mover at its
    last point, a thrown one where it lands; None for one that never stops."""
    m = o.motion
    if m is None:
        return o
    if m.kind == "ballistic" or (m.kind == "waypoints" and m.mode == "once"):
        x, y, z = o.position3_at(1e9)
        return Obstacle(o.name, o.shape, (float(x), float(y)), o.radius, o.size, o.yaw, o.height, None, float(z))
    return None


def feasibility_voxels(obstacles, arena3, ceiling: bool, resolution: float = DEFAULT_RESOLUTION) -> VoxelGrid:
    """The voxel grid of the obstacles at rest for good, inflated as the 3-D planners inflate."""
    rest = [r for o in obstacles if (r := at_rest(o)) is not None]
    return VoxelGrid.from_obstacles(arena3, rest, HORIZONTAL, VERTICAL, resolution, ceiling=ceiling)


def _clear(o: Obstacle, points) -> bool:
    """Is the obstacle at least CLEARANCE from the points (x, y) horizontally, at every height and time?"""
    pts = np.asarray(points, dtype=float)
    if o.motion is None:
        return bool(o.distance(pts).min() >= CLEARANCE)
    reach = o.radius if o.shape != "box" else math.hypot(*o.half_size)
    return bool(np.min(min_center_distance(o.motion, o.origin, pts, o.half_height)) - reach >= CLEARANCE)


def _world(arena3, ceiling: bool, start, goal, obstacles) -> dict | None:
    """The Scenario's fields, or None when an obstacle crowds start or goal or no way is left."""
    ends = [(*start, ALTITUDE), (*goal, ALTITUDE)]
    obstacles = [o for o in obstacles if _clear(o, [start, goal])]
    grid = feasibility_voxels(obstacles, arena3, ceiling)
    if not grid.connected(ends[0], ends[1]):
        return None
    return dict(time_limit=TIME_LIMIT, altitude=ALTITUDE, arena=(arena3[0], arena3[1]),
                start=(float(start[0]), float(start[1])),
                start_heading=_snap_yaw(math.atan2(goal[1] - start[1], goal[0] - start[0])),
                goal=(float(goal[0]), float(goal[1])), goal_tolerance=0.3, obstacles=tuple(obstacles), dims=3,
                arena_height=arena3[2], ceiling=ceiling, start_z=ALTITUDE, goal_z=ALTITUDE)


def _ends(rng, length: float, width: float, inset: float = 1.0, sway: float = 1.0):
    """Start in the west, goal in the east, each within `sway` of the arena's middle line."""
    start = (inset, _r(width / 2 + rng.uniform(-sway, sway)))
    goal = (length - inset, _r(width / 2 + rng.uniform(-sway, sway)))
    return start, goal


def _box(name, x, y, sx, sy, height, z=None, yaw=0.0) -> Obstacle:
    return Obstacle(name, "box", (_r(x), _r(y)), size=(_r(sx), _r(sy)), yaw=yaw, height=_r(height),
                    z=None if z is None else _r(z))


def mean_nn(points) -> float:
    """Mean nearest-neighbour distance of points (n, 2), n >= 2."""
    p = np.asarray(points, dtype=float)
    d = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    return float(d.min(axis=1).mean())


def poisson_disc(rng, size, exclusion: float, misses: int = 60) -> np.ndarray:
    """Dart throwing over [0, size[0]] x [0, size[1]]: points at least `exclusion` apart, thrown until
    `misses` darts in a row land too close (close to saturation)."""
    points: list[np.ndarray] = []
    miss = 0
    while miss < misses:
        p = rng.uniform((0.0, 0.0), size)
        if points and np.min(np.hypot(*(np.asarray(points) - p).T)) < exclusion:
            miss += 1
            continue
        points.append(p)
        miss = 0
    return np.asarray(points)


# ------------------------------------------------------------------------------------------ families

FOREST = (24.0, 14.0, 6.0)


def _forest(rng, v):
    start, goal = _ends(rng, FOREST[0], FOREST[1])
    trees = [Obstacle(f"tree-{k}", "cylinder", (_r(x), _r(y)), radius=_r(v["radius"] * rng.uniform(0.6, 1.4)),
                      height=_r(rng.uniform(3.0, 5.0)))
             for k, (x, y) in enumerate(poisson_disc(rng, FOREST[:2], v["spacing"] / NN_RATIO))]
    # The spacing is measured on the trees that stay (none crowds start or goal).
    trees = [t for t in trees if _clear(t, [start, goal])]
    if len(trees) < 2 or abs(mean_nn([t.position for t in trees]) - v["spacing"]) > 0.1 * v["spacing"]:
        return None
    return _world(FOREST, False, start, goal, trees)


WINDOWS = (16.0, 8.0, 4.0)


def _windows(rng, v):
    length, width, top = WINDOWS
    start, goal = _ends(rng, length, width)
    walls = []
    w, h = v["width"], v["height"]
    for k, x in enumerate(np.linspace(4.0, 12.0, v["walls"]) + rng.uniform(-0.5, 0.5, v["walls"])):
        y = rng.uniform(0.8 + w / 2, width - 0.8 - w / 2)
        sill = rng.uniform(0.3, top - 0.3 - h)
        # The side pieces run 0.1 m past the arena's edges so that millimetre rounding leaves no slit.
        for part, lo, hi in (("south", -0.1, y - w / 2), ("north", y + w / 2, width + 0.1)):
            walls.append(_box(f"wall-{k}-{part}", x, (lo + hi) / 2, 0.2, hi - lo, top))
        walls.append(_box(f"wall-{k}-sill", x, y, 0.2, w + 0.02, sill))
        # The lintel's bottom on whole 2 mm, so that its height and centre are whole millimetres.
        bottom = round((sill + h) / 0.002) * 0.002
        walls.append(_box(f"wall-{k}-lintel", x, y, 0.2, w + 0.02, top - bottom, z=(top + bottom) / 2))
    return _world(WINDOWS, True, start, goal, walls)


CANOPY = (16.0, 10.0, 5.0)


def _canopy(rng, v):
    length, width, top = CANOPY
    start, goal = _ends(rng, length, width)
    out = []
    for k in range(v["trees"]):
        x, y = rng.uniform((0.5, 0.5), (length - 0.5, width - 0.5))
        out.append(Obstacle(f"tree-{k}", "cylinder", (_r(x), _r(y)), radius=_r(rng.uniform(0.15, 0.3)),
                            height=_r(rng.uniform(3.5, 4.8))))
        for b in range(v["branches"]):
            reach, yaw = rng.uniform(1.0, 2.5), _yaw(rng) * 2.0 - math.pi
            out.append(_box(f"branch-{k}-{b}", x + reach / 2 * math.cos(yaw), y + reach / 2 * math.sin(yaw),
                            reach, 0.2, rng.uniform(0.15, 0.25), z=rng.uniform(1.0, 3.0), yaw=_snap_yaw(yaw)))
    for k in range(v["beams"]):
        x, y = rng.uniform(3.0, length - 3.0), width / 2 + rng.uniform(-1.5, 1.5)
        side = rng.uniform(0.2, 0.3)
        yaw = _snap_yaw(math.pi / 2 + math.radians(rng.uniform(-30.0, 30.0)))
        out.append(_box(f"beam-{k}", x, y, rng.uniform(3.0, 8.0), side, side, z=rng.uniform(0.9, 2.6), yaw=yaw))
    return _world(CANOPY, False, start, goal, out)


URBAN = (16.0, 12.0, 5.0)


def _urban(rng, v):
    length, width, top = URBAN
    start, goal = _ends(rng, length, width)
    blocks: list[Obstacle] = []
    for k in range(v["blocks"]):
        for _ in range(30):
            sx, sy = rng.uniform(1.2, 3.0, 2)
            x, y = rng.uniform((1.5, 0.5), (length - 1.5, width - 0.5))
            reach = math.hypot(sx, sy) / 2
            if all(math.hypot(x - b.position[0], y - b.position[1]) >= reach + math.hypot(*b.half_size) + 0.8
                   for b in blocks):
                blocks.append(_box(f"block-{k}", x, y, sx, sy, rng.uniform(0.6, v["height_max"]),
                                   yaw=_snap_yaw(math.radians(rng.uniform(-15.0, 15.0)))))
                break
    return _world(URBAN, True, start, goal, blocks)


DODGE = (16.0, 10.0, 6.0)


def _throw(rng, name, start, goal, fraction, speeds, radii) -> Obstacle | None:
    """A ball that crosses the start-goal line `fraction` of the way, near the altitude, when the
    nominal ego is there; None when it would not land inside the arena."""
    length, width, top = DODGE
    line = np.subtract(goal, start)
    heading = math.atan2(line[1], line[0])
    cross = np.add(start, fraction * line)
    t_cross = TAKEOFF_TIME_3D + fraction * float(np.hypot(*line)) / CRUISE_SPEED
    angle = heading + math.radians(rng.uniform(60.0, 120.0)) * rng.choice([-1.0, 1.0])
    u = np.array([math.cos(angle), math.sin(angle)])
    speed, radius = rng.uniform(*speeds), _r(rng.uniform(*radii))
    z_cross, z0 = ALTITUDE + rng.uniform(-0.3, 0.3), rng.uniform(0.5, 1.5)
    # Thrown from 1.2-1.8 s of flight away (closer when the edge is nearer), and never before t = 0.
    tau = min(rng.uniform(1.2, 1.8), _f._ray_to_edge(cross, -u, 0.5, DODGE[:2]) / speed, t_cross)
    origin = cross - speed * tau * u
    vz = (z_cross - z0 + 0.5 * GRAVITY * tau * tau) / tau
    motion = Motion("ballistic", velocity=(_r(speed * u[0]), _r(speed * u[1]), _r(vz)),
                    start_time=_r(t_cross - tau))
    ball = Obstacle(name, "sphere", (_r(origin[0]), _r(origin[1])), radius=radius, height=2 * radius,
                    motion=motion, z=_r(z0))
    x, y, _ = ball.position3_at(1e9)
    apex = z0 + vz * vz / (2 * GRAVITY) + radius
    inside = radius <= x <= length - radius and radius <= y <= width - radius and apex < top
    return ball if inside and z0 - radius >= 0.0 else None


def _dodge(rng, v):
    start, goal = _ends(rng, DODGE[0], DODGE[1])
    count, speeds, radii = LEVELS[v["level"]]
    balls = []
    for k, f in enumerate(np.sort(rng.uniform(0.2, 0.8, count))):
        for _ in range(20):
            if (ball := _throw(rng, f"ball-{k}", start, goal, f, speeds, radii)) is not None:
                balls.append(ball)
                break
    if len(balls) < count:
        return None
    world = _world(DODGE, False, start, goal, balls)
    return None if world is None or len(world["obstacles"]) < count else world


def _family(name, summary, world, *declared) -> Family:
    return Family(name, summary, MappingProxyType({}), None, tuple(declared), world)


FAMILIES_3D = {f.name: f for f in (
    _family("forest", "trees of varied radius and height, Poisson-disc spaced, in a 24 x 14 x 6 m arena", _forest,
            Param("spacing", float, 4.0, "mean nearest-neighbour distance of the trees, m", 2.0, 8.0),
            Param("radius", float, 0.25, "mean trunk radius, m (each tree 0.6-1.4 times it)", 0.1, 0.5)),
    _family("windows", "walls across the arena, each with a window at a random height and place, below a "
            "ceiling", _windows,
            Param("walls", int, 3, "walls across the route", 1, 4),
            Param("width", float, 1.2, "window width, m", 1.0, 3.0),
            Param("height", float, 1.0, "window height, m", 0.6, 2.0)),
    _family("canopy", "trees with overhanging branches and beams across the route: under, over or around",
            _canopy,
            Param("trees", int, 6, "trees (trunks)", 0, 16),
            Param("branches", int, 2, "branches per tree", 0, 4),
            Param("beams", int, 3, "floating beams across the route", 0, 6)),
    _family("urban", "blocks of varied heights below a solid ceiling: over or around", _urban,
            Param("blocks", int, 10, "buildings wanted (as many as fit with the streets)", 0, 24),
            Param("height_max", float, 4.0, "tallest building, m (the ceiling is at 5 m)", 1.0, 4.4)),
    _family("dodge", "balls thrown across the start-goal line when the nominal ego (1 m/s from "
            f"t = {TAKEOFF_TIME_3D:g} s) gets there", _dodge,
            Param("level", str, "medium", "throws, speed and ball size: easy 2 at 2-3 m/s, medium 4 at 3.5-5 "
                  "m/s, hard 6 at 5.5-7.5 m/s", choices=tuple(LEVELS))),
)}

_f.REGISTRY.update(FAMILIES_3D)
