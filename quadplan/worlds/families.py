"""Seeded scenario generators: `FAMILY:SEED` (SPEC §2).

A family draws a random world from a `numpy.random.Generator` seeded by `[crc32(family), seed]`, so the
same family and seed give the same scenario on every run and machine with this numpy (never Python's
salted `hash`). Every world is feasible by construction, for every built-in planner at its defaults:
- start and goal stay at least CLEARANCE = QUAD_RADIUS + 0.3 m from every obstacle surface during the
  whole episode (for a moving obstacle: from every point of its path, a bound for any horizon);
- a path from start to goal exists with FEASIBILITY_MARGIN = 0.15 m of clearance beyond the quad's
  radius: on the grid planners' own occupancy grid (`planners.grid.OccupancyGrid.from_obstacles` at
  their 0.1 m resolution, inflated by QUAD_RADIUS + FEASIBILITY_MARGIN, the default inflation of
  astar, thetastar, dstar-lite and vo's global plan; no built-in planner inflates more by default),
  start and goal cells are free and connected. The obstacles on that grid are the static ones and
  the movers that halt for good (`once`), at their final point. A free cell centre is at least
  QUAD_RADIUS + 0.15 m from every footprint, so each grid path is also a truly collision-free
  polyline for the bare quad (the distance function is 1-Lipschitz), and `optimal_length` is finite.
Families may declare settable parameters (`Family.declared`, `planners.params.Param`, set as
`FAMILY[key=value,...]:SEED`); these 2-D families declare none, so that their worlds stay exactly
as they are. `REGISTRY` holds every family by name, these and the 3-D ones of
quadplan.worlds.families3d; `FAMILIES` only these.
A draw that fails is thrown away and the next draw of the same Generator is tried (so a world changes
only for seeds whose earlier draw failed a check; benchmarks/feasibility.py checks 10,000 seeds).

Common to all families: a 10 x 10 m arena, 60 s, altitude 1 m, goal tolerance 0.3 m; the start and
goal lie on opposite sides of the field centre (±0.5 m) along a random direction, 6.8-8.0 m apart
(clipped 0.7 m inside the arena), and the start heading points at the goal. Values are rounded to
millimetres (and yaws to 0.01°) so that a saved TOML file reads back to the same scenario.

`crossing` times its movers against the nominal ego, which flies the start-goal line at CRUISE_SPEED
= 1 m/s as if it had started at TAKEOFF_TIME = 1.37 s: a mover that crosses the line at distance s
from the start is there at t = 1.37 + s / 1. The offset is measured in MuJoCo (the `straight`
planner, as for paper-dynamic): the climb to 1 m ends at 1.16 s and the point 4.85 m along the line
is passed at 6.22 s. (With the 3 s a take-off was first guessed to take, the ego passed before
almost every mover: 2 encounters in 40 worlds, against 40 in 40 with 1.37 s.)

The families and their difficulty parameters (`FAMILIES[name].params`; a pair is a uniform range,
counts inclusive):
- `sparse`: `count` 3-6 obstacles, `box_share` 40 % boxes (sides `box_side` 0.4-1.6 m, any yaw), the
  rest pillars (`radius` 0.3-0.7 m); `on_line_share` half of them centred within 0.5 m of the
  start-goal line between 25 % and 75 % of the way, the rest anywhere.
- `dense`: the same with `count` 14-22, radius 0.25-0.55 m, sides 0.4-1.2 m, half boxes, a fifth on
  the line.
- `crossing`: `movers` 2-4 quad-sized cylinders (`mover_radius` 0.25-0.35 m) at `speed` 0.6-1.5 m/s,
  crossing the line at `cross_at` 25-80 % of its length at `cross_angle` 50-130° to it, entering
  from the arena edge (or starting later/closer so as to be on time), flying on to the far edge and
  halting (`once`) or shuttling back (`pingpong`); plus `pillars` 0-2 static pillars off the line and
  off the movers' paths.
- `trap`: `traps` 1-2 traps of 0.2-0.3 m thick boxes, a U (`u_share` 70 %: back wall and two arms)
  or an L (back wall and one arm), `width` 1.6-2.6 m inside, `depth` 1.0-1.8 m, opening towards the
  start, the back wall at `back_at` 40-75 % of the line, the first trap centred on it (`offset`
  ±0.3 m), a second one within ±1.5 m of it, turned by up to `twist` ±10° against it; plus `pillars`
  0-3.
- `corridor`: start in the west, goal in the east; `walls` 2-3 north-south walls, `thickness`
  0.2-0.35 m, each with one `gap` of 1.0-1.6 m, successive gaps at least 2 m apart (a zig-zag).
- `swarm`: `movers` 5-8 cylinders (0.2-0.4 m) at 0.4-1.2 m/s, half of them (`circle_share`) on
  circles of radius `orbit` 0.8-2.0 m, the others shuttling (`loop`/`pingpong`) through 1-2 random
  points, none of them ever near the start or goal; plus `pillars` 0-3 off their paths.
"""

from __future__ import annotations

import math
import re
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from scipy import ndimage

from quadplan.flight.airframe import QUAD_RADIUS
from quadplan.planners.base import ObstacleState
from quadplan.planners.grid import DEFAULT_RESOLUTION, OccupancyGrid
from quadplan.planners.params import Param, PlannerSpec, format_value, resolve
from quadplan.worlds.geometry import bounding_radius, footprint_distance
from quadplan.worlds.model import Obstacle, Scenario
from quadplan.worlds.motion import Motion, min_center_distance

ARENA = (10.0, 10.0)
TIME_LIMIT = 60.0
CLEARANCE = QUAD_RADIUS + 0.3   # m: start/goal to any obstacle surface, whole episode
FEASIBILITY_MARGIN = 0.15       # m beyond QUAD_RADIUS: >= every built-in planner's default inflation margin
TAKEOFF_TIME = 1.37             # s: when a 1 m/s cruise along the line would have begun (measured)
CRUISE_SPEED = 1.0              # m/s: nominal ego speed along the start-goal line
MAX_DRAWS = 500                 # draws before giving up (none of the families comes close)


@dataclass(frozen=True)
class Family:
    """A generator and its documented difficulty parameters."""

    name: str
    summary: str
    params: MappingProxyType
    # (rng, start, goal, params) -> obstacles, or None to reject the draw
    build: Callable[[np.random.Generator, np.ndarray, np.ndarray, MappingProxyType], list[Obstacle] | None]
    # Settable parameters, declared as planners declare theirs (`FAMILY[key=value,...]:SEED`); the 2-D
    # families have none (their ranges above are fixed, so that their worlds stay as they are).
    declared: tuple[Param, ...] = ()
    # A 3-D family (quadplan.worlds.families3d) draws a whole world: (rng, values) -> the Scenario's
    # fields, or None to reject the draw; `build` is then unused.
    world: Callable[[np.random.Generator, dict], dict | None] | None = None

    def describe(self) -> str:
        """One line: the summary and every parameter with its unit (a 3-D family: its defaults)."""
        if self.world is not None:
            def settable(p):
                span = "|".join(p.choices) if p.choices else f"{p.minimum:g}-{p.maximum:g}"
                return f"{p.name}={format_value(p.default)} in {span}"

            return f"{self.summary} ({', '.join(settable(p) for p in self.declared)})"
        def fmt(key, v):
            text = "-".join(f"{x:g}" for x in v) if isinstance(v, tuple) else f"{v:g}"
            unit = _UNITS.get(key, "")
            return f"{key} {text}{unit and ' ' + unit}"

        return (f"{self.summary} ({', '.join(fmt(k, v) for k, v in self.params.items())}); "
                f"a path clear by the quad's radius + {FEASIBILITY_MARGIN:g} m exists")


_UNITS = {"radius": "m", "box_side": "m", "mover_radius": "m", "speed": "m/s", "cross_angle": "deg",
          "width": "m", "depth": "m", "thickness": "m", "twist": "deg", "offset": "m", "gap": "m",
          "orbit": "m"}


# ------------------------------------------------------------------------------------------- helpers

def _r(x: float) -> float:
    return round(float(x), 3)


def _yaw(rng: np.random.Generator) -> float:
    return math.radians(round(float(rng.uniform(0.0, 180.0)), 2))


def _snap_yaw(rad: float) -> float:
    return math.radians(round(math.degrees(rad), 2))


def _endpoints(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    phi = rng.uniform(0.0, 2 * math.pi)
    half = rng.uniform(3.4, 4.0)
    centre = np.array(ARENA) / 2 + rng.uniform(-0.5, 0.5, 2)
    u = np.array([math.cos(phi), math.sin(phi)])
    lo, hi = 0.7, np.array(ARENA) - 0.7
    start = np.round(np.clip(centre - half * u, lo, hi), 3)
    goal = np.round(np.clip(centre + half * u, lo, hi), 3)
    return start, goal


def _along(start, goal, s: float, lateral: float) -> np.ndarray:
    """The point s of the way from start to goal, moved `lateral` metres to the left of the line."""
    d = goal - start
    u = d / np.hypot(*d)
    return start + s * d + lateral * np.array([-u[1], u[0]])


def _pillar_or_box(rng, name, centre, box_share, radius, side) -> Obstacle:
    pos = (_r(centre[0]), _r(centre[1]))
    if rng.random() < box_share:
        size = (_r(rng.uniform(*side)), _r(rng.uniform(*side)))
        return Obstacle(name, "box", pos, size=size, yaw=_yaw(rng))
    return Obstacle(name, "cylinder", pos, radius=_r(rng.uniform(*radius)))


def _clear_of(o: Obstacle, points, margin: float = CLEARANCE) -> bool:
    """Is every point at least `margin` from the obstacle's surface at all times?"""
    if o.motion is None:
        d = footprint_distance(np.asarray(points, dtype=float), o.shape, o.position, o.radius, o.half_size,
                               o.yaw)
        return bool(d.min() >= margin)
    reach = bounding_radius(o.shape, o.radius, o.half_size)
    return bool(np.min(min_center_distance(o.motion, o.position, np.asarray(points, dtype=float).reshape(-1, 2)))
                - reach >= margin)


def _persistent(obstacles) -> list[ObstacleState]:
    """The obstacles that stay where they are for good: the static ones, and `once` movers at the point
    where they halt."""
    out = []
    for o in obstacles:
        if o.motion is None:
            position = o.position
        elif o.motion.kind == "waypoints" and o.motion.mode == "once":
            position = o.motion.points[-1]
        else:
            continue
        out.append(ObstacleState(o.name, o.shape, np.asarray(position, dtype=float), np.zeros(2), o.radius,
                                 o.half_size, o.yaw, o.height, False))
    return out


def feasibility_grid(obstacles, arena=ARENA, margin: float = FEASIBILITY_MARGIN) -> OccupancyGrid:
    """The grid planners' occupancy grid of the persistent obstacles, inflated by QUAD_RADIUS + margin."""
    return OccupancyGrid.from_obstacles(tuple(arena), _persistent(obstacles), QUAD_RADIUS + margin,
                                        DEFAULT_RESOLUTION)


def path_exists(obstacles, start, goal, arena=ARENA, margin: float = FEASIBILITY_MARGIN) -> bool:
    """Are start and goal free and connected on `feasibility_grid`?

    Connected components with 4-connectivity: the grid planners move 8-connected, but a diagonal move
    needs both orthogonal neighbours free, so the two reach exactly the same cells."""
    grid = feasibility_grid(obstacles, arena, margin)
    a, b = grid.cell_of(start), grid.cell_of(goal)
    if not (grid.is_free(a) and grid.is_free(b)):
        return False
    labels, _ = ndimage.label(~grid.blocked)
    return bool(labels[a] == labels[b])


def _place(rng, draw: Callable[[], Obstacle], keep_clear, tries: int = 30) -> Obstacle | None:
    """Draw an obstacle until it keeps clear of `keep_clear`; None after `tries` draws."""
    for _ in range(tries):
        o = draw()
        if _clear_of(o, keep_clear):
            return o
    return None


def _pillars(rng, p, start, goal, movers=(), off_line: bool = False) -> list[Obstacle]:
    """`pillars` static pillars (`radius`) clear of start and goal, of the movers' paths (by 0.1 m) and,
    with `off_line`, of the start-goal line (by CLEARANCE)."""
    out = []
    for k in range(int(rng.integers(p["pillars"][0], p["pillars"][1] + 1))):
        def draw(k=k):
            centre = rng.uniform(0.5, np.array(ARENA) - 0.5)
            return Obstacle(f"pillar-{k}", "cylinder", (_r(centre[0]), _r(centre[1])),
                            radius=_r(rng.uniform(*p["radius"])))

        o = _place(rng, draw, (start, goal))
        if o is None or (off_line and _line_clearance(o, start, goal) < CLEARANCE):
            continue
        if all(_clear_of(m, [np.asarray(o.position)], o.radius + 0.1) for m in movers):
            out.append(o)
    return out


# ------------------------------------------------------------------------------------------ families

def _scatter(rng, start, goal, p, count_key="count"):
    """Pillars and boxes: a share on the start-goal line, the rest anywhere in the field."""
    n = int(rng.integers(p[count_key][0], p[count_key][1] + 1))
    on_line = round(n * p["on_line_share"])
    obstacles = []
    for k in range(n):
        def draw(k=k):
            if k < on_line:
                centre = _along(start, goal, rng.uniform(0.25, 0.75), rng.uniform(-0.5, 0.5))
            else:
                centre = rng.uniform(0.5, np.array(ARENA) - 0.5)
            return _pillar_or_box(rng, f"obstacle-{k}", centre, p["box_share"], p["radius"], p["box_side"])

        o = _place(rng, draw, (start, goal))
        if o is not None:
            obstacles.append(o)
    return obstacles


def _build_sparse(rng, start, goal, p):
    return _scatter(rng, start, goal, p)


def _build_dense(rng, start, goal, p):
    return _scatter(rng, start, goal, p)


def _build_crossing(rng, start, goal, p):
    line = goal - start
    length = float(np.hypot(*line))
    heading = math.atan2(line[1], line[0])
    n = int(rng.integers(p["movers"][0], p["movers"][1] + 1))
    # Crossing points spread along the line so that encounters come one after another.
    fractions = np.sort(rng.uniform(*p["cross_at"], n))
    obstacles: list[Obstacle] = []
    for k, f in enumerate(fractions):
        cross = start + f * line
        angle = heading + math.radians(rng.uniform(*p["cross_angle"])) * rng.choice([-1.0, 1.0])
        u = np.array([math.cos(angle), math.sin(angle)])
        speed = _r(rng.uniform(*p["speed"]))
        t_cross = TAKEOFF_TIME + f * length / CRUISE_SPEED
        # Enter from the arena edge behind the crossing point (or later, if that is too far to make it
        # in time) and fly on to the edge ahead.
        lead = min(_ray_to_edge(cross, -u), speed * t_cross)
        origin = np.round(cross - lead * u, 3)
        end = np.round(cross + _ray_to_edge(cross, u) * u, 3)
        start_time = _r(max(t_cross - lead / speed, 0.0))
        mode = str(rng.choice(["once", "pingpong"]))
        motion = Motion("waypoints", speed, points=((float(end[0]), float(end[1])),), mode=mode,
                        start_time=start_time)
        o = Obstacle(f"mover-{k}", "cylinder", (float(origin[0]), float(origin[1])),
                     radius=_r(rng.uniform(*p["mover_radius"])), motion=motion)
        if _clear_of(o, (start, goal)):
            obstacles.append(o)
    if not obstacles:
        return None  # a crossing world without a crossing: draw again
    # Pillars off the line: the movers' timing assumes the ego flies it.
    return obstacles + _pillars(rng, p, start, goal, movers=obstacles, off_line=True)


def _ray_to_edge(p, u, inset: float = 0.3, arena=ARENA) -> float:
    """Distance from p along unit u to the arena boundary moved `inset` inwards."""
    lo, hi = inset, np.array(arena) - inset
    with np.errstate(divide="ignore"):
        t = np.where(u > 0, (hi - p) / u, np.where(u < 0, (lo - p) / u, np.inf))
    return max(float(np.min(t)), 0.0)


def _line_clearance(o: Obstacle, start, goal) -> float:
    d = goal - start
    s = np.clip(np.dot(np.asarray(o.position) - start, d) / np.dot(d, d), 0.0, 1.0)
    return float(o.distance(start + s * d))


def _build_trap(rng, start, goal, p):
    line = goal - start
    length = float(np.hypot(*line))
    heading = math.atan2(line[1], line[0])
    obstacles: list[Obstacle] = []
    n = int(rng.integers(p["traps"][0], p["traps"][1] + 1))
    for k, f in enumerate(np.sort(rng.uniform(*p["back_at"], n))):
        kind = "U" if rng.random() < p["u_share"] else "L"
        width, depth = rng.uniform(*p["width"]), rng.uniform(*p["depth"])
        thick = rng.uniform(*p["thickness"])
        yaw = heading + math.radians(rng.uniform(-p["twist"], p["twist"]))
        lateral = rng.uniform(-p["offset"], p["offset"]) if k == 0 else rng.uniform(-1.5, 1.5)
        back = _along(start, goal, f, lateral)
        u = np.array([math.cos(yaw), math.sin(yaw)])   # towards the goal: the U opens against it
        v = np.array([-u[1], u[0]])
        pieces = [("back", back, (thick, width + thick))]
        sides = (1.0, -1.0) if kind == "U" else (float(rng.choice([1.0, -1.0])),)
        for side in sides:
            centre = back - (depth / 2) * u + side * (width / 2) * v
            pieces.append(("left" if side > 0 else "right", centre, (depth, thick)))
        trap = [Obstacle(f"trap-{k}-{part}", "box", (_r(c[0]), _r(c[1])), size=(_r(s[0]), _r(s[1])),
                         yaw=_snap_yaw(yaw)) for part, c, s in pieces]
        if all(_clear_of(o, (start, goal)) for o in trap) and f * length > depth + CLEARANCE:
            obstacles.extend(trap)
    if not obstacles:
        return None  # no trap fitted: draw again
    return obstacles + _pillars(rng, p, start, goal)


def _build_corridor(rng, start, goal, p):
    # Walls across the field perpendicular to x; start and goal were set west and east by _endpoints_we.
    n = int(rng.integers(p["walls"][0], p["walls"][1] + 1))
    xs = np.linspace(2.6, 7.4, n) + rng.uniform(-0.3, 0.3, n)
    obstacles = []
    previous_gap = None
    for k, x in enumerate(xs):
        thick = rng.uniform(*p["thickness"])
        gap = rng.uniform(*p["gap"])
        # Successive gaps at least 2 m apart across the field force a zig-zag.
        for _ in range(20):
            y = rng.uniform(1.2, ARENA[1] - 1.2)
            if previous_gap is None or abs(y - previous_gap) >= 2.0:
                break
        previous_gap = y
        # The pieces run 0.1 m past the arena's edges so that millimetre rounding leaves no slit.
        for part, lo, hi in (("south", -0.1, y - gap / 2), ("north", y + gap / 2, ARENA[1] + 0.1)):
            if hi - lo > 0.05:
                obstacles.append(Obstacle(f"wall-{k}-{part}", "box", (_r(x), _r((lo + hi) / 2)),
                                          size=(_r(thick), _r(hi - lo))))
    return [o for o in obstacles if _clear_of(o, (start, goal))]


def _build_swarm(rng, start, goal, p):
    obstacles: list[Obstacle] = []
    n = int(rng.integers(p["movers"][0], p["movers"][1] + 1))
    for k in range(n):
        def draw(k=k):
            radius = _r(rng.uniform(*p["mover_radius"]))
            speed = _r(rng.uniform(*p["speed"]))
            pos = np.round(rng.uniform(0.8, np.array(ARENA) - 0.8), 3)
            if rng.random() < p["circle_share"]:
                orbit = rng.uniform(*p["orbit"])
                angle = rng.uniform(0, 2 * math.pi)
                centre = np.round(pos - orbit * np.array([math.cos(angle), math.sin(angle)]), 3)
                motion = Motion("circle", speed * float(rng.choice([-1.0, 1.0])),
                                center=(float(centre[0]), float(centre[1])))
            else:
                count = int(rng.integers(1, 3))
                pts = np.round(rng.uniform(0.8, np.array(ARENA) - 0.8, (count, 2)), 3)
                motion = Motion("waypoints", speed, points=tuple((float(x), float(y)) for x, y in pts),
                                mode=str(rng.choice(["loop", "pingpong"])))
            return Obstacle(f"mover-{k}", "cylinder", (float(pos[0]), float(pos[1])), radius=radius,
                            motion=motion)

        o = _place(rng, draw, (start, goal))
        if o is not None:
            obstacles.append(o)
    return obstacles + _pillars(rng, p, start, goal, movers=obstacles)


def _endpoints_we(rng) -> tuple[np.ndarray, np.ndarray]:
    """West-to-east start and goal for `corridor` (its walls run north-south)."""
    start = np.round([rng.uniform(0.6, 1.2), rng.uniform(1.0, ARENA[1] - 1.0)], 3)
    goal = np.round([rng.uniform(ARENA[0] - 1.2, ARENA[0] - 0.6), rng.uniform(1.0, ARENA[1] - 1.0)], 3)
    return start, goal


def _family(name, summary, build, **params) -> Family:
    return Family(name, summary, MappingProxyType(params), build)


FAMILIES: dict[str, Family] = {f.name: f for f in (
    _family("sparse", "a few pillars and boxes, half of them on the start-goal line", _build_sparse,
            count=(3, 6), on_line_share=0.5, box_share=0.4, radius=(0.3, 0.7), box_side=(0.4, 1.6)),
    _family("dense", "many pillars and boxes scattered over the field", _build_dense,
            count=(14, 22), on_line_share=0.2, box_share=0.5, radius=(0.25, 0.55), box_side=(0.4, 1.2)),
    _family("crossing", "quad-sized movers crossing the start-goal line just when the nominal ego "
            f"(1 m/s along the line from t = {TAKEOFF_TIME:g} s) gets there", _build_crossing,
            movers=(2, 4), cross_at=(0.25, 0.8), cross_angle=(50.0, 130.0), speed=(0.6, 1.5),
            mover_radius=(0.25, 0.35), pillars=(0, 2), radius=(0.3, 0.6)),
    _family("trap", "U- and L-shaped box traps opening towards the start across the start-goal line",
            _build_trap, traps=(1, 2), u_share=0.7, back_at=(0.4, 0.75), width=(1.6, 2.6),
            depth=(1.0, 1.8), thickness=(0.2, 0.3), twist=10.0, offset=0.3, pillars=(0, 3),
            radius=(0.25, 0.5)),
    _family("corridor", "walls across the field, each with one gap, successive gaps >= 2 m apart",
            _build_corridor, walls=(2, 3), gap=(1.0, 1.6), thickness=(0.2, 0.35)),
    _family("swarm", "movers orbiting or shuttling all over the field, plus a few pillars", _build_swarm,
            movers=(5, 8), speed=(0.4, 1.2), mover_radius=(0.2, 0.4), circle_share=0.5,
            orbit=(0.8, 2.0), pillars=(0, 3), radius=(0.25, 0.5)),
)}


# Every family by name, the 2-D ones above and the 3-D ones of quadplan.worlds.families3d (which add
# themselves when their module runs): what references resolve. FAMILIES keeps the 2-D ones, the worlds
# of SPEC §2 whose properties tests/test_families.py checks family by family.
REGISTRY: dict[str, Family] = dict(FAMILIES)


def family_rng(family: str, seed: int) -> np.random.Generator:
    """The Generator for one family and seed: a stable function of both (crc32, not `hash`)."""
    return np.random.default_rng([zlib.crc32(family.encode()), int(seed)])


def family_spec(family: str, given: dict | None = None) -> PlannerSpec:
    """The family's parameters `given` (text or typed values) validated against its declaration: the
    non-default ones, sorted; `.label` is the normalised `FAMILY[key=value,...]`. KeyError for an
    unknown family, `planners.params.SpecError` for a bad key, value, type or range."""
    if family not in REGISTRY:
        raise KeyError(f"unknown family {family!r} (known: {', '.join(REGISTRY)})")
    return resolve(family, REGISTRY[family].declared, given or {})


def _scenario_name(label: str, seed: int) -> str:
    """`forest-7`, `forest-spacing-3-7`: a scenario name (lowercase letters, digits, '-')."""
    return re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-")[:48] + f"-{seed}"


def generate(family: str, seed: int, params: dict | None = None) -> Scenario:
    """The scenario `FAMILY[params]:SEED`: the first feasible draw of the family's Generator."""
    spec = family_spec(family, params)
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    fam = REGISTRY[family]
    rng = family_rng(family, seed)
    if fam.world is not None:
        values = {p.name: p.default for p in fam.declared} | spec.kwargs
        for _ in range(MAX_DRAWS):
            fields = fam.world(rng, values)
            if fields is not None:
                return Scenario(name=_scenario_name(spec.label, seed),
                                description=f"{spec.label} seed {seed}: {fam.describe()}",
                                source=f"{spec.label}:{seed}", **fields)
        raise RuntimeError(f"{spec.label}:{seed}: no feasible draw in {MAX_DRAWS}")
    for _ in range(MAX_DRAWS):
        start, goal = _endpoints_we(rng) if family == "corridor" else _endpoints(rng)
        obstacles = fam.build(rng, start, goal, fam.params)
        if obstacles is None:  # every builder keeps its obstacles clear of start and goal
            continue
        if not path_exists(obstacles, start, goal):
            continue
        heading = math.atan2(goal[1] - start[1], goal[0] - start[0])
        return Scenario(
            name=f"{family}-{seed}", description=f"{family} seed {seed}: {fam.describe()}",
            time_limit=TIME_LIMIT, altitude=1.0, arena=ARENA,
            start=(float(start[0]), float(start[1])), start_heading=_snap_yaw(heading),
            goal=(float(goal[0]), float(goal[1])), goal_tolerance=0.3, obstacles=tuple(obstacles),
            source=f"{family}:{seed}")
    raise RuntimeError(f"{family}:{seed}: no feasible draw in {MAX_DRAWS}")


# The 3-D families build on the helpers above and add themselves to REGISTRY when their module runs.
import quadplan.worlds.families3d  # noqa: E402, F401
