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
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from quadplan.geometry import footprint_distance
from quadplan.motion import motion_position, motion_velocity

SHAPES = ("cylinder", "box")
MOTION_KINDS = ("waypoints", "circle")
MOTION_MODES = ("once", "loop", "pingpong")
NAME_PATTERN = re.compile(r"^[a-z0-9-]+$")
OBSTACLE_NAME_PATTERN = re.compile(r"^[A-Za-z0-9_-]+$")

DEFAULT_TIME_LIMIT = 60.0
DEFAULT_ALTITUDE = 1.0
DEFAULT_TOLERANCE = 0.3
DEFAULT_HEIGHT = 3.0


class ScenarioError(ValueError):
    """A scenario that cannot be used; `str(e)` is `"<where>: <field>: <problem>"`."""

    def __init__(self, where: str, field: str, problem: str):
        self.where, self.field, self.problem = str(where), field, problem
        super().__init__(f"{self.where}: {field}: {problem}")


@dataclass(frozen=True)
class Motion:
    """How a moving obstacle's centre moves; see quadplan.motion for the exact rules."""

    kind: str                                   # "waypoints" | "circle"
    speed: float                                # m/s; circle: signed, + = counter-clockwise
    points: tuple[tuple[float, float], ...] = ()  # waypoints, visited in order from the obstacle's position
    mode: str = "once"                          # "once" | "loop" | "pingpong" (waypoints)
    center: tuple[float, float] | None = None   # circle
    start_time: float = 0.0                     # s: rests at its position until then


@dataclass(frozen=True)
class Obstacle:
    """A cylinder or box standing on the floor; in the flight plane, its footprint."""

    name: str
    shape: str                                  # "cylinder" | "box"
    position: tuple[float, float]               # footprint centre at t = 0, m
    radius: float = 0.0                         # cylinder, m
    size: tuple[float, float] = (0.0, 0.0)      # box: full side lengths along its own x and y, m
    yaw: float = 0.0                            # box, rad
    height: float = DEFAULT_HEIGHT              # m
    motion: Motion | None = None

    @property
    def moving(self) -> bool:
        return self.motion is not None

    @property
    def half_size(self) -> tuple[float, float]:
        return (self.size[0] / 2.0, self.size[1] / 2.0)

    def position_at(self, t) -> np.ndarray:
        """Footprint centre at time(s) t: shape (2,) for a float, t.shape + (2,) for an array."""
        if self.motion is None:
            return np.broadcast_to(np.asarray(self.position, dtype=float), np.shape(t) + (2,)).copy()
        return motion_position(self.motion, self.position, t)

    def velocity_at(self, t) -> np.ndarray:
        """Velocity of the footprint centre (m/s), same shapes as `position_at`."""
        if self.motion is None:
            return np.zeros(np.shape(t) + (2,))
        return motion_velocity(self.motion, self.position, t)

    def distance(self, points, t: float = 0.0) -> np.ndarray:
        """Signed distance from points (..., 2) to the footprint at time t (negative inside)."""
        return footprint_distance(points, self.shape, self.position_at(t), self.radius, self.half_size,
                                  self.yaw)


@dataclass(frozen=True)
class Scenario:
    """One world: arena, start, goal and obstacles. Equality ignores `source` (where it came from)."""

    name: str
    description: str
    time_limit: float                           # s of sim time
    altitude: float                             # m
    arena: tuple[float, float]                  # (size_x, size_y), m
    start: tuple[float, float]
    start_heading: float                        # rad
    goal: tuple[float, float]
    goal_tolerance: float                       # m
    obstacles: tuple[Obstacle, ...]
    source: str = field(default="", compare=False)  # "paper-static", "crossing:17" or a path

    @property
    def static_obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(o for o in self.obstacles if not o.moving)

    @property
    def moving_obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(o for o in self.obstacles if o.moving)


# --------------------------------------------------------------------------------------------- parsing

_TOP_KEYS = {"name", "description", "time_limit", "altitude", "arena", "start", "goal", "obstacles"}
_TABLE_KEYS = {"arena": {"size"}, "start": {"position", "heading"}, "goal": {"position", "tolerance"}}
_OBSTACLE_KEYS = {"name", "shape", "position", "radius", "size", "yaw", "height", "motion"}
_SHAPE_ONLY = {"radius": "cylinder", "size": "box", "yaw": "box"}
_MOTION_KEYS = {"kind", "speed", "points", "mode", "center", "start_time"}
_KIND_ONLY = {"points": "waypoints", "mode": "waypoints", "center": "circle"}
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

    def string(self, key: str, default: str | None = None) -> str:
        value = self.raw(key, default is None)
        if value is None:
            return default
        if not isinstance(value, str):
            self.fail(key, f"expected a string, got {_type_name(value)}")
        return value

    def _to_float(self, value, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, f"expected a number, got {_type_name(value)}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(key, f"must be finite, got {value}")
        return value

    def number(self, key: str, default: float | None = None, positive: bool = False,
               nonnegative: bool = False, nonzero: bool = False) -> float:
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
        return value

    def _pair(self, value, key: str, positive: bool = False) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            got = f"{len(value)} items" if isinstance(value, list) else _type_name(value)
            self.fail(key, f"expected an array of 2 numbers, got {got}")
        pair = tuple(self._to_float(v, key) for v in value)
        if positive and not min(pair) > 0:
            self.fail(key, f"both values must be > 0, got [{pair[0]:g}, {pair[1]:g}]")
        return pair

    def pair(self, key: str, default=None, positive: bool = False) -> tuple[float, float] | None:
        value = self.raw(key, default is None)
        return default if value is None else self._pair(value, key, positive)

    def pairs(self, key: str) -> tuple[tuple[float, float], ...]:
        value = self.raw(key, True)
        if not isinstance(value, list):
            self.fail(key, f"expected an array of [x, y] points, got {_type_name(value)}")
        return tuple(self._pair(v, f"{key}[{i}]") for i, v in enumerate(value))

    def choice(self, key: str, options: tuple[str, ...], default: str | None = None) -> str:
        value = self.string(key, default)
        if value not in options:
            self.fail(key, f"unknown value {value!r} (expected one of: {', '.join(options)})")
        return value


def _parse_motion(where: str, data, path: str, position) -> Motion:
    r = _Reader(where, data, path, _MOTION_KEYS)
    kind = r.choice("kind", MOTION_KINDS)
    for key, owner in _KIND_ONLY.items():
        if r.has(key) and owner != kind:
            r.fail(key, f"only allowed for kind = {owner!r}")
    start_time = r.number("start_time", 0.0, nonnegative=True)
    if kind == "circle":
        speed = r.number("speed", nonzero=True)
        center = r.pair("center")
        if math.hypot(position[0] - center[0], position[1] - center[1]) == 0.0:
            r.fail("center", "coincides with the obstacle's position: the circle has radius 0")
        return Motion(kind, speed, center=center, start_time=start_time)
    speed = r.number("speed", positive=True)
    points = r.pairs("points")
    if not points:
        r.fail("points", "must hold at least one point (a moving obstacle needs a path)")
    if all(p == tuple(position) for p in points):
        r.fail("points", "the path has zero length (every point equals the obstacle's position)")
    mode = r.choice("mode", MOTION_MODES, "once")
    return Motion(kind, speed, points=points, mode=mode, start_time=start_time)


def _parse_obstacle(where: str, data, index: int, altitude: float) -> Obstacle:
    path = f"obstacles[{index}]"
    r = _Reader(where, data, path, _OBSTACLE_KEYS)
    name = r.string("name", f"obstacle-{index}")
    if not OBSTACLE_NAME_PATTERN.fullmatch(name):
        r.fail("name", f"{name!r} must match {OBSTACLE_NAME_PATTERN.pattern}")
    shape = r.choice("shape", SHAPES)
    for key, owner in _SHAPE_ONLY.items():
        if r.has(key) and owner != shape:
            r.fail(key, f"only allowed for shape = {owner!r}")
    position = r.pair("position")
    height = r.number("height", DEFAULT_HEIGHT, positive=True)
    if not height > altitude:
        r.fail("height", f"must exceed the flight altitude ({altitude:g} m), got {height:g}")
    motion = None
    if r.has("motion"):
        motion = _parse_motion(where, r.data["motion"], f"{path}.motion", position)
    if shape == "cylinder":
        return Obstacle(name, shape, position, radius=r.number("radius", positive=True), height=height,
                        motion=motion)
    return Obstacle(name, shape, position, size=r.pair("size", positive=True),
                    yaw=math.radians(r.number("yaw", 0.0)), height=height, motion=motion)


def _check_point(where: str, key: str, point, arena, obstacles) -> None:
    x, y = point
    if not (0.0 <= x <= arena[0] and 0.0 <= y <= arena[1]):
        raise ScenarioError(where, key, f"({x:g}, {y:g}) is outside the arena "
                                        f"[0, {arena[0]:g}] x [0, {arena[1]:g}]")
    for i, o in enumerate(obstacles):
        if o.distance(np.asarray(point), 0.0) <= 0.0:
            raise ScenarioError(where, key, f"({x:g}, {y:g}) is inside obstacle {o.name!r} "
                                            f"(obstacles[{i}]) at t = 0")


def parse_scenario(data: dict, where: str, source: str | None = None) -> Scenario:
    """Validate a parsed TOML document and build the Scenario; `where` names it in errors."""
    r = _Reader(where, data, "", _TOP_KEYS)
    name = r.string("name")
    if not NAME_PATTERN.fullmatch(name):
        r.fail("name", f"{name!r} must match {NAME_PATTERN.pattern} (lowercase letters, digits, '-')")
    description = r.string("description", "")
    time_limit = r.number("time_limit", DEFAULT_TIME_LIMIT, positive=True)
    altitude = r.number("altitude", DEFAULT_ALTITUDE, positive=True)
    tables = {key: _Reader(where, r.raw(key, True), key, allowed) for key, allowed in _TABLE_KEYS.items()}
    arena = tables["arena"].pair("size", positive=True)
    start = tables["start"].pair("position")
    heading = math.radians(tables["start"].number("heading", 0.0))
    goal = tables["goal"].pair("position")
    tolerance = tables["goal"].number("tolerance", DEFAULT_TOLERANCE, positive=True)

    raw_obstacles = r.raw("obstacles", False)
    if raw_obstacles is None:
        raw_obstacles = []
    if not isinstance(raw_obstacles, list):
        r.fail("obstacles", f"expected an array of tables ([[obstacles]]), got {_type_name(raw_obstacles)}")
    obstacles = tuple(_parse_obstacle(where, o, i, altitude) for i, o in enumerate(raw_obstacles))
    seen: dict[str, int] = {}
    for i, o in enumerate(obstacles):
        if o.name in seen:
            raise ScenarioError(where, f"obstacles[{i}].name",
                                f"duplicate name {o.name!r} (also obstacles[{seen[o.name]}])")
        seen[o.name] = i
    _check_point(where, "start.position", start, arena, obstacles)
    _check_point(where, "goal.position", goal, arena, obstacles)
    return Scenario(name, description, time_limit, altitude, arena, start, heading, goal, tolerance,
                    obstacles, source=where if source is None else source)


def load_scenario_file(path: str | Path, source: str | None = None) -> Scenario:
    """Read and validate one .toml file; errors name the path as given."""
    where = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(where, "file", f"cannot read: {getattr(e, 'strerror', None) or e}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        # tomllib says "(at line L, column C)", or "(at end of document)": give that a line too.
        end = f"(at end of document, line {text.count(chr(10)) + 1})"
        raise ScenarioError(where, "syntax", str(e).replace("(at end of document)", end)) from None
    return parse_scenario(data, where, source)


# ------------------------------------------------------------------------------------------- built-ins

def _builtin_dir():
    return resources.files("quadplan") / "scenarios"


def builtin_names() -> list[str]:
    """Names of the scenarios shipped in quadplan/scenarios/."""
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
    from quadplan.families import FAMILIES  # imported here: families builds on this module

    return {name: fam.describe() for name, fam in FAMILIES.items()}


# ------------------------------------------------------------------------------------------ references

_SEED = re.compile(r"^\d+$")
_SEED_RANGE = re.compile(r"^(\d+)-(\d+)$")


def _is_path(ref: str) -> bool:
    return ref.endswith(".toml") or "/" in ref or "\\" in ref or Path(ref).is_file()


def _family(ref: str, family: str):
    from quadplan.families import FAMILIES

    if family not in FAMILIES:
        raise ScenarioError(ref, "family", f"unknown family {family!r} (known: {', '.join(FAMILIES)})")
    return family


def load_scenario(ref: str) -> Scenario:
    """A scenario from a reference (SPEC §2): a path to a .toml file (anything ending in `.toml`,
    containing a path separator, or naming an existing file), `FAMILY:SEED`, or a built-in name."""
    if _is_path(ref):
        return load_scenario_file(ref)
    if ":" in ref:
        family, _, seed = ref.partition(":")
        _family(ref, family)
        if not _SEED.match(seed):
            raise ScenarioError(ref, "seed", f"{seed!r} is not a non-negative integer")
        from quadplan.families import generate

        return generate(family, int(seed))
    if ref in builtin_names():
        return _load_builtin(ref)
    raise ScenarioError(ref, "scenario", f"unknown scenario: not a built-in ({', '.join(builtin_names())}), "
                                         "not FAMILY:SEED and not an existing .toml file")


def expand_scenario_refs(refs: list[str], seeds: list[int] | None) -> list[tuple[str, int | None]]:
    """Expand `bench`'s scenario list into single references, each with an optional episode seed.

    The rule (SPEC §2, §3):
    - `FAMILY:A-B` -> `FAMILY:A`, ..., `FAMILY:B` (inclusive, A <= B);
    - `FAMILY:S` -> itself;
    - a bare `FAMILY` -> one generated scenario per entry of `seeds` (`FAMILY:s`); without seeds it is
      an error;
    - a built-in name or a .toml path -> itself (a file is read and validated here, so a bad file fails
      before the sweep starts).
    The second element is always None: the caller runs its `--seeds` as the episode seeds.
    Raises ScenarioError for an unknown name or family, a malformed seed or range, or a bad file.
    """
    out: list[tuple[str, int | None]] = []
    for ref in refs:
        if _is_path(ref):
            load_scenario_file(ref)
            out.append((ref, None))
        elif ":" in ref:
            family, _, spec = ref.partition(":")
            _family(ref, family)
            if _SEED.match(spec):
                out.append((f"{family}:{int(spec)}", None))
                continue
            m = _SEED_RANGE.match(spec)
            if not m:
                raise ScenarioError(ref, "seed", f"{spec!r} is neither a seed N nor a range A-B")
            a, b = int(m[1]), int(m[2])
            if a > b:
                raise ScenarioError(ref, "seed", f"empty range {a}-{b} (need A <= B)")
            out.extend((f"{family}:{s}", None) for s in range(a, b + 1))
        elif ref in builtin_names():
            out.append((ref, None))
        else:
            from quadplan.families import FAMILIES

            if ref not in FAMILIES:
                raise ScenarioError(ref, "scenario", "unknown: not a built-in, a family or a .toml file")
            if not seeds:
                raise ScenarioError(ref, "seed", "a family needs seeds: FAMILY:SEED, FAMILY:A-B or --seeds")
            for s in seeds:
                if isinstance(s, bool) or not isinstance(s, int) or s < 0:
                    raise ScenarioError(ref, "seed", f"{s!r} is not a non-negative integer")
                out.append((f"{ref}:{s}", None))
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


def scenario_to_toml(s: Scenario) -> str:
    """TOML text that `parse_scenario` reads back to an equal Scenario (for saving generated worlds).

    Every field is written explicitly; floats use their shortest round-trip text and angles are
    written as the degrees that convert back to the very same radians."""
    lines = [f"name = {_toml_str(s.name)}", f"description = {_toml_str(s.description)}",
             f"time_limit = {_toml_float(s.time_limit)}", f"altitude = {_toml_float(s.altitude)}", "",
             "[arena]", f"size = {_toml_pair(s.arena)}", "",
             "[start]", f"position = {_toml_pair(s.start)}",
             f"heading = {_toml_float(_degrees_exact(s.start_heading))}", "",
             "[goal]", f"position = {_toml_pair(s.goal)}", f"tolerance = {_toml_float(s.goal_tolerance)}"]
    for o in s.obstacles:
        lines += ["", "[[obstacles]]", f"name = {_toml_str(o.name)}", f"shape = {_toml_str(o.shape)}",
                  f"position = {_toml_pair(o.position)}"]
        if o.shape == "cylinder":
            lines.append(f"radius = {_toml_float(o.radius)}")
        else:
            lines += [f"size = {_toml_pair(o.size)}", f"yaw = {_toml_float(_degrees_exact(o.yaw))}"]
        lines.append(f"height = {_toml_float(o.height)}")
        m = o.motion
        if m is not None:
            lines += ["", "[obstacles.motion]", f"kind = {_toml_str(m.kind)}",
                      f"speed = {_toml_float(m.speed)}"]
            if m.kind == "waypoints":
                lines += [f"points = [{', '.join(_toml_pair(p) for p in m.points)}]",
                          f"mode = {_toml_str(m.mode)}"]
            else:
                lines.append(f"center = {_toml_pair(m.center)}")
            lines.append(f"start_time = {_toml_float(m.start_time)}")
    return "\n".join(lines) + "\n"
