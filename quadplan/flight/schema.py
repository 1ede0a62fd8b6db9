"""The episode record's schema, defined once: names, types, null-ability, ranges, which are wall-clock.

Used by the record's producers (`quadplan.flight.metrics`, the executors' error record) and by every reader of
a results directory (`quadplan.sweeps.episodelog`'s check of each line of episodes.jsonl). SPEC §4 lists the
required keys; a line of the log is the truth of a sweep, so it is checked as such: every required key
present with its type, numbers finite and in range, strings of bounded length, the status one of
`STATUSES`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadplan.worlds.scenario import MAX_SEED

STATUSES = ("success", "collision", "timeout", "stuck", "diverged", "error")
"""Every episode ends in exactly one of these (the first event wins)."""

MAX_TEXT = 4096          # characters of any string field (a scenario path is at most PATH_MAX)
MAX_MESSAGE = 1000       # characters of `error` and `message` (the loop writes at most 500)
MAX_SIM_TIME = 3600.0    # s: the time limit is at most 600 s, plus take-off


@dataclass(frozen=True)
class Field:
    name: str
    kind: type            # str, int, float (any finite number), dict or list
    nullable: bool = False
    low: float | None = None
    high: float | None = None
    wall_clock: bool = False   # measures the machine, not the episode
    required: bool = True      # one of SPEC §4's keys
    since: bool = False        # absent from logs written before the field existed
    max_len: int = MAX_TEXT


FIELDS = (
    Field("scenario", str),
    Field("scenario_sha256", str, nullable=True, required=False, since=True),   # which world flew
    Field("planner", str),
    Field("seed", int, low=0, high=MAX_SEED - 1),
    Field("planner_params", dict, since=True),
    Field("condition", str, since=True),
    Field("conditions", dict, since=True),
    Field("status", str),
    Field("time_to_goal", float, nullable=True, low=0.0, high=MAX_SIM_TIME),
    Field("sim_time", float, low=0.0, high=MAX_SIM_TIME),
    Field("path_length", float, low=0.0),
    Field("optimal_length", float, nullable=True, low=0.0),
    Field("min_clearance", float, nullable=True),
    Field("min_clearance_static", float, nullable=True),
    Field("min_clearance_dynamic", float, nullable=True),
    Field("collisions", int, low=0),
    Field("first_collision", dict, nullable=True),
    Field("planner_tick_mean_ms", float, nullable=True, low=0.0, wall_clock=True),
    Field("planner_tick_p95_ms", float, nullable=True, low=0.0, wall_clock=True),
    Field("control_effort", float, low=0.0),
    Field("wall_time", float, nullable=True, low=0.0, wall_clock=True),
    Field("real_time_factor", float, nullable=True, low=0.0, wall_clock=True),
    Field("error", str, nullable=True, max_len=MAX_MESSAGE),
    Field("planner_ticks", int, low=0, required=False, since=True),
    Field("message", str, nullable=True, required=False, since=True, max_len=MAX_MESSAGE),
    Field("goal_distance", float, nullable=True, low=0.0, required=False, since=True),
    Field("final_position", list, nullable=True, required=False, since=True),
    Field("config", dict, nullable=True, required=False, since=True),
    # SPEC §7: the flight in 3-D and the world's difficulty (every record has them, 2-D worlds too)
    Field("path_length_3d", float, nullable=True, low=0.0, required=False, since=True),
    Field("optimal_length_method", str, nullable=True, required=False, since=True),
    Field("accel_integral", float, nullable=True, low=0.0, required=False, since=True),
    Field("jerk_integral", float, nullable=True, low=0.0, required=False, since=True),
    Field("max_speed", float, nullable=True, low=0.0, required=False, since=True),
    Field("altitude_min", float, nullable=True, required=False, since=True),
    Field("altitude_max", float, nullable=True, required=False, since=True),
    Field("difficulty", dict, nullable=True, required=False, since=True),
)
BY_NAME = {f.name: f for f in FIELDS}

RECORD_KEYS = tuple(f.name for f in FIELDS if f.required)
"""The keys SPEC §4 requires (the record has a few more)."""

WALL_CLOCK_KEYS = tuple(f.name for f in FIELDS if f.wall_clock)
"""Keys that measure the machine, not the episode: the only ones that differ between identical runs."""

LOG_FIELDS = (Field("family", str), Field("trajectory", str, nullable=True, required=False, since=True))
"""What a line of episodes.jsonl adds to the record (and `observer`: whatever a sweep's observer returned)."""
TRAJECTORY_DIR = "trajectories"


def empty_record(**values) -> dict:
    """A record with every field: the given values, else null where a field may be null and zero (or
    empty) where it may not. The executors' record of an episode that never got going."""
    def empty(f: Field):
        if f.nullable:
            return None
        return {int: 0, float: 0.0, dict: {}, list: [], str: ""}[f.kind]

    unknown = set(values) - set(BY_NAME)
    if unknown:
        raise KeyError(f"not record fields: {', '.join(sorted(unknown))}")
    return {f.name: values[f.name] if f.name in values else empty(f) for f in FIELDS}


def _kind_ok(value, kind: type) -> bool:
    if isinstance(value, bool):
        return False
    if kind is float:
        return isinstance(value, int | float)
    return isinstance(value, kind)


def field_problem(f: Field, value) -> str | None:
    """What is wrong with `value` for field `f`, or None."""
    if value is None:
        return None if f.nullable else f"{f.name} is null"
    if not _kind_ok(value, f.kind):
        return f"{f.name} is {type(value).__name__}, expected {f.kind.__name__}"
    if f.kind in (int, float):
        if isinstance(value, float) and not math.isfinite(value):
            return f"{f.name} is not finite"
        if (f.low is not None and value < f.low) or (f.high is not None and value > f.high):
            lo = "" if f.low is None else f"{f.low:g} <= "
            hi = "" if f.high is None else f" <= {f.high:g}"
            return f"{f.name} = {value!r:.40} is out of range ({lo}{f.name}{hi})"
    if f.kind is str and len(value) > f.max_len:
        return f"{f.name} is longer than {f.max_len} characters"
    return None


def record_problem(rec, log_line: bool = True) -> str | None:
    """What makes `rec` not an episode record (None when it is one); `log_line`: a line of
    episodes.jsonl, which also carries `family` and `trajectory`."""
    if not isinstance(rec, dict):
        return "not an object"
    fields = FIELDS + LOG_FIELDS if log_line else FIELDS
    missing = [f.name for f in fields if f.required and not f.since and f.name not in rec]
    if missing:
        return f"missing {', '.join(missing)}"
    for f in fields:
        if f.name in rec:
            problem = field_problem(f, rec[f.name])
            if problem is not None:
                return problem
    traj = rec.get("trajectory") if log_line else None
    if traj is not None:
        folder, _, name = traj.partition("/")
        if folder != TRAJECTORY_DIR or not name.endswith(".npz") or "/" in name or "\\" in name \
                or name.startswith("."):
            return f"trajectory {traj[:80]!r} is not a file in {TRAJECTORY_DIR}/"
    if rec["status"] not in STATUSES:
        return f"status {str(rec['status'])[:40]!r} is not one of {', '.join(STATUSES)}"
    return None
