"""Scenarios: the schema of SPEC §1, its strict validation, built-ins, and the references of SPEC §2.

A scenario file is read with `tomllib` and checked completely before anything runs: every rule it
breaks raises `ScenarioError`, whose text is `"<where>: <field>: <problem>"` (`where` is the file or
reference, `field` a dotted path such as `obstacles[2].motion.speed`). Inside the code angles are
radians; the file gives headings and yaws in degrees.

Validation rules beyond SPEC §1's list (each keeps the 2-D benchmark honest):
- keys that belong to another variant are errors, not ignored: `radius` on a box, `size`/`yaw` on a
  cylinder, `center` on waypoints, `points`/`mode` on a circle;
- an obstacle must be taller than the flight altitude (the planners and metrics see only footprints);
- obstacle names match `^[A-Za-z0-9_-]+$` (they become MJCF body names);
- `start_time` >= 0; a waypoint path of zero total length counts as "no path".

Limits (`LIMITS`, each an error naming the field): a world within them runs in bounded memory and
time (the per-step mover track of the episode loop is 24 bytes x movers x steps: at 600 s and 500 Hz
with 20 movers, 144 MB, filled in about 7 s; the `optimal_length` graph at 200 obstacles takes
under 2 s, tests/test_limits.py).

| what | limit |
|---|---|
| arena side (`arena.size`) | <= MAX_ARENA_SIZE = 100 m |
| `time_limit` | <= MAX_TIME_LIMIT = 600 s |
| obstacles / of them moving | <= MAX_OBSTACLES = 200 / MAX_MOVING_OBSTACLES = 20 |
| waypoints per mover (`points`) | <= MAX_WAYPOINTS = 100 |
| `name`, obstacle names | <= MAX_NAME_LENGTH = 64 characters; `description` <= 4000 |
| coordinates (positions, points, centres) | within MAX_COORDINATE = 1000 m of the origin |
| lengths (radius, box sides, goal tolerance) | <= MAX_ARENA_SIZE |
| `altitude` / obstacle `height` | <= MAX_ALTITUDE = 20 m / <= MAX_HEIGHT = 50 m |
| angles (`heading`, `yaw`) | within ±360° |
| `speed` | <= MAX_SPEED = 50 m/s (|speed| for circles); `start_time` <= MAX_TIME_LIMIT |
| the file | <= MAX_FILE_BYTES = 4 MB; TOML nested at most as deep as tomllib's recursion allows |
| seeds (`FAMILY:SEED`, `FAMILY:A-B`) | 0 <= seed < MAX_SEED = 2**31; a range holds <= MAX_SEED_RANGE seeds |
| family parameters (`FAMILY[key=value,...]`) | the family's declaration (`quadplan scenarios FAMILY`) |

Integers too large for a double (beyond ±1.8e308) are rejected by name like any other bad number.
"""

from __future__ import annotations

import difflib
import hashlib
import math
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from quadplan.common import safeio
from quadplan.planners.params import SpecError, split_spec
from quadplan.worlds import families
from quadplan.worlds.model import DEFAULT_HEIGHT, Motion, Obstacle, Scenario
from quadplan.worlds.motion import GRAVITY, landing_time, waypoint_path

__all__ = ["DEFAULT_HEIGHT", "LIMITS", "MAX_SEED", "Motion", "Obstacle", "Scenario", "ScenarioError",
           "builtin_descriptions", "builtin_names", "expand_scenario_refs", "family_descriptions",
           "load_scenario", "load_scenario_file", "parse_scenario", "scenario_to_toml"]

SHAPES = ("cylinder", "box", "sphere")
MOTION_KINDS = ("waypoints", "circle", "ballistic")
MOTION_MODES = ("once", "loop", "pingpong")
NAME_PATTERN = re.compile(r"^[a-z0-9-]+$")
OBSTACLE_NAME_PATTERN = re.compile(r"^[A-Za-z0-9_-]+$")

DEFAULT_TIME_LIMIT = 60.0
DEFAULT_ALTITUDE = 1.0
DEFAULT_TOLERANCE = 0.3

# Limits (see the module docstring).
MAX_ARENA_SIZE = 100.0          # m per side
MAX_TIME_LIMIT = 600.0          # s
MAX_OBSTACLES = 200
MAX_MOVING_OBSTACLES = 20
MAX_WAYPOINTS = 100             # per moving obstacle
MAX_NAME_LENGTH = 64            # characters: scenario and obstacle names
MAX_DESCRIPTION_LENGTH = 4000   # characters
MAX_COORDINATE = 1000.0         # m: |x|, |y| of every position, waypoint and circle centre
MAX_ALTITUDE = 20.0             # m
MAX_HEIGHT = 50.0               # m: obstacle height
MAX_ANGLE = 360.0               # deg: |heading|, |yaw|
MAX_SPEED = 50.0                # m/s
MAX_GRAVITY = 100.0             # m/s^2, a ballistic motion's
MAX_FILE_BYTES = 4 * 2**20      # bytes of a scenario file
MAX_SEED = 2**31                # seeds are 0 <= seed < MAX_SEED (fits a C int and numpy's int32)
MAX_SEED_RANGE = 100_000        # seeds in one FAMILY:A-B
LIMITS = {"arena.size": MAX_ARENA_SIZE, "time_limit": MAX_TIME_LIMIT, "obstacles": MAX_OBSTACLES,
          "moving obstacles": MAX_MOVING_OBSTACLES, "motion.points": MAX_WAYPOINTS,
          "name": MAX_NAME_LENGTH, "description": MAX_DESCRIPTION_LENGTH, "coordinate": MAX_COORDINATE,
          "altitude": MAX_ALTITUDE, "height": MAX_HEIGHT, "angle": MAX_ANGLE, "speed": MAX_SPEED,
          "file bytes": MAX_FILE_BYTES, "seed": MAX_SEED, "seed range": MAX_SEED_RANGE, "gravity": MAX_GRAVITY}


class ScenarioError(ValueError):
    """A scenario that cannot be used; `str(e)` is `"<where>: <field>: <problem>"` (a `where` longer
    than 240 characters is shown shortened in the middle, so the line stays one readable line)."""

    def __init__(self, where: str, field: str, problem: str):
        self.where, self.field, self.problem = str(where), field, problem
        shown = self.where if len(self.where) <= 240 else f"{self.where[:160]}...{self.where[-60:]}"
        super().__init__(f"{shown}: {field}: {problem}")


# --------------------------------------------------------------------------------------------- parsing

_TOP_KEYS = {"name", "description", "time_limit", "altitude", "arena", "start", "goal", "obstacles"}
_TABLE_KEYS = {"arena": {"size", "ceiling"}, "start": {"position", "heading"}, "goal": {"position", "tolerance"}}
_OBSTACLE_KEYS = {"name", "shape", "position", "radius", "size", "yaw", "height", "motion"}
_SHAPE_ONLY = {"radius": ("cylinder", "sphere"), "size": ("box",), "yaw": ("box",), "height": ("cylinder", "box")}
_MOTION_KEYS = {"kind", "speed", "points", "mode", "center", "start_time", "velocity", "gravity"}
_KIND_ONLY = {"points": ("waypoints",), "mode": ("waypoints",), "center": ("circle",), "speed": ("waypoints", "circle"),
              "velocity": ("ballistic",), "gravity": ("ballistic",)}
_TYPE_NAMES = {str: "string", bool: "boolean", int: "integer", float: "float", list: "array", dict: "table"}


def _type_name(value) -> str:
    return _TYPE_NAMES.get(type(value), type(value).__name__)


class _Reader:
    """Reads one TOML table, naming every problem by its dotted field path."""

    def __init__(self, where: str, data, path: str, allowed: set[str]):
        self.where, self.path = where, path
        if not isinstance(data, dict):
            self.fail(None, f"expected a table, got {_type_name(data)}")
        self.data = data
        for key in data:
            if key not in allowed:
                hint = difflib.get_close_matches(key, sorted(allowed), n=1)
                self.fail(key, "unknown key" + (f" (did you mean {hint[0]!r}?)" if hint else
                                                 f" (expected one of: {', '.join(sorted(allowed))})"))

    def field(self, key: str | None) -> str:
        if key is None:
            return self.path
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key: str | None, problem: str):
        raise ScenarioError(self.where, self.field(key), problem)

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, required: bool):
        if key not in self.data:
            if required:
                self.fail(key, "missing required key")
            return None
        return self.data[key]

    def string(self, key: str, default: str | None = None, max_length: int = MAX_NAME_LENGTH) -> str:
        value = self.raw(key, default is None)
        if value is None:
            return default
        if not isinstance(value, str):
            self.fail(key, f"expected a string, got {_type_name(value)}")
        if len(value) > max_length:
            self.fail(key, f"too long: {len(value)} characters (at most {max_length})")
        return value

    def _to_float(self, value, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, f"expected a number, got {_type_name(value)}")
        try:
            value = float(value)
        except OverflowError:  # an integer beyond the range of a double
            self.fail(key, f"number too large ({len(str(abs(value)))} digits)")
        if not math.isfinite(value):
            self.fail(key, f"must be finite, got {value}")
        return value

    def number(self, key: str, default: float | None = None, positive: bool = False,
               nonnegative: bool = False, nonzero: bool = False, bound: float | None = None,
               unit: str = "") -> float:
        """A finite number; with `bound`, |value| <= bound (`unit` names the bound's unit)."""
        value = self.raw(key, default is None)
        if value is None:
            return default
        value = self._to_float(value, key)
        if positive and not value > 0:
            self.fail(key, f"must be > 0, got {value:g}")
        if nonnegative and not value >= 0:
            self.fail(key, f"must be >= 0, got {value:g}")
        if nonzero and value == 0:
            self.fail(key, "must be non-zero")
        if bound is not None and abs(value) > bound:
            self.fail(key, f"{value:g} is beyond the limit of {'±' if value < 0 else ''}{bound:g}"
                           f"{unit and ' ' + unit}")
        return value

    def _pair(self, value, key: str, positive: bool = False, bound: float = MAX_COORDINATE,
              unit: str = "m", lengths: tuple[int, ...] = (2,)) -> tuple[float, ...]:
        """An array of numbers of one of `lengths` entries (2: (x, y); 3: (x, y, z), SPEC §7)."""
        if not isinstance(value, list) or len(value) not in lengths:
            got = f"{len(value)} items" if isinstance(value, list) else _type_name(value)
            self.fail(key, f"expected an array of {' or '.join(map(str, lengths))} numbers, got {got}")
        pair = tuple(self._to_float(v, key) for v in value)
        shown = ", ".join(f"{v:g}" for v in pair)
        if positive and not min(pair) > 0:
            self.fail(key, f"{'both' if len(pair) == 2 else 'all'} values must be > 0, got [{shown}]")
        if max(abs(v) for v in pair) > bound:
            self.fail(key, f"[{shown}] is beyond the limit of {bound:g} {unit}"
                           + ("" if positive else " from the origin"))
        return pair

    def pair(self, key: str, default=None, positive: bool = False, bound: float = MAX_COORDINATE,
             lengths: tuple[int, ...] = (2,)) -> tuple[float, ...] | None:
        value = self.raw(key, default is None)
        return default if value is None else self._pair(value, key, positive, bound, lengths=lengths)

    def pairs(self, key: str, max_count: int = MAX_WAYPOINTS,
              lengths: tuple[int, ...] = (2,)) -> tuple[tuple[float, ...], ...]:
        value = self.raw(key, True)
        if not isinstance(value, list):
            self.fail(key, f"expected an array of [x, y] points, got {_type_name(value)}")
        if len(value) > max_count:
            self.fail(key, f"too many points: {len(value)} (at most {max_count})")
        return tuple(self._pair(v, f"{key}[{i}]", lengths=lengths) for i, v in enumerate(value))

    def boolean(self, key: str, default: bool) -> bool:
        value = self.raw(key, False)
        if value is None:
            return default
        if not isinstance(value, bool):
            self.fail(key, f"expected true or false, got {_type_name(value)}")
        return value

    def choice(self, key: str, options: tuple[str, ...], default: str | None = None) -> str:
        value = self.string(key, default)
        if value not in options:
            self.fail(key, f"unknown value {value!r} (expected one of: {', '.join(options)})")
        return value


def _only_for(r: _Reader, owners: dict[str, tuple[str, ...]], value: str, what: str) -> None:
    for key, owner in owners.items():
        if r.has(key) and value not in owner:
            r.fail(key, f"only allowed for {what} = {' or '.join(repr(o) for o in owner)}")


def _parse_motion(where: str, data, path: str, position) -> tuple[Motion, bool]:
    """The motion table, and whether it used a 3-D key (3-D points, ballistic)."""
    r = _Reader(where, data, path, _MOTION_KEYS)
    kind = r.choice("kind", MOTION_KINDS)
    _only_for(r, _KIND_ONLY, kind, "kind")
    start_time = r.number("start_time", 0.0, nonnegative=True, bound=MAX_TIME_LIMIT, unit="s")
    if kind == "ballistic":
        velocity = r.pair("velocity", lengths=(3,), bound=MAX_SPEED)
        gravity = r.number("gravity", GRAVITY, positive=True, bound=MAX_GRAVITY, unit="m/s^2")
        return Motion(kind, velocity=velocity, gravity=gravity, start_time=start_time), True
    if kind == "circle":
        speed = r.number("speed", nonzero=True, bound=MAX_SPEED, unit="m/s")
        center = r.pair("center")
        if math.hypot(position[0] - center[0], position[1] - center[1]) == 0.0:
            r.fail("center", "coincides with the obstacle's position: the circle has radius 0")
        return Motion(kind, speed, center=center, start_time=start_time), False
    speed = r.number("speed", positive=True, bound=MAX_SPEED, unit="m/s")
    points = r.pairs("points", lengths=(2, 3))
    if not points:
        r.fail("points", "must hold at least one point (a moving obstacle needs a path)")
    in_3d = any(len(p) == 3 for p in points)
    if all(tuple(p) == tuple(position[:len(p)]) for p in points):
        r.fail("points", "the path has zero length (every point equals the obstacle's position)")
    mode = r.choice("mode", MOTION_MODES, "once")
    return Motion(kind, speed, points=points, mode=mode, start_time=start_time), in_3d


def _parse_obstacle(where: str, data, index: int) -> tuple[Obstacle, bool]:
    """One obstacle, and whether it used a 3-D key (an altitude, a sphere, a box size with height)."""
    path = f"obstacles[{index}]"
    r = _Reader(where, data, path, _OBSTACLE_KEYS)
    name = r.string("name", f"obstacle-{index}")
    if not OBSTACLE_NAME_PATTERN.fullmatch(name):
        r.fail("name", f"{name!r} must match {OBSTACLE_NAME_PATTERN.pattern}")
    shape = r.choice("shape", SHAPES)
    _only_for(r, _SHAPE_ONLY, shape, "shape")
    position = r.pair("position", lengths=(2, 3))
    xy, z = position[:2], (position[2] if len(position) == 3 else None)
    in_3d = z is not None or shape == "sphere"
    radius, size, yaw = 0.0, (0.0, 0.0), 0.0
    if shape == "box":
        size = r.pair("size", positive=True, bound=MAX_ARENA_SIZE, lengths=(2, 3))
        yaw = math.radians(r.number("yaw", 0.0, bound=MAX_ANGLE, unit="deg"))
    else:
        radius = r.number("radius", positive=True, bound=MAX_ARENA_SIZE, unit="m")
    if shape == "sphere":
        height = 2.0 * radius
    elif len(size) == 3:
        if r.has("height"):
            r.fail("height", "given twice: the box's size already has a third entry, its height")
        if size[2] > MAX_HEIGHT:
            r.fail("size", f"height {size[2]:g} is beyond the limit of {MAX_HEIGHT:g} m")
        height, size, in_3d = size[2], size[:2], True
    else:
        height = r.number("height", DEFAULT_HEIGHT, positive=True, bound=MAX_HEIGHT, unit="m")
    motion = None
    if r.has("motion"):
        motion, moves_3d = _parse_motion(where, r.data["motion"], f"{path}.motion",
                                         (*xy, height / 2.0 if z is None else z))
        in_3d = in_3d or moves_3d
    return Obstacle(name, shape, xy, radius=radius, size=size, yaw=yaw, height=height, motion=motion, z=z), in_3d


def _inside(where: str, key: str, point, arena) -> None:
    x, y = point[:2]
    if not (0.0 <= x <= arena[0] and 0.0 <= y <= arena[1]):
        raise ScenarioError(where, key, f"({x:g}, {y:g}) is outside the arena "
                                        f"[0, {arena[0]:g}] x [0, {arena[1]:g}]")


def _check_point(where: str, key: str, point, arena, obstacles) -> None:
    """A 2-D start or goal: in the arena and outside every footprint at t = 0."""
    _inside(where, key, point, arena)
    x, y = point
    for i, o in enumerate(obstacles):
        if o.distance(np.asarray(point), 0.0) <= 0.0:
            raise ScenarioError(where, key, f"({x:g}, {y:g}) is inside obstacle {o.name!r} "
                                            f"(obstacles[{i}]) at t = 0")


TAKEOFF_STEP = 0.01   # m: the take-off column is checked at this spacing


def _check_point_3d(where: str, key: str, point, arena, obstacles, column: bool) -> None:
    """A 3-D start (`column`: the whole take-off column from the floor up to it) or goal: in the arena
    and outside every obstacle's volume at t = 0."""
    _inside(where, key, point, arena)
    x, y, z = point
    zs = np.linspace(0.0, z, int(math.ceil(z / TAKEOFF_STEP)) + 1) if column else np.array([z])
    pts = np.stack([np.full_like(zs, x), np.full_like(zs, y), zs], axis=-1)
    for i, o in enumerate(obstacles):
        inside = o.distance3(pts, 0.0) <= 0.0
        if inside.any():
            what = (f"its take-off column passes through obstacle {o.name!r} (obstacles[{i}]) at z = "
                    f"{zs[np.argmax(inside)]:.2f} m" if column else f"is inside obstacle {o.name!r} (obstacles[{i}])")
            raise ScenarioError(where, key, f"({x:g}, {y:g}, {z:g}) {what} at t = 0")


_FLOOR_TOLERANCE = 1e-9   # m: a body resting on the floor given by its centre (z = height / 2) is on it


def _check_volume(where: str, i: int, o: Obstacle, arena, top: float | None, ceiling: bool) -> None:
    """A 3-D world's obstacle: its body between the floor and a solid ceiling at every instant; a 3-D
    motion (points, ballistic) inside the arena."""
    field = f"obstacles[{i}]"

    def span(z: float, what: str) -> None:
        if z - o.half_height < -_FLOOR_TOLERANCE:
            raise ScenarioError(where, field, f"{what} reaches below the floor (its bottom at z = "
                                              f"{z - o.half_height:g} m)")
        if ceiling and z + o.half_height > top + _FLOOR_TOLERANCE:
            raise ScenarioError(where, field, f"{what} reaches through the ceiling (its top at z = "
                                              f"{z + o.half_height:g} m, the ceiling at {top:g} m)")

    span(o.center_z, "the body")
    m = o.motion
    if m is None or m.planar:
        return
    if m.kind == "ballistic":
        t_land = m.start_time + landing_time(m, o.origin, o.half_height)
        vz = m.velocity[2]
        apex = o.center_z + (vz * vz / (2.0 * m.gravity) if vz > 0 else 0.0)
        if top is not None and apex + o.half_height > top + _FLOOR_TOLERANCE:
            raise ScenarioError(where, f"{field}.motion.velocity", f"the throw rises to z = {apex + o.half_height:g} m,"
                                                                   f" above the arena's height of {top:g} m")
        _inside(where, f"{field}.position", o.position, arena)
        _inside(where, f"{field}.motion.velocity", o.position3_at(t_land)[:2], arena)
        return
    for k, p in enumerate(waypoint_path(m, o.origin)):
        _inside(where, f"{field}.motion.points", p, arena)
        span(p[2], f"at waypoint {k} the body")
        if top is not None and p[2] + o.half_height > top + _FLOOR_TOLERANCE:
            raise ScenarioError(where, f"{field}.motion.points", f"at waypoint {k} the body rises above the "
                                                                 f"arena's height of {top:g} m")


def parse_scenario(data: dict, where: str, source: str | None = None) -> Scenario:
    """Validate a parsed TOML document and build the Scenario; `where` names it in errors."""
    r = _Reader(where, data, "", _TOP_KEYS)
    name = r.string("name")
    if not NAME_PATTERN.fullmatch(name):
        r.fail("name", f"{name!r} must match {NAME_PATTERN.pattern} (lowercase letters, digits, '-')")
    description = r.string("description", "", max_length=MAX_DESCRIPTION_LENGTH)
    time_limit = r.number("time_limit", DEFAULT_TIME_LIMIT, positive=True, bound=MAX_TIME_LIMIT, unit="s")
    altitude = r.number("altitude", DEFAULT_ALTITUDE, positive=True, bound=MAX_ALTITUDE, unit="m")
    tables = {key: _Reader(where, r.raw(key, True), key, allowed) for key, allowed in _TABLE_KEYS.items()}
    arena = tables["arena"].pair("size", positive=True, bound=MAX_ARENA_SIZE, lengths=(2, 3))
    arena, top = arena[:2], (arena[2] if len(arena) == 3 else None)
    if top is not None and top > MAX_HEIGHT:
        tables["arena"].fail("size", f"height {top:g} is beyond the limit of {MAX_HEIGHT:g} m")
    ceiling = tables["arena"].boolean("ceiling", False)
    if ceiling and top is None:
        tables["arena"].fail("ceiling", "needs the arena's height: size = [x, y, z]")
    start = tables["start"].pair("position", lengths=(2, 3))
    heading = math.radians(tables["start"].number("heading", 0.0, bound=MAX_ANGLE, unit="deg"))
    goal = tables["goal"].pair("position", lengths=(2, 3))
    tolerance = tables["goal"].number("tolerance", DEFAULT_TOLERANCE, positive=True, bound=MAX_ARENA_SIZE,
                                      unit="m")
    start, start_z = start[:2], (start[2] if len(start) == 3 else None)
    goal, goal_z = goal[:2], (goal[2] if len(goal) == 3 else None)
    if start_z is not None and not r.has("altitude"):
        altitude = start_z            # the 2-D planners fly where the take-off ends
    for key, z in (("start.position", start_z), ("goal.position", goal_z), ("altitude", altitude)):
        if z is None:
            continue
        if not 0.0 < z <= MAX_ALTITUDE:
            raise ScenarioError(where, key, f"altitude {z:g} m must be > 0 and at most {MAX_ALTITUDE:g} m")
        if top is not None and z > top:
            raise ScenarioError(where, key, f"altitude {z:g} m is above the arena's height of {top:g} m")

    raw_obstacles = r.raw("obstacles", False)
    if raw_obstacles is None:
        raw_obstacles = []
    if not isinstance(raw_obstacles, list):
        r.fail("obstacles", f"expected an array of tables ([[obstacles]]), got {_type_name(raw_obstacles)}")
    if len(raw_obstacles) > MAX_OBSTACLES:
        r.fail("obstacles", f"too many obstacles: {len(raw_obstacles)} (at most {MAX_OBSTACLES})")
    parsed = [_parse_obstacle(where, o, i) for i, o in enumerate(raw_obstacles)]
    obstacles = tuple(o for o, _ in parsed)
    dims = 3 if (top is not None or ceiling or start_z is not None or goal_z is not None
                 or any(in_3d for _, in_3d in parsed)) else 2
    for i, o in enumerate(obstacles):
        if dims == 2 and not o.height > altitude:   # a 2-D world: every obstacle crosses the flight plane
            raise ScenarioError(where, f"obstacles[{i}].height",
                                f"must exceed the flight altitude ({altitude:g} m), got {o.height:g}")
        if dims == 3:
            _check_volume(where, i, o, arena, top, ceiling)
    moving = [i for i, o in enumerate(obstacles) if o.moving]
    if len(moving) > MAX_MOVING_OBSTACLES:
        raise ScenarioError(where, f"obstacles[{moving[MAX_MOVING_OBSTACLES]}].motion",
                            f"too many moving obstacles: {len(moving)} (at most {MAX_MOVING_OBSTACLES})")
    seen: dict[str, int] = {}
    for i, o in enumerate(obstacles):
        if o.name in seen:
            raise ScenarioError(where, f"obstacles[{i}].name",
                                f"duplicate name {o.name!r} (also obstacles[{seen[o.name]}])")
        seen[o.name] = i
    if dims == 2:
        _check_point(where, "start.position", start, arena, obstacles)
        _check_point(where, "goal.position", goal, arena, obstacles)
    else:
        _check_point_3d(where, "start.position", (*start, altitude if start_z is None else start_z), arena,
                        obstacles, column=True)
        _check_point_3d(where, "goal.position", (*goal, altitude if goal_z is None else goal_z), arena, obstacles,
                        column=False)
    return Scenario(name, description, time_limit, altitude, arena, start, heading, goal, tolerance,
                    obstacles, source=where if source is None else source, dims=dims, arena_height=top,
                    ceiling=ceiling, start_z=start_z, goal_z=goal_z)


def load_scenario_file(path: str | Path, source: str | None = None) -> Scenario:
    """Read and validate one .toml file; errors name the path as given."""
    where = str(path)
    try:  # a regular file of bounded size: a FIFO or a device in its place is refused, not read
        raw = safeio.read_bounded(path, MAX_FILE_BYTES, "scenario file")
    except safeio.UnsafeFile as e:
        raise ScenarioError(where, "file", str(e).removeprefix(f"{where}: ")) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError(where, "file", f"cannot read: not UTF-8 ({e.reason} at byte {e.start})") from None
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise ScenarioError(where, "syntax", "arrays or tables nested too deeply") from None
    except tomllib.TOMLDecodeError as e:
        # tomllib says "(at line L, column C)", or "(at end of document)": give that a line too.
        end = f"(at end of document, line {text.count(chr(10)) + 1})"
        raise ScenarioError(where, "syntax", str(e).replace("(at end of document)", end)) from None
    return parse_scenario(data, where, source)


# ------------------------------------------------------------------------------------------- built-ins

def _builtin_dir():
    return resources.files("quadplan.worlds") / "scenarios"


def builtin_names() -> list[str]:
    """Names of the scenarios shipped in quadplan/worlds/scenarios/."""
    return sorted(p.name[:-5] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def _load_builtin(name: str) -> Scenario:
    with resources.as_file(_builtin_dir() / f"{name}.toml") as path:
        return load_scenario_file(path, source=name)


_SENTENCE_END = re.compile(r"(?<!Fig)(?<!e\.g)(?<!i\.e)\.\s+(?=[A-Z])")


def _first_sentence(text: str) -> str:
    head = text.strip().split("\n", 1)[0]
    m = _SENTENCE_END.search(head)
    return head if m is None else head[:m.start() + 1]


def builtin_descriptions() -> dict[str, str]:
    """Built-in name -> the first sentence of its description."""
    return {name: _first_sentence(_load_builtin(name).description) for name in builtin_names()}


def family_descriptions() -> dict[str, str]:
    """Family -> one line with its difficulty parameters."""
    return {name: fam.describe() for name, fam in families.REGISTRY.items()}


# ------------------------------------------------------------------------------------------ references
#
# Every reference of SPEC §2 is resolved here: `quadplan.worlds.families` and `quadplan.worlds.model` know nothing
# of files, names or references, so the dependency runs one way (scenario -> families -> model -> motion).

_SEED = re.compile(r"^[0-9]+$")             # ASCII digits: \d would also take '١٢'
_SEED_RANGE = re.compile(r"^([0-9]+)-([0-9]+)$")
_MAX_SEED_DIGITS = len(str(MAX_SEED))


def is_path(ref: str) -> bool:
    """Whether a reference names a file: it ends in `.toml` or contains a path separator (`./name` for a
    file without either). Nothing else is looked up on disk, so a file in the working directory never
    stands in for a built-in or a family (`paper-static`, `crossing:3`)."""
    return ref.endswith(".toml") or "/" in ref or "\\" in ref


def _family(ref: str, family: str):
    if family not in families.REGISTRY:
        raise ScenarioError(ref, "family", f"unknown family {family!r} (known: {', '.join(families.REGISTRY)})")
    return family


def _split_ref(ref: str) -> tuple[str, str | None]:
    """`FAMILY[k=v,...]:SPEC` -> (`FAMILY[k=v,...]`, SPEC); SPEC is None without a ':' after the brackets."""
    colon = ref.find(":", ref.rfind("]") + 1)
    return (ref, None) if colon < 0 else (ref[:colon], ref[colon + 1:])


def family_spec(ref: str, head: str):
    """`FAMILY` or `FAMILY[key=value,...]` validated (the rules of planner specs): a
    `planners.params.PlannerSpec` whose `label` is the normalised head (keys sorted, defaults dropped)."""
    try:
        name, given = split_spec(head)
    except SpecError as e:
        raise ScenarioError(ref, "family", str(e)) from None
    _family(ref, name)
    try:
        return families.family_spec(name, given)
    except SpecError as e:
        raise ScenarioError(ref, "parameters", str(e)) from None


def _is_family(ref: str) -> bool:
    """A bare `FAMILY` or `FAMILY[...]` (it still needs seeds)."""
    return ref in families.REGISTRY or ("[" in ref and ref.partition("[")[0] in families.REGISTRY)


def _seed(ref: str, text: str) -> int:
    """A seed of FAMILY:SEED or FAMILY:A-B: digits, 0 <= seed < MAX_SEED."""
    digits = text.lstrip("0") or "0"
    if len(digits) > _MAX_SEED_DIGITS or int(digits) >= MAX_SEED:
        raise ScenarioError(ref, "seed", f"{text[:20]}{'...' if len(text) > 20 else ''} is out of range "
                                         f"(seeds are 0 <= seed < {MAX_SEED})")
    return int(text)


def check_seed(ref: str, seed) -> int:
    """An episode or family seed given as a number: an int with 0 <= seed < MAX_SEED, else ScenarioError."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < MAX_SEED:
        raise ScenarioError(ref, "seed", f"{seed!r} is not an integer with 0 <= seed < {MAX_SEED}")
    return int(seed)


def load_scenario(ref: str) -> Scenario:
    """A scenario from a reference (SPEC §2), resolved in one order: a path to a .toml file when the
    reference looks like one (`is_path`: it ends in `.toml` or contains a path separator), else
    `FAMILY:SEED`, else a built-in name."""
    if is_path(ref):
        return load_scenario_file(ref)
    head, seed = _split_ref(ref)
    if seed is not None:
        spec = family_spec(ref, head)
        if not _SEED.match(seed):
            raise ScenarioError(ref, "seed", f"{seed[:20]!r} is not a non-negative integer")
        return families.generate(spec.name, _seed(ref, seed), spec.kwargs)
    if _is_family(ref):
        family_spec(ref, ref)
        raise ScenarioError(ref, "seed", "a family needs a seed: FAMILY:SEED or FAMILY[key=value,...]:SEED")
    if ref in builtin_names():
        return _load_builtin(ref)
    raise ScenarioError(ref[:200], "scenario", f"unknown scenario: not a built-in ({', '.join(builtin_names())}), "
                                               "not FAMILY:SEED and not an existing .toml file")


def expand_scenario_refs(refs: list[str], seeds: list[int] | None) -> list[tuple[str, int | None]]:
    """Expand `bench`'s scenario list into single references, each with an optional episode seed.

    The rule (SPEC §2, §3):
    - `FAMILY:A-B` -> `FAMILY:A`, ..., `FAMILY:B` (inclusive, A <= B, at most MAX_SEED_RANGE seeds);
    - `FAMILY:S` -> itself;
    - a bare `FAMILY` -> one generated scenario per entry of `seeds` (`FAMILY:s`); without seeds it is
      an error;
    - a built-in name or a .toml path -> itself (a file is read and validated here, so a bad file fails
      before the sweep starts).
    Seeds are 0 <= seed < MAX_SEED. The second element is always None: the caller runs its `--seeds`
    as the episode seeds.
    Raises ScenarioError for an unknown name or family, a malformed or out-of-range seed or range, or a
    bad file.
    """
    out: list[tuple[str, int | None]] = []
    for ref in refs:
        if is_path(ref):
            load_scenario_file(ref)
            out.append((ref, None))
        elif _split_ref(ref)[1] is not None:
            head, spec = _split_ref(ref)
            family = family_spec(ref, head).label
            if _SEED.match(spec):
                out.append((f"{family}:{_seed(ref, spec)}", None))
                continue
            m = _SEED_RANGE.match(spec)
            if not m:
                raise ScenarioError(ref, "seed", f"{spec[:40]!r} is neither a seed N nor a range A-B")
            a, b = _seed(ref, m[1]), _seed(ref, m[2])
            if a > b:
                raise ScenarioError(ref, "seed", f"empty range {a}-{b} (need A <= B)")
            if b - a + 1 > MAX_SEED_RANGE:
                raise ScenarioError(ref, "seed", f"range {a}-{b} holds {b - a + 1} seeds "
                                                 f"(at most {MAX_SEED_RANGE})")
            out.extend((f"{family}:{s}", None) for s in range(a, b + 1))
        elif ref in builtin_names():
            out.append((ref, None))
        else:
            if not _is_family(ref):
                raise ScenarioError(ref[:200], "scenario", "unknown: not a built-in, a family or a .toml file")
            family = family_spec(ref, ref).label
            if not seeds:
                raise ScenarioError(ref, "seed", "a family needs seeds: FAMILY:SEED, FAMILY:A-B or --seeds")
            out.extend((f"{family}:{check_seed(ref, s)}", None) for s in seeds)
    return out


# ------------------------------------------------------------------------------------------ to TOML

def _toml_str(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_float(x: float) -> str:
    return repr(float(x))  # shortest text that reads back to the same double


def _toml_pair(p) -> str:
    return f"[{_toml_float(p[0])}, {_toml_float(p[1])}]"


def _degrees_exact(rad: float) -> float:
    """Degrees d with math.radians(d) == rad when such a double exists (near math.degrees(rad))."""
    d = math.degrees(rad)
    if math.radians(d) == rad:
        return d
    up = down = d
    for _ in range(64):
        up, down = math.nextafter(up, math.inf), math.nextafter(down, -math.inf)
        for c in (up, down):
            if math.radians(c) == rad:
                return c
    return d


def fingerprint(s: Scenario) -> str:
    """sha256 of the world's canonical TOML (`scenario_to_toml`): equal for equal worlds, whatever file
    or generator they came from, and different for any change that matters to an episode."""
    return hashlib.sha256(scenario_to_toml(s).encode()).hexdigest()


def scenario_to_toml(s: Scenario) -> str:
    """TOML text that `parse_scenario` reads back to an equal Scenario (for saving generated worlds).

    Every field is written explicitly; floats use their shortest round-trip text and angles are
    written as the degrees that convert back to the very same radians. A 2-D world is written with the
    keys of SPEC §1 only (its text, and so its fingerprint, as before); a 3-D world's boxes carry their
    height in `size`, which marks the file 3-D even without another key of SPEC §7."""
    def vec(*values) -> str:
        return "[" + ", ".join(_toml_float(v) for v in values) + "]"

    def point(p, z) -> str:
        return _toml_pair(p) if z is None else vec(*p, z)

    arena = _toml_pair(s.arena) if s.arena_height is None else vec(*s.arena, s.arena_height)
    lines = [f"name = {_toml_str(s.name)}", f"description = {_toml_str(s.description)}",
             f"time_limit = {_toml_float(s.time_limit)}", f"altitude = {_toml_float(s.altitude)}", "",
             "[arena]", f"size = {arena}"] + (["ceiling = true"] if s.ceiling else []) + ["",
             "[start]", f"position = {point(s.start, s.start_z)}",
             f"heading = {_toml_float(_degrees_exact(s.start_heading))}", "",
             "[goal]", f"position = {point(s.goal, s.goal_z)}", f"tolerance = {_toml_float(s.goal_tolerance)}"]
    for o in s.obstacles:
        lines += ["", "[[obstacles]]", f"name = {_toml_str(o.name)}", f"shape = {_toml_str(o.shape)}",
                  f"position = {point(o.position, o.z)}"]
        if o.shape != "box":
            lines.append(f"radius = {_toml_float(o.radius)}")
        elif s.dims == 3:
            lines += [f"size = {vec(*o.size, o.height)}", f"yaw = {_toml_float(_degrees_exact(o.yaw))}"]
        else:
            lines += [f"size = {_toml_pair(o.size)}", f"yaw = {_toml_float(_degrees_exact(o.yaw))}"]
        if o.shape == "cylinder" or (o.shape == "box" and s.dims == 2):
            lines.append(f"height = {_toml_float(o.height)}")
        m = o.motion
        if m is not None:
            lines += ["", "[obstacles.motion]", f"kind = {_toml_str(m.kind)}"]
            if m.kind == "ballistic":
                lines += [f"velocity = {vec(*m.velocity)}", f"gravity = {_toml_float(m.gravity)}"]
            else:
                lines.append(f"speed = {_toml_float(m.speed)}")
            if m.kind == "waypoints":
                lines += [f"points = [{', '.join(vec(*p) for p in m.points)}]", f"mode = {_toml_str(m.mode)}"]
            elif m.kind == "circle":
                lines.append(f"center = {_toml_pair(m.center)}")
            lines.append(f"start_time = {_toml_float(m.start_time)}")
    return "\n".join(lines) + "\n"
