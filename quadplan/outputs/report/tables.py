"""The report's tables: records to the episodes table, conditions, aggregation per planner x family x
condition, and summary.md.

Conditions (`quadplan.flight.conditions`): an episode is (scenario, planner, seed, condition), a line without a
condition is `oracle`. The labels come from the records, and their keys from each record's `conditions`
dict (authoritative) over `parse_condition(label)`. Every table is computed within one condition (with
several, summary.md has one section per condition); across the conditions that differ from each other
in exactly one key, the degradation tables put each planner's success rate and median time against that
key's value (`degradation_groups`).
"""

from __future__ import annotations

import functools
import math
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "disable")
from quadplan.common.text import slug
from quadplan.flight.schema import FIELDS, LOG_FIELDS, RECORD_KEYS, STATUSES
from quadplan.outputs.report.statistics import (
    BOOTSTRAP_SAMPLES,
    BOOTSTRAP_SEED,
    MIN_N,
    bootstrap_median_ci,
    mcnemar_exact,
    natural_key,
    resampling_units,
    stratified_bootstrap_ci,
    weighted_median,
    wilcoxon_paired,
    wilson_interval,
)

REFERENCE_PLANNER = "fcdapf"


class ReportError(ValueError):
    """Bad report input (one line)."""


def _spec_columns() -> list[str]:
    cols = []
    for key in RECORD_KEYS:
        if key in ("planner_params", "conditions"):     # dicts: flattened among the extra columns
            continue
        if key == "first_collision":
            cols += ["first_collision_time", "first_collision_x", "first_collision_y", "first_collision_obstacle"]
        else:
            cols.append(key)
        if key == "seed":
            cols.append("family")
    return cols


SPEC_COLUMNS = _spec_columns()
"""The CSV/parquet columns for SPEC §4 (from the record's schema), in this order; extra record keys follow,
flattened with `_`."""

INT_COLUMNS = {f.name for f in FIELDS if f.kind is int}
STR_COLUMNS = {f.name for f in (*FIELDS, *LOG_FIELDS) if f.kind is str} | {"first_collision_obstacle"}

# ----------------------------------------------------------------------------------------- the table

def flatten(record: dict) -> dict:
    """One CSV row from a record: nested fields joined with `_`; `first_collision.position` becomes
    `first_collision_x`/`_y`, `final_position` `_x`/`_y`/`_z`, `config.k` `config_k`."""
    row = {}
    fc = record.get("first_collision") or {}
    pos = fc.get("position") or [None, None]
    row.update(first_collision_time=fc.get("time"), first_collision_x=pos[0], first_collision_y=pos[1],
               first_collision_obstacle=fc.get("obstacle"))
    for key, value in record.items():
        if key == "first_collision":
            continue
        if key == "final_position":
            v = value or [None, None, None]
            row.update(final_position_x=v[0], final_position_y=v[1], final_position_z=v[2])
        else:
            _flatten_into(row, key, value)
    return row


def _flatten_into(row: dict, key: str, value) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten_into(row, f"{key}_{k}", v)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _flatten_into(row, f"{key}_{i}", v)
    else:
        row[key] = value


def load_records(out: str | Path) -> list[dict]:
    """Every complete episode of a sweep directory, sorted by (scenario, planner, seed, condition); a
    line written before conditions existed gets `condition = "oracle"` (`episodelog.record_key`)."""
    from quadplan.sweeps.episodelog import read_episodes

    recs = []
    for key, r in read_episodes(Path(out)).items():
        recs.append(r if r.get("condition") else dict(r, condition=key[3] if len(key) > 3 else ORACLE))
    recs.sort(key=lambda r: (natural_key(r["scenario"]), r["planner"], int(r["seed"]), natural_key(condition_of(r))))
    return recs


def episodes_frame(records: list[dict]):
    """The one-row-per-episode table with fixed SPEC columns first and stable dtypes."""
    import pandas as pd

    rows = [flatten(r) for r in records]
    for row in rows:
        row["condition"] = row.get("condition") or ORACLE
    extra = []
    for row in rows:
        for k in row:
            if k not in SPEC_COLUMNS and k not in extra:
                extra.append(k)
    config_cols = sorted(k for k in extra if k.startswith("config_"))
    others = [k for k in extra if not k.startswith("config_")]
    columns = SPEC_COLUMNS + others + config_cols
    data = {}
    for col in columns:
        values = [row.get(col) for row in rows]
        if col in STR_COLUMNS or any(isinstance(v, str) for v in values):
            data[col] = pd.Series(values, dtype="string")
        elif col in INT_COLUMNS and all(v is not None for v in values):
            data[col] = pd.Series(values, dtype="int64")
        elif any(isinstance(v, bool) for v in values) and all(isinstance(v, bool) for v in values):
            data[col] = pd.Series(values, dtype="bool")
        else:
            data[col] = pd.Series([math.nan if v is None else v for v in values], dtype="float64")
    return pd.DataFrame(data, columns=columns)


# ----------------------------------------------------------------------------------------- conditions

ORACLE = "oracle"
"""The condition of a line written before conditions existed (`quadplan.sweeps.episodelog.record_key`)."""

_UNKNOWN = ""
"""The key under which a condition whose keys cannot be known (a label that does not parse here and
no `conditions` dict in its records) stands alone: it is in no degradation curve."""


def condition_of(rec: dict) -> str:
    """An episode's condition label; `oracle` for a line without one."""
    return rec.get("condition") or ORACLE


@functools.lru_cache(maxsize=256)
def _parsed_condition(label: str) -> tuple:
    try:
        from quadplan.flight.conditions import parse_condition

        return tuple(parse_condition(label).values)
    except Exception:  # a label from a newer quadplan, or the module missing: the records must say
        return ()


def _defaults() -> dict:
    try:
        from quadplan.flight.conditions import DEFAULTS

        return dict(DEFAULTS)
    except Exception:
        return {}


def _normal_value(key: str, value, defaults: dict):
    """A condition value as the report compares it: lists as tuples; null (how JSON writes inf) as the
    key's default when that default is not finite (`sensing.range`)."""
    if isinstance(value, list):
        return tuple(value)
    d = defaults.get(key)
    if value is None and isinstance(d, float) and not math.isfinite(d):
        return d
    return value


def condition_values(rec: dict | str) -> dict:
    """The resolved keys of a record's condition (or of a label): every key `parse_condition(label)`
    reconstructs, overlaid with the record's `conditions` dict, which is authoritative (an empty dict
    says nothing). A label that does not parse here still gets its record's keys over the defaults; with
    neither it is `{"": label}`, a condition that stands alone."""
    label = condition_of(rec) if isinstance(rec, dict) else str(rec or ORACLE)
    defaults = _defaults()
    values = dict(_parsed_condition(label))
    stored = rec.get("conditions") if isinstance(rec, dict) else None
    if isinstance(stored, dict) and stored:
        if not values:
            values = dict(defaults)
        values.update({k: _normal_value(k, v, defaults) for k, v in stored.items()})
    return values or {_UNKNOWN: label}


def condition_changes(values: dict) -> dict:
    """The keys of a resolved condition that differ from `oracle`'s (unknown keys always count)."""
    defaults = _defaults()
    return {k: v for k, v in values.items() if k not in defaults or v != defaults[k]}


def format_condition_value(v) -> str:
    """A condition value as the tables print it: `∞`, `3`, `0.05`, `true`, `[3, 0]`."""
    if isinstance(v, float) and math.isinf(v):
        return "∞" if v > 0 else "-∞"
    if isinstance(v, tuple | list):
        return "[" + ", ".join(format_condition_value(x) for x in v) + "]"
    from quadplan.planners.params import format_value

    return format_value(v)


def changes_text(changes: dict) -> str:
    """`noise.position=0.05, sensing.range=3`, or `none (oracle)`."""
    return ", ".join(f"{k}={format_condition_value(v)}" for k, v in sorted(changes.items()) if k != _UNKNOWN) \
        or ("keys unknown here" if _UNKNOWN in changes else "none (oracle)")


def condition_table(records: list[dict], run: dict | None = None) -> dict[str, dict]:
    """label -> resolved keys of every condition in the records (from its first record), ordered:
    `oracle` first, then as the sweep listed them (run.json), then by the keys they change and their
    label in natural order."""
    table: dict[str, dict] = {}
    for r in records:
        label = condition_of(r)
        if label not in table:
            table[label] = condition_values(r)
    listed = {c: i for i, c in enumerate((run or {}).get("conditions") or [])}
    order = sorted(table, key=lambda c: (c != ORACLE, listed.get(c, len(listed)),
                                         sorted(condition_changes(table[c])), natural_key(c)))
    return {c: table[c] for c in order}


def by_condition(records: list[dict], run: dict | None = None) -> dict[str, list[dict]]:
    """The records split by condition label, in `condition_table` order: nothing is pooled across them."""
    groups = {c: [] for c in condition_table(records, run)}
    for r in records:
        groups[condition_of(r)].append(r)
    return groups


def _sort_value(v):
    """Numbers by value (inf last), anything else after them by its text."""
    if isinstance(v, int | float) and not isinstance(v, bool):
        return (0, float(v), "")
    return (1, 0.0, format_condition_value(v))


def degradation_groups(table: dict[str, dict]) -> list[dict]:
    """The degradation curves of a sweep: for each key, the conditions that differ from each other in
    that key alone (every other key equal), when they give at least two values of it. E.g. oracle,
    range-5, range-3 and range-2 differ only in `sensing.range` (oracle at its default, inf); `windy`
    changes two keys from oracle, so it forms a curve only with another condition that has its gust and
    another wind velocity (or its wind velocity and another gust).

    Each group: `key`, `base` (the other keys' changes from oracle; {} for the family around oracle),
    `points` [(value, label)] by value (numbers ascending, inf last), `name` (plots/degradation_<key>.png,
    `.` as `_`; a group with a non-oracle base gets `__<base slug>`)."""
    keys = sorted({k for v in table.values() for k in v if k != _UNKNOWN})
    groups: dict[tuple, list] = {}
    for key in keys:
        for label, values in table.items():
            if key not in values:
                continue
            rest = tuple(sorted((k, repr(v)) for k, v in values.items() if k != key))
            groups.setdefault((key, rest), []).append((values[key], label))
    out = []
    for (key, _), points in groups.items():
        if len({repr(v) for v, _ in points}) < 2:
            continue
        points.sort(key=lambda pl: (_sort_value(pl[0]), natural_key(pl[1])))
        others = {k: v for k, v in table[points[0][1]].items() if k != key}
        base = condition_changes(others)
        name = "degradation_" + key.replace(".", "_")
        if base:
            name += "__" + slug(",".join(f"{k}={format_condition_value(v)}" for k, v in sorted(base.items())))
        out.append({"key": key, "base": base, "points": points, "name": name})
    out.sort(key=lambda g: (g["key"], bool(g["base"]), g["name"]))
    return out


def degradation_cells(records: list[dict], group: dict) -> dict:
    """The statistics of one degradation curve: {"cells": {(planner, label): cell_stats}, "pool": text,
    "restricted": bool}. Each point pools a condition's episodes like the headline (the generated
    families when the sweep ran any, else every scenario), and a planner's points are all over the same
    (scenario, seed) pairs: those it ran under every condition of the curve (`restricted` when that
    left some out)."""
    labels = [label for _, label in group["points"]]
    gen = generated_families()
    recs = [r for r in records if condition_of(r) in labels]
    gen_recs = [r for r in recs if r["family"] in gen]
    pool = "the generated families" if gen_recs else "every scenario"
    if gen_recs:
        recs = gen_recs
    defaults = _defaults()
    base = next((c for v, c in group["points"] if group["key"] in defaults and v == defaults[group["key"]]), None)
    cells, vs_base, restricted = {}, {}, False
    for p in _ordered_planners(r["planner"] for r in recs):
        mine = [r for r in recs if r["planner"] == p]
        runs = {c: {(r["scenario"], r["seed"]) for r in mine if condition_of(r) == c} for c in labels}
        runs = {c: s for c, s in runs.items() if s}
        common = set.intersection(*runs.values())
        restricted |= any(s != common for s in runs.values())
        kept = [r for r in mine if (r["scenario"], r["seed"]) in common]
        for c in runs:
            cell = [r for r in kept if condition_of(r) == c]
            if cell:
                cells[(p, c)] = cell_stats(cell)
        if base in runs and kept:
            # The same planner under each condition against itself at the key's default, paired on
            # (scenario, seed): `paired` with the conditions in the planner's place.
            pseudo = [dict(r, planner=condition_of(r), condition=ORACLE) for r in kept]
            pairs = paired(pseudo, base)
            head = _head_key(pseudo)
            for c in runs:
                if c != base and (ORACLE, head, c) in pairs:
                    vs_base[(p, c)] = pairs[(ORACLE, head, c)]
    return {"cells": cells, "pool": pool, "restricted": restricted, "base": base, "vs_base": vs_base}


# --------------------------------------------------------------------------------------- aggregation

def _ordered_planners(names) -> list[str]:
    """Registry order; a variant `NAME[...]` right after its planner."""
    try:
        from quadplan.planners import planner_names

        order = {n: i for i, n in enumerate(planner_names())}
    except Exception:  # the report must not depend on the registry importing cleanly
        order = {}
    return sorted(set(names), key=lambda n: (order.get(n.partition("[")[0], len(order)), n))


def _families(records) -> list[str]:
    """The paper's experiments first, then the rest in natural order."""
    return sorted({r["family"] for r in records}, key=lambda f: (not f.startswith("paper-"), natural_key(f)))


def _median(values) -> tuple[float, int]:
    x = [v for v in values if v is not None and math.isfinite(v)]
    return (float(np.median(x)) if x else math.nan, len(x))


def generated_families() -> set[str]:
    """The names of the generated families (`FAMILY:SEED` scenarios), from quadplan.worlds.families."""
    try:
        from quadplan.worlds.families import REGISTRY

        return set(REGISTRY)
    except Exception:  # the report must not depend on the generators importing cleanly
        return set()


def _ok_times(units) -> list[float]:
    return [r["time_to_goal"] for u in units for r in u
            if r["status"] == "success" and r.get("time_to_goal") is not None]


def _success_rate_stat(units):
    """statistic(weights) for `stratified_bootstrap_ci`: the success rate over the drawn units' episodes."""
    k = np.array([sum(r["status"] == "success" for r in u) for u in units], dtype=float)
    n = np.array([len(u) for u in units], dtype=float)
    return lambda w: (w @ k) / (w @ n)


def _median_time_stat(units):
    """statistic(weights): the median time to goal over the drawn units' successful episodes."""
    times, owner = [], []
    for i, u in enumerate(units):
        for t in _ok_times([u]):
            times.append(t)
            owner.append(i)
    owner = np.asarray(owner, dtype=int)
    return lambda w: weighted_median(times, w[:, owner])


def success_interval(recs: list[dict]) -> tuple[float, float, str]:
    """(low, high, method) of the success rate of `recs`; NaNs with fewer than MIN_N units.

    - `wilson`: the units are the episodes themselves (one family whose worlds each ran once, or one
      world and its trials): the Wilson score interval on k/N.
    - `bootstrap`: the stratified bootstrap over worlds (`resampling_units`).
    - `wilson-worlds`: the bootstrap of a rate of 0 or 1 is a single point, however few worlds agree:
      then every world agrees, and the Wilson interval on the worlds (k = 0 or W of W) says how far that
      goes; NaNs with fewer than MIN_N worlds. Worlds, not units: the trials of a fixed world are units
      of the bootstrap, but they are not independent worlds.
    """
    strata = resampling_units(recs)
    units = [u for s in strata for u in s]
    if len(units) < MIN_N:
        return (math.nan, math.nan, "")
    k = sum(r["status"] == "success" for r in recs)
    if len(strata) == 1 and all(len(u) == 1 for u in units):
        return (*wilson_interval(k, len(recs)), "wilson")
    if k in (0, len(recs)):
        worlds = len({r["scenario"] for r in recs})
        if worlds < MIN_N:
            return (math.nan, math.nan, "")
        return (*wilson_interval(0 if k == 0 else worlds, worlds), "wilson-worlds")
    return (*stratified_bootstrap_ci(strata, _success_rate_stat(units)), "bootstrap")


def time_interval(recs: list[dict]) -> tuple[float, float]:
    """Bootstrap interval of the median time to goal of the successful episodes of `recs`: over the
    episodes when they are independent (one stratum of single-episode units), else stratified over
    worlds. NaNs with fewer than MIN_N successful episodes or MIN_N units."""
    strata = resampling_units(recs)
    units = [u for s in strata for u in s]
    times = _ok_times(units)
    if len(times) < MIN_N or len(units) < MIN_N:
        return (math.nan, math.nan)
    if len(strata) == 1 and all(len(u) == 1 for u in units):
        return bootstrap_median_ci(times)
    return stratified_bootstrap_ci(strata, _median_time_stat(units))


def cell_stats(recs: list[dict]) -> dict:
    """Statistics of one planner × family cell (or of a pooled row)."""
    n = len(recs)
    counts = {s: sum(r["status"] == s for r in recs) for s in STATUSES}
    ok = [r for r in recs if r["status"] == "success"]
    times = [r["time_to_goal"] for r in ok]
    ratios = [r["path_length"] / r["optimal_length"] for r in ok
              if r.get("optimal_length") and r.get("path_length") is not None]
    lo, hi, how = success_interval(recs)
    return {
        "n": n, "worlds": len({r["scenario"] for r in recs}), "counts": counts, "success": counts["success"],
        "success_ci": (lo, hi), "success_ci_method": how,
        "time": _median(times), "time_ci": time_interval(recs),
        "ratio": _median(ratios),
        "clearance": _median([r.get("min_clearance") for r in recs]),
        "effort": _median([r.get("control_effort") for r in ok]),
        "tick_p95": _median([r.get("planner_tick_p95_ms") for r in recs]),
        "times": [t for t in times if t is not None],
        # SPEC §7's figures of the flight (the 3-D section shows them for 3-D worlds)
        "path_3d": _median([r.get("path_length_3d") for r in ok]),
        "ratio_3d": _median([r["path_length_3d"] / r["optimal_length"] for r in ok
                             if r.get("optimal_length") and r.get("path_length_3d") is not None]),
        "jerk": _median([r.get("jerk_integral") for r in ok]),
        "max_speed": _median([r.get("max_speed") for r in recs]),
        "altitude": (_extreme(min, [r.get("altitude_min") for r in recs]),
                     _extreme(max, [r.get("altitude_max") for r in recs])),
    }


def _extreme(pick, values) -> float:
    x = [v for v in values if v is not None and math.isfinite(v)]
    return float(pick(x)) if x else math.nan


def aggregate(records: list[dict]) -> dict[tuple[str, str, str], dict]:
    """(condition, family, planner) -> cell_stats, plus (condition, "all", planner) when the condition
    ran more than one family and (condition, "generated", planner) pooled over the generated families
    when it ran any. Nothing is pooled across conditions."""
    gen = generated_families()
    out = {}
    for cond, recs in by_condition(records).items():
        fams = _families(recs)
        groups: dict[tuple[str, str, str], list] = {}
        for r in recs:
            groups.setdefault((cond, r["family"], r["planner"]), []).append(r)
            if len(fams) > 1:
                groups.setdefault((cond, "all", r["planner"]), []).append(r)
            if r["family"] in gen:
                groups.setdefault((cond, "generated", r["planner"]), []).append(r)
        out.update({k: cell_stats(v) for k, v in groups.items()})
    return out


def _unit_key(r: dict, single_world_families: set[str]):
    """The unit an episode pair belongs to: its world, or its trial in a family of one world."""
    return (condition_of(r), r["family"], r["scenario"], r["seed"] if r["family"] in single_world_families else None)


def paired(records: list[dict], reference: str = REFERENCE_PLANNER) -> dict[tuple[str, str, str], dict]:
    """(condition, family, planner) -> paired comparison with `reference` over the (scenario, seed,
    condition) episodes both ran: a pair never crosses conditions. (condition, "all", planner) and
    (condition, "generated", planner) are pooled as in `aggregate`.

    The counts (`both`, `only_planner`, ...) are over episode pairs. The tests are over the independent
    units (`resampling_units`: worlds, or the trials of a family of one world): per unit the difference
    in success rate over its pairs; `mcnemar_p` is the two-sided sign test on the units that favour either
    side (`binomtest`), which is the exact McNemar test when every unit is one pair. Δt is the median over
    units of each unit's median time difference where both succeeded, `wilcoxon_p` the signed-rank test
    on those. Tests on fewer than MIN_N units are NaN."""
    ref = {(r["scenario"], r["seed"], condition_of(r)): r for r in records if r["planner"] == reference}
    if not ref:
        return {}
    gen = generated_families()
    groups: dict[tuple[str, str, str], list] = {}
    single_of: dict[str, set] = {}
    for cond, recs in by_condition(records).items():
        fams = _families(recs)
        worlds_of: dict[str, set] = {}
        for r in recs:
            worlds_of.setdefault(r["family"], set()).add(r["scenario"])
        single_of[cond] = {f for f, w in worlds_of.items() if len(w) == 1}
        for r in recs:
            key = (r["scenario"], r["seed"], cond)
            if r["planner"] == reference or key not in ref:
                continue
            pair = (r, ref[key])
            groups.setdefault((cond, r["family"], r["planner"]), []).append(pair)
            if len(fams) > 1:
                groups.setdefault((cond, "all", r["planner"]), []).append(pair)
            if r["family"] in gen:
                groups.setdefault((cond, "generated", r["planner"]), []).append(pair)
    out = {}
    for key, pairs in groups.items():
        single = single_of[key[0]]
        a_ok = [a["status"] == "success" for a, _ in pairs]
        b_ok = [b["status"] == "success" for _, b in pairs]
        both = sum(x and y for x, y in zip(a_ok, b_ok, strict=True))
        only_a = sum(x and not y for x, y in zip(a_ok, b_ok, strict=True))
        only_b = sum(y and not x for x, y in zip(a_ok, b_ok, strict=True))
        units: dict[tuple, list] = {}
        for (a, b), x, y in zip(pairs, a_ok, b_ok, strict=True):
            units.setdefault(_unit_key(a, single), []).append((x, y, a["time_to_goal"], b["time_to_goal"]))
        diffs = [np.mean([int(x) - int(y) for x, y, _, _ in u]) for u in units.values()]
        better, worse = sum(d > 0 for d in diffs), sum(d < 0 for d in diffs)
        dts = [float(np.median([ta - tb for x, y, ta, tb in u if x and y])) for u in units.values()
               if any(x and y for x, y, _, _ in u)]
        n_t, med_dt, p_t = wilcoxon_paired(dts, [0.0] * len(dts))
        enough = len(units) >= MIN_N
        out[key] = {"pairs": len(pairs), "units": len(units), "both": both, "only_planner": only_a,
                    "only_reference": only_b, "neither": len(pairs) - both - only_a - only_b,
                    "units_better": better, "units_worse": worse,
                    "mcnemar_p": mcnemar_exact(better, worse) if enough else math.nan,
                    "time_n": n_t, "time_median_diff": med_dt,
                    "wilcoxon_p": p_t if n_t >= MIN_N else math.nan}
    return out


# ----------------------------------------------------------------------------------------- markdown

def _f(v, fmt=".2f", unit="") -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:{fmt}}{unit}"


def _pct(k: int, n: int) -> str:
    return "–" if n == 0 else f"{k}/{n} ({100 * k / n:.0f} %)"


def _p(p: float) -> str:
    if p is None or not math.isfinite(p):
        return "–"
    return "<0.001" if p < 0.001 else f"{p:.3f}"


def md(text) -> str:
    """A value made safe for a markdown table cell: `|` escaped, line breaks flattened."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


ERRORS_SHOWN = 20
ERROR_CHARS = 300
"""summary.md lists the first ERRORS_SHOWN errors, each message on one line of at most ERROR_CHARS
characters (then an ellipsis): a log line may carry a message of any length."""


def error_text(message) -> str:
    """An error message for summary.md: one line, no backticks (it sits in a code span), at most
    ERROR_CHARS characters, the cut marked with an ellipsis."""
    text = " ".join(str(message).split()).replace("`", "'")
    return text if len(text) <= ERROR_CHARS else text[:ERROR_CHARS - 1] + "…"


_CI_MARK = {"wilson": "", "bootstrap": "ᵇ", "wilson-worlds": "ʷ", "": ""}


def _success_cell(s: dict) -> str:
    lo, hi = s["success_ci"]
    if not math.isfinite(lo):
        return f"{_pct(s['success'], s['n'])} [–]"
    return (f"{_pct(s['success'], s['n'])} [{100 * lo:.0f}, {100 * hi:.0f}] %"
            f"{_CI_MARK[s['success_ci_method']]}")


def _time_cell(s: dict) -> str:
    t, nt = s["time"]
    if not nt:
        return "–"
    lo, hi = s["time_ci"]
    return f"{t:.2f} [{lo:.2f}, {hi:.2f}]" if math.isfinite(lo) else f"{t:.2f} [–, n = {nt}]"


def _plural(n: int, word: str) -> str:
    many = word[:-1] + "ies" if word.endswith("y") else word + "s"
    return f"{n} {word if n == 1 else many}"


def _world_groups(recs: list[dict], gen: set[str]) -> str:
    """`2 fixed worlds × 5 trials + 30 generated worlds × 1 trial`: the design of one planner's episodes."""
    trials: dict[str, set] = {}
    for r in recs:
        trials.setdefault(r["scenario"], set()).add(r["seed"])
    fam = {r["scenario"]: r["family"] for r in recs}
    counts: dict[tuple[bool, int], int] = {}
    for scen, seeds in trials.items():
        key = (fam[scen] in gen, len(seeds))
        counts[key] = counts.get(key, 0) + 1
    parts = []
    for (is_gen, t), w in sorted(counts.items(), key=lambda kv: (kv[0][0], -kv[0][1])):
        kind = "generated " if is_gen else "fixed "
        parts.append(f"{w} {kind}world{'' if w == 1 else 's'} × {_plural(t, 'trial')}")
    return " + ".join(parts)


def design_line(records: list[dict]) -> str:
    """The sweep's arithmetic: planners × worlds × trials (× conditions) = episodes."""
    gen = generated_families()
    by_planner: dict[str, list] = {}
    for r in records:
        by_planner.setdefault(r["planner"], []).append(r)
    if not by_planner:
        return "0 episodes"
    conds = list(condition_table(records))
    designs = {frozenset((r["scenario"], r["seed"], condition_of(r)) for r in recs) for recs in by_planner.values()}
    worlds = len({r["scenario"] for r in records})
    fams = len({r["family"] for r in records})
    full = False
    if len(designs) == 1:
        design = next(iter(designs))
        trials = {(s, seed) for s, seed, _ in design}
        full = len(design) == len(trials) * len(conds)
    if full:
        first = [r for r in next(iter(by_planner.values())) if condition_of(r) == conds[0]]
        groups = _world_groups(first, gen)
        groups = f"({groups})" if "+" in groups else groups
        axis = f" × {_plural(len(conds), 'condition')}" if len(conds) > 1 else ""
        return (f"{len(records)} episodes = {_plural(len(by_planner), 'planner')} × {groups}{axis}, "
                f"in {_plural(fams, 'family')}")
    axis = f" under {_plural(len(conds), 'condition')}" if len(conds) > 1 else ""
    return (f"{len(records)} episodes of {_plural(len(by_planner), 'planner')} on {_plural(worlds, 'world')}{axis} "
            f"in {_plural(fams, 'family')}; the planners did not all run the same worlds and trials"
            f"{' under every condition' if axis else ''} (see each row's N and worlds)")


def three_d_families(records: list[dict], world) -> set[str]:
    """The families whose worlds are 3-D (SPEC §7), from one world of each: `world(ref)` is the Scenario
    of a reference, or None where it cannot be loaded (then the family counts as 2-D)."""
    first: dict[str, str] = {}
    for r in records:
        first.setdefault(r["family"], r["scenario"])
    out = set()
    for fam, ref in first.items():
        scenario = world(ref)
        if scenario is not None and getattr(scenario, "dims", 2) == 3:
            out.add(fam)
    return out


def difficulty_keys(records: list[dict]) -> list[str]:
    """The numeric difficulty figures the records carry (`difficulty`, a dict; episodes.csv's
    difficulty_* columns), in their first order; none while no record has them."""
    keys: list[str] = []
    for r in records:
        for k, v in (r.get("difficulty") or {}).items():
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and k not in keys:
                keys.append(k)
    return keys


def _head_key(recs: list[dict]) -> str | None:
    """The row the headline shows: the generated families pooled, else `all`, else the one family."""
    fams = _families(recs)
    if any(f in generated_families() for f in fams):
        return "generated"
    return "all" if len(fams) > 1 else (fams[0] if fams else None)


def _headline_lines(recs, cond, stats, pairs, reference, h) -> list[str]:
    """The headline of one condition's episodes: pooled over the generated families."""
    planners = _ordered_planners(r["planner"] for r in recs)
    gen_fams = [f for f in _families(recs) if f in generated_families()]
    head_key = _head_key(recs)
    L = ["", f"{h} Headline", ""]
    if gen_fams:
        L.append(f"Pooled over the generated families ({', '.join(md(f) for f in gen_fams)}): each world "
                 "counts with all its trials, and the intervals (95 %) treat the worlds, not the episodes, as the "
                 "independent units (see How to read this).")
    else:
        L.append("This sweep ran no generated family: the headline pools every scenario it ran.")
    L += ["", "| planner | worlds | N | success [95 % CI] | time to goal, s: median [95 % CI] | ok | path/opt "
          f"| vs {md(reference)}: units +/− (p) |",
          "|---|---:|---:|---|---|---:|---|---|"]
    for p in planners:
        s = stats.get((cond, head_key, p))
        if s is None:
            continue
        c = pairs.get((cond, head_key, p))
        vs = "reference" if p == reference else (
            f"{c['units_better']}/{c['units_worse']} ({_p(c['mcnemar_p'])})" if c else "–")
        L.append(f"| {md(p)} | {s['worlds']} | {s['n']} | {_success_cell(s)} | {_time_cell(s)} | "
                 f"{s['time'][1]} | {_f(s['ratio'][0], '.3f')} | {vs} |")
    return L


def _detail_lines(recs, cond, stats, pairs, reference, h, three_d: set | frozenset = frozenset()) -> list[str]:
    """Outcomes, performance, the flight in 3-D (the families in `three_d`, 3-D worlds) and paired
    comparisons of one condition's episodes."""
    planners = _ordered_planners(r["planner"] for r in recs)
    fams = _families(recs)
    gen_fams = [f for f in fams if f in generated_families()]
    rows = list(fams)
    if 2 <= len(gen_fams) < len(fams):
        rows.append("generated")
    if len(fams) > 1:
        rows.append("all")
    cells = [(fam, p, stats[(cond, fam, p)]) for fam in rows for p in planners if (cond, fam, p) in stats]
    shown = ["success"] + [k for k in STATUSES[1:] if any(s["counts"][k] for fam, _, s in cells if fam in fams)]
    hidden = [k for k in STATUSES[1:] if k not in shown]
    L = [f"{h} Outcomes", ""]
    if hidden:
        L += [f"No episode ended in {', '.join(f'`{k}`' for k in hidden)}: those columns are left out.", ""]
    L += ["| " + " | ".join(["family", "planner", "N", "worlds", "success [95 % CI]", *shown[1:]]) + " |",
          "|---|---|---:|---:|---|" + "---|" * len(shown[1:])]
    for fam, p, s in cells:
        c, n = s["counts"], s["n"]
        L.append(f"| {md(fam)} | {md(p)} | {n} | {s['worlds']} | {_success_cell(s)} |"
                 + "".join(f" {_pct(c[k], n)} |" for k in shown[1:]))
    L += ["", f"{h} Performance", "",
          "| family | planner | ok | time to goal, s: median [95 % CI] | path/opt | clearance, m (n) "
          "| effort, N·s | tick p95, ms |",
          "|---|---|---:|---|---|---|---|---|"]
    for fam, p, s in cells:
        cl, ncl = s["clearance"]
        L.append(f"| {md(fam)} | {md(p)} | {s['time'][1]} | {_time_cell(s)} | {_f(s['ratio'][0], '.3f')} | "
                 f"{_f(cl, '.3f')} ({ncl}) | {_f(s['effort'][0], '.1f')} | {_f(s['tick_p95'][0], '.3f')} |")
    L += _flight3d_lines([(fam, p, s) for fam, p, s in cells if fam in three_d], h)
    L += ["", f"{h} Paired comparison with {reference}", ""]
    mine = [(fam, p, pairs[(cond, fam, p)]) for fam in rows for p in planners if (cond, fam, p) in pairs]
    if not mine:
        if planners == [reference]:
            L.append(f"Only {md(reference)} ran here: no paired comparison.")
        else:
            where = " under this condition" if cond != ORACLE or len(condition_table(recs)) > 1 else ""
            L.append(f"{md(reference)} is not in this sweep{where} (or shares no scenario and seed with another "
                     "planner): no paired comparison.")
    else:
        L += ["| family | planner | pairs | units | both ok | + only planner | − only " + md(reference)
              + " | neither | units +/− | p | Δt units | Δt median, s | Wilcoxon p |",
              "|---|---|---:|---:|---:|---:|---:|---:|---|---|---:|---|---|"]
        for fam, p, c in mine:
            L.append(f"| {md(fam)} | {md(p)} | {c['pairs']} | {c['units']} | {c['both']} | {c['only_planner']} | "
                     f"{c['only_reference']} | {c['neither']} | {c['units_better']}/{c['units_worse']} | "
                     f"{_p(c['mcnemar_p'])} | {c['time_n']} | {_f(c['time_median_diff'], '+.2f')} | "
                     f"{_p(c['wilcoxon_p'])} |")
    return L


def _flight3d_lines(cells: list, h: str) -> list[str]:
    """The 3-D worlds' families: the flight's 3-D figures per planner (SPEC §7's record keys)."""
    if not cells:
        return []
    L = ["", f"{h} Flight in 3-D", "",
         "The families of 3-D worlds. Medians over the successful episodes (ok): the 3-D path length, over the "
         "optimal length where the world has one, and FlightBench's smoothness ∫‖j‖² dt; over all episodes: the "
         "maximum speed; the altitude flown, the lowest and highest over all episodes.", "",
         "| family | planner | ok | path 3-D, m | path 3-D/opt | ∫‖j‖² dt, m²/s⁵ | max speed, m/s "
         "| altitude, m: lowest–highest |",
         "|---|---|---:|---|---|---|---|---|"]
    for fam, p, s in cells:
        lo, hi = s["altitude"]
        L.append(f"| {md(fam)} | {md(p)} | {s['time'][1]} | {_f(s['path_3d'][0], '.2f')} | "
                 f"{_f(s['ratio_3d'][0], '.3f')} | {_f(s['jerk'][0], '.1f')} | {_f(s['max_speed'][0], '.2f')} | "
                 f"{_f(lo, '.2f')}–{_f(hi, '.2f')} |")
    return L


def _how_to_read(reference: str, multi: bool, curves: bool) -> list[str]:
    L = ["## How to read this", "",
         "- A **world** is one scenario: a generated `FAMILY:SEED` (`crossing:0` … `crossing:4` are five "
         "worlds of the family `crossing`) or a fixed (built-in or file) scenario, which is its own family. "
         "A world's **trials** are its episodes with different seeds, which differ only in the gust "
         "disturbance: they are not independent worlds."]
    if multi:
        L.append("- A **condition** (`quadplan conditions`) is what the planner senses and what the air and the "
                 "rotors do; `oracle` (every obstacle exact, everywhere, every tick) is the default, and a line "
                 "written before conditions existed is an `oracle` episode. An episode is (scenario, planner, "
                 "seed, condition): every table below is computed within one condition's section, and nothing "
                 "is pooled or paired across conditions.")
    L += ["- One row per planner × family; `generated` pools the generated families, `all` every family. "
          "**N** is the number of episodes in the row, **worlds** the number of worlds; every rate is `k/N`.",
          f"- No interval and no test is computed from fewer than {MIN_N} values: such a cell shows `–` "
          "(with its n).",
          "- **success** carries a 95 % interval. Where the episodes are independent (one world and its "
          "trials, or one family whose worlds each ran once) it is the Wilson score interval "
          "(`scipy.stats.binomtest(k, n).proportion_ci(method=\"wilson\")`): with N = 5 even 5/5 only says "
          "the rate is above 57 %. Otherwise (pooled rows, worlds with several trials) it is a stratified "
          f"bootstrap (ᵇ; `scipy.stats.bootstrap`, percentile, {BOOTSTRAP_SAMPLES} resamples, seed "
          f"{BOOTSTRAP_SEED}): within each family the worlds are resampled with replacement, each with all "
          "its trials, and a family of one world resamples its trials; the rate is then over the resampled "
          "episodes. When every episode of the row succeeded (or none did) that bootstrap is a single point, "
          "so the interval is Wilson's on the worlds instead (ʷ).",
          "- **time to goal** includes the take-off (≈ 1.2 s: the climb to the cruise altitude before the "
          "planner starts flying) and is a median over the successful episodes only (their number is "
          "**ok**), because a failed episode has no time to goal; its 95 % interval is the same bootstrap "
          "(over episodes where they are independent, else stratified over worlds; resamples without a "
          "success are left out). **path/opt** and **effort** are medians over the successful episodes too. "
          "**path/opt** is the flown horizontal path over the shortest collision-free path (inflated by the "
          "quad's radius); it can be slightly below 1 because an episode ends within the goal tolerance.",
          "- **clearance** is the median over all episodes (n in brackets) of the episode's smallest signed "
          "distance to any obstacle surface, in m; negative means penetration (a collision).",
          "- **tick p95** is the median over episodes of each episode's 95th-percentile planner wall time "
          "per tick, in ms: it depends on the machine, unlike everything else here.",
          f"- **Paired vs {md(reference)}**: the same (scenario, seed{', condition' if multi else ''}) run by "
          f"both planners. `+` counts pairs where only the planner succeeded, `−` where only {md(reference)} "
          "did. The tests are over independent **units**: the worlds (a family of one world: its trials). Per "
          f"unit, the planner's success rate minus {md(reference)}'s over its pairs; **units +/−** counts the "
          "units in favour of either side, and **p** is the exact two-sided sign test on them (`binomtest`; "
          "with one pair per unit this is the exact McNemar test). **Δt** is the median over units of each "
          f"unit's median time difference where both succeeded (planner minus {md(reference)}; negative = "
          "faster), over **Δt units**; **Wilcoxon p** is the signed-rank test on those per-unit differences. "
          "The headline's last column is the same sign test over its worlds. p-values are not corrected for "
          "the many comparisons."]
    if curves:
        L.append("- **Degradation**: the conditions that differ from each other in one key alone, against that "
                 "key's value; `oracle` (or any condition leaving the key alone) stands at the key's default, "
                 "which for `sensing.range` is ∞ (unlimited), drawn at the right end apart from the finite "
                 "ranges. Each point is one planner under one condition, pooled like the headline, over the "
                 "(scenario, seed) pairs the planner ran under every condition of the curve; its success "
                 "interval is the one the tables use (Wilson, or the bootstrap over worlds ᵇ/ʷ), and the "
                 "median time is over the successful episodes (ok).")
    return L + [""]


def _degradation_lines(records: list[dict], groups: list[dict], planners: list[str]) -> list[str]:
    L = ["## Degradation", ""]
    if not groups:
        return []
    L.append("One table per key along which these conditions differ from each other and in nothing else "
             "(`plots/<name>.png`, the success rate and the median time against the key's value, one line "
             "per planner).")
    for g in groups:
        data = degradation_cells(records, g)
        base = f"the other keys as in `{changes_text(g['base'])}`" if g["base"] else "the other keys as in oracle"
        L += ["", f"### `{g['key']}` ({base}): `plots/{g['name']}.png`", ""]
        note = (" Some planners ran some (scenario, seed) pairs under only some of these conditions: each "
                "planner's points are over the pairs it ran under all of them.") if data["restricted"] else ""
        L.append(f"Pooled over {data['pool']}.{note} Cells: success k/N [95 % CI]; below, the median time to "
                 "goal of the successful episodes (ok).")
        cols = [f"{format_condition_value(v)} (`{md(c)}`)" for v, c in g["points"]]
        L += ["", "| planner | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
        shown = [p for p in planners if any((p, c) in data["cells"] for _, c in g["points"])]
        for p in shown:
            cells = [data["cells"].get((p, c)) for _, c in g["points"]]
            L.append(f"| {md(p)} | " + " | ".join(_success_cell(s) if s else "–" for s in cells) + " |")
        L += ["", "| planner, time to goal s: median [95 % CI] (ok) | " + " | ".join(cols) + " |",
              "|---|" + "---|" * len(cols)]
        for p in shown:
            cells = [data["cells"].get((p, c)) for _, c in g["points"]]
            L.append(f"| {md(p)} | " + " | ".join(f"{_time_cell(s)} ({s['time'][1]})" if s else "–" for s in cells)
                     + " |")
        if data["vs_base"]:
            base = data["base"]
            L += ["", f"Paired with the same planner under `{md(base)}` (same scenario and seed): worlds in favour "
                  f"of the condition / of `{md(base)}`, and the sign test's p over them.", "",
                  f"| planner, vs `{md(base)}`: units +/− (p) | " + " | ".join(cols) + " |",
                  "|---|" + "---|" * len(cols)]
            for p in shown:
                cells = []
                for _, c in g["points"]:
                    v = data["vs_base"].get((p, c))
                    cells.append("reference" if c == base else
                                 f"{v['units_better']}/{v['units_worse']} ({_p(v['mcnemar_p'])})" if v else "–")
                L.append(f"| {md(p)} | " + " | ".join(cells) + " |")
    return L + [""]


def summary_markdown(records: list[dict], run: dict | None = None, reference: str = REFERENCE_PLANNER,
                     stats: dict | None = None, three_d: set | frozenset = frozenset()) -> str:
    """summary.md: the headline (pooled over the generated families), how to read it, outcomes,
    performance, paired comparisons, errors. With several conditions: the conditions, a headline row per
    planner across them, the degradation tables, then one section per condition with its own headline,
    outcomes, performance and paired comparisons. `stats`: `aggregate(records)`, if already made.
    `three_d`: the families of 3-D worlds (`three_d_families`), which get the section "Flight in 3-D"."""
    stats = aggregate(records) if stats is None else stats
    pairs = paired(records, reference)
    planners = _ordered_planners(r["planner"] for r in records)
    table = condition_table(records, run)
    groups_by_cond = by_condition(records, run)
    multi = len(table) > 1
    curves = degradation_groups(table) if multi else []
    L = ["# Benchmark summary", ""]
    if run:
        git = run.get("git") or {}
        commit = (git.get("commit") or "unknown")[:12] + (" (with local changes)" if git.get("dirty") else "")
        L.append(f"{design_line(records)}; run {run.get('start', '?')}, "
                 f"{_f(run.get('duration_s'), '.0f', ' s')} wall on {run.get('workers', '?')} workers; "
                 f"quadplan {(run.get('versions') or {}).get('quadplan', '?')}, commit {commit}. "
                 "Configuration and versions: run.json.")
    else:
        L.append(f"{design_line(records)}.")
    if not multi:
        cond = next(iter(table), ORACLE)
        if cond != ORACLE:
            changed = md(changes_text(condition_changes(table[cond])))
            L += ["", f"Every episode ran under the condition `{md(cond)}` ({changed})."]
        L += _headline_lines(records, cond, stats, pairs, reference, "##")
        L += ["", *_how_to_read(reference, False, False)]
        L += _detail_lines(records, cond, stats, pairs, reference, "##", three_d)
    else:
        L += ["", "## Conditions", "",
              "| condition | keys changed from oracle | episodes | planners |", "|---|---|---:|---:|"]
        for c, recs in groups_by_cond.items():
            L.append(f"| `{md(c)}` | {md(changes_text(condition_changes(table[c])))} | {len(recs)} | "
                     f"{len({r['planner'] for r in recs})} |")
        L += ["", "## Headline across conditions", "",
              "Success [95 % CI] per planner and condition, pooled as in each condition's headline (the generated "
              "families when the condition ran any, else every scenario it ran); each condition's section below "
              "has the rest.", "",
              "| planner | " + " | ".join(f"`{md(c)}`" for c in table) + " |", "|---|" + "---|" * len(table)]
        for p in planners:
            cells = []
            for c, recs in groups_by_cond.items():
                s = stats.get((c, _head_key(recs), p))
                cells.append(_success_cell(s) if s else "–")
            L.append(f"| {md(p)} | " + " | ".join(cells) + " |")
        L += ["", *_how_to_read(reference, True, bool(curves))]
        L += _degradation_lines(records, curves, planners)
        for c, recs in groups_by_cond.items():
            L += [f"## Condition `{md(c)}`", "", f"{design_line(recs)}; keys changed from oracle: "
                  f"{md(changes_text(condition_changes(table[c])))}."]
            L += _headline_lines(recs, c, stats, pairs, reference, "###")
            L += [""] + _detail_lines(recs, c, stats, pairs, reference, "###", three_d) + [""]

    errors = [r for r in records if r["status"] == "error"]
    if errors:
        L += ["", "## Errors", "", f"{len(errors)} episodes ended in `error` (the first {ERRORS_SHOWN}, each message "
              f"cut at {ERROR_CHARS} characters; the whole message is in episodes.jsonl):", ""]
        for r in errors[:ERRORS_SHOWN]:
            where = f" / {condition_of(r)}" if multi else ""
            L.append(f"- {r['scenario']} / {r['planner']} / seed {r['seed']}{where}: `{error_text(r.get('error'))}`")
    per = " and condition" if multi else ""
    L += ["", "## Figures", "",
          f"- `plots/success_rate.png`: success rate per planner and family{per} with the 95 % intervals above.",
          f"- `plots/time_to_goal.png`: time to goal of the successful episodes, per planner and family{per} (box "
          "plots where a cell has at least 5, the points themselves otherwise).",
          "- `plots/trajectory_<scenario>.png`: every planner's track over the static FCD cell map "
          "(x = first contact, square = where a `stuck` track ended, diamond = a `timeout`; dashed = one "
          "period of each moving obstacle's track)"
          + ("; one figure per scenario and condition, `trajectory_<scenario>__<condition>.png` for a condition "
             "other than oracle." if len(table) > 1 or next(iter(table), ORACLE) != ORACLE else ".")]
    if any(three_d):
        L.append("- A 3-D world's trajectory figure has a side view beside the top view: the altitude against the "
                 "distance along the start–goal line, with the obstacles as they cut that line's vertical plane "
                 "(hatched in the top view: obstacles in the air).")
    if difficulty_keys(records):
        L.append("- `plots/success_vs_difficulty.png`: success rate per planner against each difficulty figure of "
                 "the worlds (episodes.csv's `difficulty_*` columns), the worlds binned by its value.")
    if curves:
        L.append("- `plots/degradation_<key>.png`: per planner, the success rate (band: its 95 % interval) and the "
                 "median time to goal (bars: 95 % interval) against the key's value, as in the Degradation tables; "
                 "a non-finite default (∞ range) is a separate hollow marker at the right end.")
    L.append("")
    return "\n".join(L)
