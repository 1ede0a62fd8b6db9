"""Episode conditions: what the planner senses and what the air and the rotors do (SPEC §6).

A condition is a preset name (`oracle`, the default: every obstacle exact, everywhere, every tick, and
today's gusts) or `key=value,...` overrides, optionally after a preset (`noisy,noise.dropout=0.2`).
Its label is the spec normalised: a preset's name when the resolved keys are exactly a preset's, else
the keys that differ from `oracle`, sorted (`noise.position=0.05,sensing.range=3`). The label is part
of an episode's identity (scenario, planner, seed, condition) and of the record (`condition`, with the
resolved keys in `conditions`).

`sensing.source` (SPEC §8) picks where the obstacles come from: `oracle` (the simulation's object list,
which the other `sensing.*` keys and noise.position/velocity/dropout degrade) or `depth` / `lidar`
(perception, quadplan.perception: the sensor's `depth.*` or `lidar.*` keys and `map.resolution`). A key
that would do nothing under the chosen source is refused (a LiDAR key under `depth`, `sensing.range`
under perception); the ego noise, latency, wind and rotor keys apply under every source.

What each key does is the episode's business (`quadplan.flight.sensing` for the observation, the world and
the episode loop for wind and rotors); this module only declares, validates and names.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from quadplan.perception.occupancy import DEFAULT_RESOLUTION
from quadplan.perception.rays import DEPTH, LIDAR
from quadplan.planners.params import Param, SpecError, format_value, split_list

SOURCES = ("oracle", "depth", "lidar")
KEYS: tuple[Param, ...] = (
    Param("sensing.range", float, math.inf, "m: obstacles whose surface is farther from the quad's centre are "
          "not observed (a 2-D world: the footprint's surface; 3-D: the solid's)", 0.0, math.inf,
          exclusive_minimum=True),
    Param("sensing.occlusion", bool, False, "true: obstacles no ray from the quad reaches (MuJoCo ray queries; "
          "in 3-D aimed at the obstacle's own height) are not observed"),
    Param("sensing.fov", float, 360.0, "deg: field of view centred on the direction of flight", 0.0, 360.0,
          exclusive_minimum=True),
    Param("sensing.vfov", float, 180.0, "deg: vertical field of view about the horizontal plane through the "
          "quad's centre: an obstacle is observed when some point of it has an elevation, seen from there, within "
          "+-vfov/2 (180: no limit)", 0.0, 180.0, exclusive_minimum=True),
    Param("sensing.source", str, "oracle", "what the planner's obstacles come from: the simulation's object list "
          "(oracle, degraded by the keys above and noise.*) or perception from the quad's own depth camera or LiDAR "
          "(quadplan.perception: a voxel map's boxes and tracked movers)", choices=SOURCES),
    Param("depth.width", int, DEPTH["width"], "depth camera: pixels across", 1, 640),
    Param("depth.height", int, DEPTH["height"], "depth camera: pixels down", 1, 480),
    Param("depth.hfov", float, DEPTH["hfov"], "deg: depth camera horizontal field of view", 0.0, 179.0,
          exclusive_minimum=True),
    Param("depth.vfov", float, DEPTH["vfov"], "deg: depth camera vertical field of view", 0.0, 179.0,
          exclusive_minimum=True),
    Param("depth.pitch", float, DEPTH["pitch"], "deg: depth camera pitched down from the body's x axis "
          "(negative: up)", -90.0, 90.0),
    Param("depth.range", float, DEPTH["range"], "m: depth camera's range (no return beyond)", 0.0, 100.0,
          exclusive_minimum=True),
    Param("depth.rate", float, DEPTH["rate"], "Hz: depth frames per second (scanned at planner ticks: at most "
          "one a tick)", 0.0, 1000.0, exclusive_minimum=True),
    Param("depth.noise", float, DEPTH["noise"], "depth range noise: std per metre of range", 0.0, 1.0),
    Param("depth.dropout", float, DEPTH["dropout"], "probability per pixel per frame of no return", 0.0, 0.99),
    Param("lidar.channels", int, LIDAR["channels"], "LiDAR: rings in elevation", 1, 128),
    Param("lidar.vfov", float, LIDAR["vfov"], "deg: LiDAR's vertical field of view (rings over +-vfov/2)", 0.0,
          179.0, exclusive_minimum=True),
    Param("lidar.azimuth_samples", int, LIDAR["azimuth_samples"], "LiDAR: rays per ring over 360 deg", 1, 4096),
    Param("lidar.range", float, LIDAR["range"], "m: LiDAR's range", 0.0, 200.0, exclusive_minimum=True),
    Param("lidar.rate", float, LIDAR["rate"], "Hz: LiDAR sweeps per second (at planner ticks: at most one a tick)",
          0.0, 1000.0, exclusive_minimum=True),
    Param("lidar.noise", float, LIDAR["noise"], "LiDAR range noise: std per metre of range", 0.0, 1.0),
    Param("lidar.dropout", float, LIDAR["dropout"], "probability per ray per sweep of no return", 0.0, 0.99),
    Param("map.resolution", float, DEFAULT_RESOLUTION, "m: the perception map's voxel edge", 0.02, 1.0),
    Param("noise.position", float, 0.0, "m: std of the observed obstacle positions (x, y; and z in a 3-D world)",
          0.0, 5.0),
    Param("noise.velocity", float, 0.0, "m/s: std of the observed obstacle velocities (and vz in a 3-D world)",
          0.0, 10.0),
    Param("noise.ego_position", float, 0.0, "m: std of the position the planner sees of itself", 0.0, 5.0),
    Param("noise.ego_velocity", float, 0.0, "m/s: std of the velocity the planner sees of itself", 0.0, 10.0),
    Param("noise.dropout", float, 0.0, "probability per obstacle per tick of not being observed", 0.0, 0.99),
    Param("noise.latency", float, 0.0, "s: the planner sees the world as it was this long ago", 0.0, 2.0),
    Param("wind.velocity", tuple, (0.0, 0.0), "[x, y] m/s: steady wind through MuJoCo's fluid model"),
    Param("wind.gust", float, 0.05, "N: stationary std of the gust force per horizontal axis "
          "(Ornstein-Uhlenbeck, 1 s correlation time)", 0.0, 5.0),
    Param("rotor.index", int, 1, "rotor 1-4 that weakens", 1, 4),
    Param("rotor.factor", float, 1.0, "fraction of its thrust the weak rotor delivers", 0.0, 1.0),
    Param("rotor.time", float, 0.0, "s of sim time from which the rotor is weak", 0.0, 600.0),
)
_BY_NAME = {p.name: p for p in KEYS}
DEFAULTS = {p.name: p.default for p in KEYS}
MAX_WIND = 15.0  # m/s per axis

PRESETS: dict[str, dict] = {
    "oracle": {},
    "range-2": {"sensing.range": 2.0},
    "range-3": {"sensing.range": 3.0},
    "range-5": {"sensing.range": 5.0},
    "occluded": {"sensing.occlusion": True},
    "fov-120": {"sensing.fov": 120.0},
    "noisy": {"noise.position": 0.05, "noise.velocity": 0.1, "noise.ego_position": 0.02,
              "noise.ego_velocity": 0.05, "noise.dropout": 0.05},
    "laggy": {"noise.latency": 0.2},
    "windy": {"wind.velocity": (3.0, 0.0), "wind.gust": 0.15},
    "weak-rotor": {"rotor.index": 1, "rotor.factor": 0.7, "rotor.time": 5.0},
    "depth": {"sensing.source": "depth"},
    "lidar-16": {"sensing.source": "lidar"},
}
PRESET_HELP = {
    "oracle": "every obstacle exact, everywhere, every tick; gusts of 0.05 N (the default)",
    "range-2": "obstacles seen within 2 m of their surface",
    "range-3": "obstacles seen within 3 m of their surface",
    "range-5": "obstacles seen within 5 m of their surface",
    "occluded": "obstacles seen only along an open line of sight",
    "fov-120": "a 120 deg field of view around the direction of flight",
    "noisy": "noisy obstacle and ego estimates, 5 % dropout",
    "laggy": "observations 0.2 s old",
    "windy": "3 m/s wind from the west and 0.15 N gusts",
    "weak-rotor": "rotor 1 at 70 % of its thrust from t = 5 s, the controller not told",
    "depth": "perception from a 64 x 48 depth camera at 20 Hz: a voxel map and tracked movers",
    "lidar-16": "perception from a 16-channel LiDAR at 10 Hz: a voxel map and tracked movers",
}
OBJECT_LIST_KEYS = ("sensing.range", "sensing.occlusion", "sensing.fov", "sensing.vfov", "noise.position",
                    "noise.velocity", "noise.dropout")
"""The keys that degrade the simulation's object list: perception has no object list to degrade."""


@dataclass(frozen=True)
class Condition:
    """A resolved, validated condition."""

    label: str
    values: tuple[tuple[str, object], ...]     # every key, sorted

    def __getitem__(self, key: str):
        return dict(self.values)[key]

    def as_dict(self) -> dict:
        """The resolved keys as the record stores them (JSON: lists, not tuples)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.values}

    @property
    def changes(self) -> dict:
        """The keys that differ from `oracle`."""
        return {k: v for k, v in self.values if v != DEFAULTS[k]}

    @property
    def is_oracle(self) -> bool:
        return not self.changes

    @property
    def senses_everything(self) -> bool:
        """No key that changes what the planner observes."""
        return not any(k.startswith(("sensing.", "noise.")) for k in self.changes)

    @property
    def source(self) -> str:
        """Where the planner's obstacles come from: `oracle` (the object list) or a perception sensor."""
        return self["sensing.source"]


ORACLE_LABEL = "oracle"


def _parse_vector(text) -> tuple[float, float]:
    if isinstance(text, list | tuple):
        items = list(text)
    else:
        m = re.fullmatch(r"\[?\s*([^,;\s\]]+)\s*[,;\s]\s*([^,;\s\]]+)\s*\]?", str(text).strip())
        items = [m[1], m[2]] if m else []
    numbers = [Param("component", float, 0.0, "", -MAX_WIND, MAX_WIND).parse(x) for x in items] if len(items) == 2 \
        else None
    if numbers is None:
        raise SpecError("wind.velocity must be [x, y] in m/s")
    return (numbers[0], numbers[1])


def _value(key: str, text):
    p = _BY_NAME.get(key)
    if p is None:
        raise SpecError(f"{key} is not a condition key (keys: {', '.join(_BY_NAME)})")
    if p.type is tuple:
        try:
            return _parse_vector(text)
        except SpecError as e:
            raise SpecError(f"{key}: {e}".replace(f"{key}: wind.velocity", key)) from None
    return p.parse(text)


def parse_condition(spec: str | Condition | None = None) -> Condition:
    """A condition from a spec; `SpecError` names what is wrong."""
    if isinstance(spec, Condition):
        return spec
    text = ORACLE_LABEL if spec is None else str(spec).strip()
    try:
        values = dict(DEFAULTS)
        try:
            items = split_list(text)
        except SpecError as e:
            raise SpecError(f"{e}; expected a preset, key=value,... or both") from None
        if "=" not in items[0]:
            if items[0] not in PRESETS:
                raise SpecError(f"unknown preset {items[0]!r} (presets: {', '.join(PRESETS)})")
            values.update(PRESETS[items[0]])
            items = items[1:]
        seen = set()
        for item in items:
            key, sep, value = item.partition("=")
            key = key.strip()
            if not sep or not value.strip():
                raise SpecError(f"expected key=value, got {item!r}")
            if key in seen:
                raise SpecError(f"{key} given twice")
            seen.add(key)
            values[key] = _value(key, value.strip())
        _check_source(values)
    except SpecError as e:
        raise SpecError(f"{text}: {e}") from None
    return Condition(_label(values), tuple(sorted(values.items())))


def _check_source(values: dict) -> None:
    """Sensor keys belong to their sensor, object-list keys to the object list: a key that would do nothing
    under the chosen source is refused rather than silently ignored."""
    source = values["sensing.source"]
    for k, v in values.items():
        if v == DEFAULTS[k]:
            continue
        if k.startswith(("depth.", "lidar.")) and k.split(".")[0] != source:
            raise SpecError(f"{k} applies only under sensing.source={k.split('.')[0]}")
        if k.startswith("map.") and source == "oracle":
            raise SpecError(f"{k} applies only under perception (sensing.source=depth or lidar)")
        if k in OBJECT_LIST_KEYS and source != "oracle":
            raise SpecError(f"{k} degrades the object list and does not apply under sensing.source={source} "
                            "(perception: use the depth.* or lidar.* keys)")


def _label(values: dict) -> str:
    changes = {k: v for k, v in values.items() if v != DEFAULTS[k]}
    for name, preset in PRESETS.items():
        if changes == {k: v for k, v in preset.items() if v != DEFAULTS[k]}:
            return name
    parts = []
    for k in sorted(changes):
        v = changes[k]
        parts.append(f"{k}=[{','.join(format_value(x) for x in v)}]" if isinstance(v, tuple)
                     else f"{k}={format_value(v)}")
    return ",".join(parts)


def describe() -> list[str]:
    """What `quadplan conditions` prints: presets, then keys with units and defaults."""
    lines = ["presets (quadplan run/bench --condition NAME):"]
    width = max(map(len, PRESETS))
    for name, keys in PRESETS.items():
        shown = ", ".join(f"{k}={format_value(list(v)) if isinstance(v, tuple) else format_value(v)}"
                          for k, v in keys.items()) or "no override"
        lines.append(f"  {name:<{width}}  {PRESET_HELP[name]} ({shown})")
    lines += ["", "keys (--condition 'key=value,...', optionally after a preset: 'noisy,noise.dropout=0.2'):"]
    width = max(len(p.name) for p in KEYS)
    for p in KEYS:
        default = "[0, 0]" if p.type is tuple else format_value(p.default)
        rng = f"[-{MAX_WIND:g}, {MAX_WIND:g}] per axis" if p.type is tuple else p.range_text()
        lines.append(f"  {p.name:<{width}}  default {default:<6} range {rng:<14} {p.help}")
    return lines
