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
time (the per-step mover track of the episode loop is 16 bytes x movers x steps: at 600 s and 500 Hz
with 20 movers, 96 MB, filled in about 7 s; the `optimal_length` graph at 200 obstacles takes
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
from quadplan.worlds import families
from quadplan.worlds.model import DEFAULT_HEIGHT, Motion, Obstacle, Scenario

__all__ = ["DEFAULT_HEIGHT", "LIMITS", "MAX_SEED", "Motion", "Obstacle", "Scenario", "ScenarioError",
           "builtin_descriptions", "builtin_names", "expand_scenario_refs", "family_descriptions",
           "load_scenario", "load_scenario_file", "parse_scenario", "scenario_to_toml"]

SHAPES = ("cylinder", "box")
MOTION_KINDS = ("waypoints", "circle")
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
MAX_FILE_BYTES = 4 * 2**20      # bytes of a scenario file
MAX_SEED = 2**31                # seeds are 0 <= seed < MAX_SEED (fits a C int and numpy's int32)
MAX_SEED_RANGE = 100_000        # seeds in one FAMILY:A-B
LIMITS = {"arena.size": MAX_ARENA_SIZE, "time_limit": MAX_TIME_LIMIT, "obstacles": MAX_OBSTACLES,
          "moving obstacles": MAX_MOVING_OBSTACLES, "motion.points": MAX_WAYPOINTS,
          "name": MAX_NAME_LENGTH, "description": MAX_DESCRIPTION_LENGTH, "coordinate": MAX_COORDINATE,
          "altitude": MAX_ALTITUDE, "height": MAX_HEIGHT, "angle": MAX_ANGLE, "speed": MAX_SPEED,
          "file bytes": MAX_FILE_BYTES, "seed": MAX_SEED, "seed range": MAX_SEED_RANGE}


class ScenarioError(ValueError):
    """A scenario that cannot be used; `str(e)` is `"<where>: <field>: <problem>"` (a `where` longer
    than 240 characters is shown shortened in the middle, so the line stays one readable line)."""

    def __init__(self, where: str, field: str, problem: str):
        self.where, self.field, self.problem = str(where), field, problem
        shown = self.where if len(self.where) <= 240 else f"{self.where[:160]}...{self.where[-60:]}"
        super().__init__(f"{shown}: {field}: {problem}")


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
              unit: str = "m") -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            got = f"{len(value)} items" if isinstance(value, list) else _type_name(value)
            self.fail(key, f"expected an array of 2 numbers, got {got}")
        pair = tuple(self._to_float(v, key) for v in value)
        if positive and not min(pair) > 0:
            self.fail(key, f"both values must be > 0, got [{pair[0]:g}, {pair[1]:g}]")
        if max(abs(pair[0]), abs(pair[1])) > bound:
            self.fail(key, f"[{pair[0]:g}, {pair[1]:g}] is beyond the limit of {bound:g} {unit}"
                           + ("" if positive else " from the origin"))
        return pair

    def pair(self, key: str, default=None, positive: bool = False,
             bound: float = MAX_COORDINATE) -> tuple[float, float] | None:
        value = self.raw(key, default is None)
        return default if value is None else self._pair(value, key, positive, bound)

    def pairs(self, key: str, max_count: int = MAX_WAYPOINTS) -> tuple[tuple[float, float], ...]:
        value = self.raw(key, True)
        if not isinstance(value, list):
            self.fail(key, f"expected an array of [x, y] points, got {_type_name(value)}")
        if len(value) > max_count:
            self.fail(key, f"too many points: {len(value)} (at most {max_count})")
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
    start_time = r.number("start_time", 0.0, nonnegative=True, bound=MAX_TIME_LIMIT, unit="s")
    if kind == "circle":
        speed = r.number("speed", nonzero=True, bound=MAX_SPEED, unit="m/s")
        center = r.pair("center")
        if math.hypot(position[0] - center[0], position[1] - center[1]) == 0.0:
            r.fail("center", "coincides with the obstacle's position: the circle has radius 0")
        return Motion(kind, speed, center=center, start_time=start_time)
    speed = r.number("speed", positive=True, bound=MAX_SPEED, unit="m/s")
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
    height = r.number("height", DEFAULT_HEIGHT, positive=True, bound=MAX_HEIGHT, unit="m")
    if not height > altitude:
        r.fail("height", f"must exceed the flight altitude ({altitude:g} m), got {height:g}")
    motion = None
    if r.has("motion"):
        motion = _parse_motion(where, r.data["motion"], f"{path}.motion", position)
    if shape == "cylinder":
        return Obstacle(name, shape, position, radius=r.number("radius", positive=True, bound=MAX_ARENA_SIZE,
                                                               unit="m"), height=height, motion=motion)
    return Obstacle(name, shape, position, size=r.pair("size", positive=True, bound=MAX_ARENA_SIZE),
                    yaw=math.radians(r.number("yaw", 0.0, bound=MAX_ANGLE, unit="deg")), height=height,
                    motion=motion)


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
    description = r.string("description", "", max_length=MAX_DESCRIPTION_LENGTH)
    time_limit = r.number("time_limit", DEFAULT_TIME_LIMIT, positive=True, bound=MAX_TIME_LIMIT, unit="s")
    altitude = r.number("altitude", DEFAULT_ALTITUDE, positive=True, bound=MAX_ALTITUDE, unit="m")
    tables = {key: _Reader(where, r.raw(key, True), key, allowed) for key, allowed in _TABLE_KEYS.items()}
    arena = tables["arena"].pair("size", positive=True, bound=MAX_ARENA_SIZE)
    start = tables["start"].pair("position")
    heading = math.radians(tables["start"].number("heading", 0.0, bound=MAX_ANGLE, unit="deg"))
    goal = tables["goal"].pair("position")
    tolerance = tables["goal"].number("tolerance", DEFAULT_TOLERANCE, positive=True, bound=MAX_ARENA_SIZE,
                                      unit="m")

    raw_obstacles = r.raw("obstacles", False)
    if raw_obstacles is None:
        raw_obstacles = []
    if not isinstance(raw_obstacles, list):
        r.fail("obstacles", f"expected an array of tables ([[obstacles]]), got {_type_name(raw_obstacles)}")
    if len(raw_obstacles) > MAX_OBSTACLES:
        r.fail("obstacles", f"too many obstacles: {len(raw_obstacles)} (at most {MAX_OBSTACLES})")
    obstacles = tuple(_parse_obstacle(where, o, i, altitude) for i, o in enumerate(raw_obstacles))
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
    _check_point(where, "start.position", start, arena, obstacles)
    _check_point(where, "goal.position", goal, arena, obstacles)
    return Scenario(name, description, time_limit, altitude, arena, start, heading, goal, tolerance,
                    obstacles, source=where if source is None else source)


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
    return {name: fam.describe() for name, fam in families.FAMILIES.items()}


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
    if family not in families.FAMILIES:
        raise ScenarioError(ref, "family", f"unknown family {family!r} (known: {', '.join(families.FAMILIES)})")
    return family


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
    if ":" in ref:
        family, _, seed = ref.partition(":")
        _family(ref, family)
        if not _SEED.match(seed):
            raise ScenarioError(ref, "seed", f"{seed[:20]!r} is not a non-negative integer")
        return families.generate(family, _seed(ref, seed))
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
        elif ":" in ref:
            family, _, spec = ref.partition(":")
            _family(ref, family)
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
            if ref not in families.FAMILIES:
                raise ScenarioError(ref[:200], "scenario", "unknown: not a built-in, a family or a .toml file")
            if not seeds:
                raise ScenarioError(ref, "seed", "a family needs seeds: FAMILY:SEED, FAMILY:A-B or --seeds")
            out.extend((f"{ref}:{check_seed(ref, s)}", None) for s in seeds)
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
