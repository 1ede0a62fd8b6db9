"""A sweep's tables, statistics and figures, from its `episodes.jsonl` alone.

`generate(DIR)` writes `episodes.csv`, `episodes.parquet`, `summary.md` and `plots/*.png`; `quadplan
bench` calls it at the end of a sweep, and `python -m quadplan.report DIR` reruns it on any sweep
directory (after a resume, or after changing this file).

The statistics are chosen for small samples of binary and skewed outcomes, and each comes from scipy:
- success rates with Wilson score intervals (`binomtest(k, n).proportion_ci(method="wilson")`; sane at
  0 % and 100 %, unlike the normal interval) where the episodes are independent;
- medians with percentile-bootstrap intervals (`scipy.stats.bootstrap`) from a fixed seed (times to goal
  are skewed, and the same episodes must give the same summary);
- pooled rows respect what is independent: the gust trials (seeds) of one world are not independent
  worlds, so rates and medians pooled over several worlds get a stratified bootstrap over worlds (strata:
  the families; a world resampled with all its trials; `resampling_units`), as `rliable` does for
  benchmark aggregates;
- paired comparisons with a reference planner over the same (scenario, seed, condition) episodes, tested
  over the independent units (worlds): the exact sign test on the worlds that favour either side
  (`binomtest`; the exact McNemar test when each world is one pair) and the Wilcoxon signed-rank test on
  the per-world time differences where both succeed. Pairing removes the world-to-world variance that
  dominates unpaired comparisons.
No interval and no test is computed from fewer than MIN_N (3) values; every rate and median is printed
with the number it is computed from. The headline pools the generated families (`quadplan.families`).

Conditions (`quadplan.conditions`): an episode is (scenario, planner, seed, condition), a line without a
condition is `oracle`. The labels come from the records, and their keys from each record's `conditions`
dict (authoritative) over `parse_condition(label)`. Every table is computed within one condition (with
several, summary.md has one section per condition); across the conditions that differ from each other
in exactly one key, the degradation tables and `plots/degradation_<key>.png` put each planner's success
rate and median time against that key's value (`degradation_groups`). A non-finite default (the
unlimited `sensing.range` of `oracle`) is drawn at the right end, apart from the finite values.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import hashlib
import io
import json
import math
import os
import re
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "disable")

REFERENCE_PLANNER = "fcdapf"


class ReportError(ValueError):
    """Bad report input (one line)."""


CONFIDENCE = 0.95
BOOTSTRAP_SAMPLES = 4000
BOOTSTRAP_SEED = 0

SPEC_COLUMNS = [
    "scenario", "planner", "seed", "family", "condition", "status", "time_to_goal", "sim_time", "path_length",
    "optimal_length", "min_clearance", "min_clearance_static", "min_clearance_dynamic", "collisions",
    "first_collision_time", "first_collision_x", "first_collision_y", "first_collision_obstacle",
    "planner_tick_mean_ms", "planner_tick_p95_ms", "control_effort", "wall_time", "real_time_factor", "error",
]
"""The CSV/parquet columns for SPEC §4, in this order; extra record keys follow, flattened with `_`."""

INT_COLUMNS = {"seed", "collisions", "planner_ticks"}
STR_COLUMNS = {"scenario", "planner", "family", "condition", "status", "first_collision_obstacle", "error", "message",
               "trajectory"}
STATUSES = ("success", "collision", "timeout", "stuck", "diverged", "error")


# ------------------------------------------------------------------------------------------- statistics

MIN_N = 3
"""No interval and no test on fewer values than this: the cell prints `–` and its n."""


def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials (no continuity correction), from
    `scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`; NaNs for n = 0."""
    from scipy.stats import binomtest

    if n <= 0:
        return (math.nan, math.nan)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts b and c: under the null each
    discordant pair goes either way with probability 1/2, so it is `binomtest(b, b + c, 0.5)`; 1 when
    there is no discordant pair. (The same test on worlds that favour either side is the sign test.)"""
    from scipy.stats import binomtest

    if b + c == 0:
        return 1.0
    return float(binomtest(int(b), int(b + c), 0.5).pvalue)


def bootstrap_median_ci(values, confidence: float = CONFIDENCE, samples: int = BOOTSTRAP_SAMPLES,
                        seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile-bootstrap interval of the median (`scipy.stats.bootstrap`, method "percentile", a
    seeded generator: the same values give the same interval). NaNs if empty; the value itself for one."""
    from scipy.stats import bootstrap

    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if len(x) == 0:
        return (math.nan, math.nan)
    if len(x) == 1:
        return (float(x[0]), float(x[0]))
    res = bootstrap((x,), np.median, confidence_level=confidence, n_resamples=samples, method="percentile",
                    rng=np.random.default_rng(seed), vectorized=True)
    return (float(res.confidence_interval.low), float(res.confidence_interval.high))


def resampling_units(recs: list[dict]) -> list[list[list[dict]]]:
    """The independent units of a set of episodes, by stratum, for the stratified bootstrap and the
    tests pooled by world. Strata are the families; within a family the unit is the world (scenario),
    with all its trials together, since the gust trials of one world are not independent worlds. A
    family of a single world (a built-in or file scenario) has nothing but its trials to resample: there
    each trial is a unit. The report calls this on one condition's episodes at a time; given several
    conditions, a world's episodes under all of them stay one unit (they are not independent worlds)."""
    fams: dict[str, dict[str, list]] = {}
    for r in recs:
        fams.setdefault(r["family"], {}).setdefault(r["scenario"], []).append(r)
    strata = []
    for fam in sorted(fams, key=natural_key):
        worlds = fams[fam]
        if len(worlds) == 1:
            strata.append([[r] for r in next(iter(worlds.values()))])
        else:
            strata.append([worlds[w] for w in sorted(worlds, key=natural_key)])
    return strata


def stratified_bootstrap_ci(strata: list[list], statistic, confidence: float = CONFIDENCE,
                            samples: int = BOOTSTRAP_SAMPLES, seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile interval of a statistic from a bootstrap that resamples the units of every stratum
    with replacement within that stratum (the stratified bootstrap `rliable` uses for benchmark
    aggregates), drawn by `scipy.stats.bootstrap` on the units' indices, one sample per stratum. A
    stratum of one unit is held fixed.

    `statistic(weights)` gets, for a batch of resamples, how often each unit (in the order of
    `[u for s in strata for u in s]`) was drawn, shape (B, U), and returns shape (B,); it may return NaN
    (e.g. a median time of a resample without a success): such resamples are left out. NaNs when no
    stratum has two units."""
    from scipy.stats import bootstrap

    sizes = [len(s) for s in strata]
    offsets = np.concatenate([[0], np.cumsum(sizes)])[:-1].astype(int)
    n_units = int(sum(sizes))
    varying = [j for j, n in enumerate(sizes) if n >= 2]
    if not varying:
        return (math.nan, math.nan)
    base = np.zeros(n_units)
    for j, n in enumerate(sizes):
        if n == 1:
            base[offsets[j]] = 1.0

    def stat(*idx, axis=-1):
        idx = [np.asarray(ix) for ix in idx]
        batch = idx[0].shape[:-1]
        w = np.broadcast_to(base, (*batch, n_units)).reshape(-1, n_units).copy()
        b = w.shape[0]
        for j, ix in zip(varying, idx, strict=True):
            # How often each unit of stratum j was drawn in each resample: one bincount over
            # (resample, unit) pairs, the same integer counts np.add.at gives, far faster.
            flat = ix.reshape(b, -1).astype(int) + sizes[j] * np.arange(b)[:, None]
            w[:, offsets[j]:offsets[j] + sizes[j]] += np.bincount(flat.ravel(), minlength=b * sizes[j]).reshape(
                b, sizes[j])
        return np.asarray(statistic(w), dtype=float).reshape(batch)

    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a degenerate (constant) distribution is a fine answer here
        res = bootstrap(tuple(np.arange(sizes[j]) for j in varying), stat, confidence_level=confidence,
                        n_resamples=samples, method="percentile", rng=np.random.default_rng(seed),
                        vectorized=True)
    dist = np.asarray(res.bootstrap_distribution, dtype=float)
    dist = dist[np.isfinite(dist)]
    if len(dist) == 0:
        return (math.nan, math.nan)
    alpha = (1 - confidence) / 2
    lo, hi = np.quantile(dist, [alpha, 1 - alpha])
    return (float(lo), float(hi))


def weighted_median(values, weights) -> np.ndarray:
    """The median of each row's multiset in which values[i] occurs weights[:, i] times (integer
    weights): what `np.median` of the repeated values gives, for every row at once; NaN for an empty row."""
    v = np.asarray(values, dtype=float)
    w = np.atleast_2d(np.asarray(weights, dtype=float))
    if v.size == 0:
        return np.full(w.shape[0], math.nan)
    order = np.argsort(v, kind="stable")
    v, w = v[order], w[:, order]
    cum = np.cumsum(w, axis=1)
    total = cum[:, -1]
    out = np.full(w.shape[0], math.nan)
    ok = total > 0
    lo_pos, hi_pos = (total[ok] - 1) // 2, total[ok] // 2
    c = cum[ok]
    lo = (c <= lo_pos[:, None]).sum(axis=1)  # the first sorted value whose cumulative count passes the position
    hi = (c <= hi_pos[:, None]).sum(axis=1)
    out[ok] = (v[lo] + v[hi]) / 2
    return out


def wilcoxon_paired(a, b) -> tuple[int, float, float]:
    """(n, median of a − b, two-sided Wilcoxon signed-rank p); p is NaN when it is undefined (no pairs,
    or every difference zero)."""
    from scipy.stats import wilcoxon

    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d = d[np.isfinite(d)]
    if len(d) == 0:
        return (0, math.nan, math.nan)
    med = float(np.median(d))
    if not np.any(d != 0):
        return (len(d), med, math.nan)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns on ties / small n and then uses a normal approx.
        p = float(wilcoxon(d).pvalue)
    return (len(d), med, p)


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


_NUM = re.compile(r"(\d+)")


def natural_key(text: str):
    """`crossing:2` before `crossing:10`."""
    return [int(t) if t.isdigit() else t for t in _NUM.split(str(text))]


def load_records(out: str | Path) -> list[dict]:
    """Every complete episode of a sweep directory, sorted by (scenario, planner, seed, condition); a
    line written before conditions existed gets `condition = "oracle"` (`episodelog.record_key`)."""
    from quadplan.episodelog import read_episodes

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
"""The condition of a line written before conditions existed (`quadplan.episodelog.record_key`)."""

_UNKNOWN = ""
"""The key under which a condition whose keys cannot be known (a label that does not parse here and
no `conditions` dict in its records) stands alone: it is in no degradation curve."""


def condition_of(rec: dict) -> str:
    """An episode's condition label; `oracle` for a line without one."""
    return rec.get("condition") or ORACLE


@functools.lru_cache(maxsize=256)
def _parsed_condition(label: str) -> tuple:
    try:
        from quadplan.conditions import parse_condition

        return tuple(parse_condition(label).values)
    except Exception:  # a label from a newer quadplan, or the module missing: the records must say
        return ()


def _defaults() -> dict:
    try:
        from quadplan.conditions import DEFAULTS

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


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(text)).strip("._") or "x"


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
            name += "__" + _slug(",".join(f"{k}={format_condition_value(v)}" for k, v in sorted(base.items())))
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
    """The names of the generated families (`FAMILY:SEED` scenarios), from quadplan.families."""
    try:
        from quadplan.families import FAMILIES

        return set(FAMILIES)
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
    }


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


def _detail_lines(recs, cond, stats, pairs, reference, h) -> list[str]:
    """Outcomes, performance and paired comparisons of one condition's episodes."""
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
                     stats: dict | None = None) -> str:
    """summary.md: the headline (pooled over the generated families), how to read it, outcomes,
    performance, paired comparisons, errors. With several conditions: the conditions, a headline row per
    planner across them, the degradation tables, then one section per condition with its own headline,
    outcomes, performance and paired comparisons. `stats`: `aggregate(records)`, if already made."""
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
        L += _detail_lines(records, cond, stats, pairs, reference, "##")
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
            L += [""] + _detail_lines(recs, c, stats, pairs, reference, "###") + [""]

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
    if curves:
        L.append("- `plots/degradation_<key>.png`: per planner, the success rate (band: its 95 % interval) and the "
                 "median time to goal (bars: 95 % interval) against the key's value, as in the Degradation tables; "
                 "a non-finite default (∞ range) is a separate hollow marker at the right end.")
    L.append("")
    return "\n".join(L)


# ----------------------------------------------------------------------------------------- figures

def _colours(planners: list[str]) -> dict[str, tuple]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if len(planners) <= 10 else "tab20"]
    return {p: cmap(i % cmap.N) for i, p in enumerate(planners)}


def _grid(n: int, ncols_max: int = 4):
    ncols = min(ncols_max, max(1, n))
    return ncols, math.ceil(n / ncols)


def plot_label(planner: str, width: int = 22) -> str:
    """A planner label for a figure: a variant `NAME[k=v,...]` broken after its name and between its
    parameters when it is long, so that tick labels and legends stay readable."""
    name, bracket, params = planner.partition("[")
    if not bracket or len(planner) <= width:
        return planner
    lines, line = [name], "["
    for i, item in enumerate(params.removesuffix("]").split(",")):
        piece = item + ("," if i < params.count(",") else "]")
        if len(line) + len(piece) > width and line != "[":
            lines.append(line)
            line = " "
        line += piece
    lines.append(line)
    return "\n".join(lines)


def _family_panels(plt, records, stats=None, **subplots):
    """The shared layout of the per-family figures: one panel per family (and one for the generated
    families pooled, when there are several), one row per planner; with several conditions, one row of
    panels per condition (a family in the same column throughout). Returns the statistics, planners,
    [(ax, (condition, family))] of the panels with data, the colours, the figure and every axis.
    `stats`: `aggregate(records)`, if already made."""
    stats = aggregate(records) if stats is None else stats
    planners = _ordered_planners(r["planner"] for r in records)
    conds = list(condition_table(records))
    fams = _families(records)
    gen_fams = [f for f in fams if f in generated_families()]
    if len(gen_fams) >= 2:
        fams = [*fams, "generated"]
    if len(conds) > 1:
        ncols, nrows = len(fams), len(conds)
    else:
        ncols, nrows = _grid(len(fams))
    lines = max((plot_label(p).count("\n") + 1 for p in planners), default=1)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols + 1.2 + 0.4 * (lines > 1),
                                                    (0.32 + 0.2 * (lines - 1)) * len(planners) * nrows + 1.4 * nrows),
                             squeeze=False, **subplots)
    cells = [(c, f) for c in conds for f in fams]
    panels = [(ax, cf) for ax, cf in zip(axes.flat, cells, strict=False)
              if any((cf[0], cf[1], p) in stats for p in planners)]
    used = {id(ax) for ax, _ in panels}
    for ax in axes.flat:
        ax.set_visible(id(ax) in used)
    return stats, planners, panels, _colours(planners), fig, axes, len(conds) > 1


def _panel_title(fam: str, cond: str | None = None) -> str:
    title = "generated families, pooled" if fam == "generated" else fam
    return title if cond is None else f"{title}\n{cond}"


def plot_success(records, path: Path, stats: dict | None = None) -> None:
    """Small multiples, one panel per family: success rate per planner with its 95 % interval (none
    where the cell has fewer than MIN_N units)."""
    import matplotlib.pyplot as plt

    stats, planners, panels, colours, fig, axes, multi = _family_panels(plt, records, stats, sharex=True)
    for ax, (cond, fam) in panels:
        ys, rates, errs, cols, labels = [], [], [[], []], [], []
        for i, p in enumerate(planners):
            s = stats.get((cond, fam, p))
            if s is None:
                continue
            rate = s["success"] / s["n"]
            lo, hi = s["success_ci"]
            ys.append(i)
            rates.append(100 * rate)
            ok_ci = math.isfinite(lo)
            errs[0].append(100 * max(0.0, rate - lo) if ok_ci else 0.0)  # rounding: a hair past the rate
            errs[1].append(100 * max(0.0, hi - rate) if ok_ci else 0.0)
            cols.append(colours[p])
            labels.append(f"{s['success']}/{s['n']}" + ("" if ok_ci else " (no CI)"))
        ax.barh(ys, rates, color=cols, height=0.7, xerr=errs, error_kw={"ecolor": "black", "capsize": 2, "lw": 1})
        for y, lab in zip(ys, labels, strict=True):
            ax.text(103, y, lab, va="center", fontsize=7)
        ax.set_yticks(range(len(planners)), [plot_label(p) for p in planners], fontsize=8)
        ax.set_ylim(len(planners) - 0.5, -0.5)
        ax.set_xlim(0, 125)
        ax.set_xticks([0, 25, 50, 75, 100])
        ax.grid(axis="x", alpha=0.3)
        ax.set_title(_panel_title(fam, cond if multi else None), fontsize=10)
    for col in axes.T:  # the lowest panel of each column carries the shared axis's ticks and label
        shown = [ax for ax in col if ax.get_visible()]
        if shown:
            shown[-1].tick_params(labelbottom=True)
            shown[-1].set_xlabel("success rate [%]")
    per = " and condition" if multi else ""
    fig.suptitle(f"Success rate per planner and scenario family{per}\n(bars: 95 % interval as in summary.md; k/N at "
                 "right)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


BOX_MIN_N = 5
"""A time-to-goal cell gets a box plot from this many values on; below, its points are drawn."""


def plot_times(records, path: Path, stats: dict | None = None) -> None:
    """Time to goal over successful episodes, one panel per family: a box plot where a cell has at least
    BOX_MIN_N values, the values themselves as points otherwise."""
    import matplotlib.pyplot as plt

    stats, planners, panels, colours, fig, axes, multi = _family_panels(plt, records, stats)
    for ax, (cond, fam) in panels:
        data, pos, cols = [], [], []
        for i, p in enumerate(planners):
            s = stats.get((cond, fam, p))
            if s is None or not s["times"]:
                if s is not None:
                    ax.text(0.02, i, "no success", va="center", fontsize=7, color="grey",
                            transform=ax.get_yaxis_transform())
                continue
            d = s["times"]
            if len(d) >= BOX_MIN_N:
                data.append(d)
                pos.append(i)
                cols.append(colours[p])
            else:
                ax.plot(d, [i] * len(d), ls="none", marker="o", ms=5, mfc=colours[p], mec="black", mew=0.6,
                        zorder=3)
            ax.text(1.0, i, f" n={len(d)}", va="center", fontsize=7, transform=ax.get_yaxis_transform())
        if data:
            bp = ax.boxplot(data, positions=pos, orientation="horizontal", widths=0.6, patch_artist=True,
                            flierprops={"markersize": 3}, medianprops={"color": "black", "lw": 1.5})
            for patch, c in zip(bp["boxes"], cols, strict=True):
                patch.set_facecolor(c)
                patch.set_alpha(0.7)
        ax.set_yticks(range(len(planners)), [plot_label(p) for p in planners], fontsize=8)
        ax.set_ylim(len(planners) - 0.5, -0.5)
        ax.grid(axis="x", alpha=0.3)
        ax.set_title(_panel_title(fam, cond if multi else None), fontsize=10)
        ax.set_xlabel("time to goal [s], take-off included")
    fig.suptitle(f"Time to goal of the successful episodes\n(box: quartiles, whiskers 1.5 IQR, where n ≥ "
                 f"{BOX_MIN_N}; the points otherwise)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _key_unit(key: str) -> str:
    """`m` for sensing.range, from the key's declared help (`m: ...`); '' when it declares none."""
    try:
        from quadplan.conditions import KEYS

        help_text = next(p.help for p in KEYS if p.name == key)
    except Exception:
        return ""
    head, sep, _ = help_text.partition(":")
    head = head.rpartition("]")[2].strip()  # "[x, y] m/s" -> "m/s"
    return head if sep and len(head) <= 12 else ""


def _degradation_x(points: list) -> tuple[dict, dict, set]:
    """x position and tick text of each point's label, and the labels drawn apart: numbers on a linear
    axis, a non-finite value (the unlimited range) at the right end, a span beyond the largest finite
    one; anything else (true/false, wind vectors) at 0, 1, 2, ... in order."""
    values = [v for v, _ in points]
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    finite = [float(v) for v in values if numeric and math.isfinite(v)]
    x_of, text_of, apart = {}, {}, set()
    if numeric and finite:
        lo, hi = min(finite), max(finite)
        span = (hi - lo) or max(abs(hi), 1.0)
        for v, label in points:
            if math.isfinite(v):
                x_of[label] = float(v)
            else:
                x_of[label] = hi + 0.4 * span if v > 0 else lo - 0.4 * span
                apart.add(label)
    else:
        for i, (_, label) in enumerate(points):
            x_of[label] = float(i)
    for v, label in points:
        text = format_condition_value(v)
        text_of[label] = f"{text}\n{label}" if len(label) <= 16 else text
    return x_of, text_of, apart


def plot_degradation(records: list[dict], group: dict, path: Path, colours: dict) -> None:
    """Success rate (band: its 95 % interval) and median time to goal (bars: 95 % interval) against a
    condition key's value, one line per planner. A non-finite default (sensing.range = ∞, `oracle`) is a
    hollow marker at the right end, joined by a dotted segment: it is not on the axis's scale."""
    import matplotlib.pyplot as plt

    data = degradation_cells(records, group)
    points = group["points"]
    x_of, text_of, apart = _degradation_x(points)
    values = [v for v, _ in points]
    categorical = not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    planners = [p for p in _ordered_planners(p for p, _ in data["cells"])]
    xs_all = sorted(x_of.values())
    width = (xs_all[-1] - xs_all[0]) or 1.0
    fig, (ax_s, ax_t) = plt.subplots(1, 2, figsize=(11.5, 4.6))
    for i, p in enumerate(planners):
        dodge = 0.012 * width * (i - (len(planners) - 1) / 2)
        pts = [(x_of[c], c, data["cells"][(p, c)]) for _, c in points if (p, c) in data["cells"]]
        ns = sorted({s["n"] for _, _, s in pts})
        n_text = f"N = {ns[0]}" if len(ns) == 1 else f"N = {ns[0]}–{ns[-1]}"
        colour = colours.get(p, "black")
        for ax, which in ((ax_s, "success"), (ax_t, "time")):
            rows = []
            for x, c, s in pts:
                if which == "success":
                    y = 100 * s["success"] / s["n"]
                    lo, hi = (100 * v for v in s["success_ci"])
                else:
                    y, nt = s["time"]
                    if not nt:
                        continue
                    lo, hi = s["time_ci"]
                rows.append((x + dodge, c, y, lo, hi))
            if not rows:
                continue
            main = [r for r in rows if r[1] not in apart]
            side = [r for r in rows if r[1] in apart]
            label = f"{plot_label(p, 30)} ({n_text} per point)" if which == "success" else None
            if main:
                mx, _, my, mlo, mhi = (np.array(v, dtype=object) for v in zip(*main, strict=True))
                mx, my = mx.astype(float), my.astype(float)
                mlo, mhi = mlo.astype(float), mhi.astype(float)
                # Categories (true/false, wind vectors) are joined faintly: there is nothing in between.
                ax.plot(mx, my, "--o" if categorical else "-o", color=colour, ms=5, lw=0.9 if categorical else 1.6,
                        label=label, zorder=3)
                label = None
                if which == "success":
                    ax.fill_between(mx, mlo, mhi, color=colour, alpha=0.13, lw=0, zorder=1)
                else:
                    ok = np.isfinite(mlo)
                    ax.errorbar(mx[ok], my[ok], yerr=[my[ok] - mlo[ok], mhi[ok] - my[ok]], fmt="none",
                                ecolor=colour, capsize=3, lw=1, zorder=2)
            for x, _, y, lo, hi in side:
                if main:
                    near = min(main, key=lambda r: abs(r[0] - x))
                    ax.plot([near[0], x], [near[2], y], ls=":", color=colour, lw=1.2, zorder=2)
                ax.plot([x], [y], marker="o", mfc="white", mec=colour, mew=1.8, ms=7, ls="none", label=label,
                        zorder=4)
                label = None
                if math.isfinite(lo):
                    ax.errorbar([x], [y], yerr=[[max(0.0, y - lo)], [max(0.0, hi - y)]], fmt="none", ecolor=colour,
                                capsize=3, lw=1, zorder=2)
    unit = _key_unit(group["key"])
    for ax in (ax_s, ax_t):
        ax.set_xticks([x_of[c] for _, c in points], [text_of[c] for _, c in points], fontsize=8)
        ax.set_xlabel(f"{group['key']}" + (f" [{unit}]" if unit else ""))
        ax.grid(alpha=0.3)
        if apart:
            edge = min(x_of[c] for c in apart)
            finite_x = [x for c, x in x_of.items() if c not in apart]
            if finite_x:
                ax.axvline((edge + max(finite_x)) / 2, color="grey", lw=0.8, ls=(0, (2, 3)), zorder=0)
    ax_s.set_ylim(-3, 103)
    ax_s.set_ylabel("success rate [%]")
    ax_s.set_title("success rate (band / bars: 95 % interval)", fontsize=10)
    ax_t.set_ylabel("time to goal [s], median of the successes")
    ax_t.set_title("median time to goal (bars: 95 % bootstrap interval)", fontsize=10)
    base = changes_text(group["base"]) if group["base"] else "oracle"
    fig.suptitle(f"Degradation along {group['key']} (other keys as in {base}); pooled over {data['pool']}"
                 + ("\nhollow marker, right of the dotted line: the unlimited default, off the axis's scale"
                    if apart else ""), fontsize=10)
    handles, labels = ax_s.get_legend_handles_labels()
    ncol = 1 if len(planners) > 6 or any("\n" in lab for lab in labels) and len(planners) > 3 else min(3, len(planners))
    fig.legend(handles, labels, loc="lower center", ncol=max(ncol, 1), fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    rows = math.ceil(len(planners) / max(ncol, 1))
    lines_per = max((lab.count("\n") + 1 for lab in labels), default=1)
    bottom = min(0.5, 0.03 + 0.045 * rows * lines_per)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def load_world(out: Path, ref: str):
    """The scenario a sweep ran: its saved TOML first (the results are self-contained), else the reference."""
    from quadplan.episodelog import SCENARIOS, scenario_file_name
    from quadplan.scenario import load_scenario, load_scenario_file

    saved = Path(out) / SCENARIOS / scenario_file_name(ref)
    with contextlib.suppress(Exception):
        if saved.exists():
            return load_scenario_file(saved, source=ref)
    with contextlib.suppress(Exception):
        return load_scenario(ref)
    return None


def static_cell_map(scenario):
    """The FCD weight map of the static obstacles (the background planners like FCD see), or None when
    quadplan.planners.cells is missing or its interface changed."""
    try:
        from quadplan.airframe import QUAD_RADIUS
        from quadplan.planners.base import ObstacleState
        from quadplan.planners.cells import CLIP, CellGrid, CellMap

        statics = [ObstacleState(name=o.name, shape=o.shape, position=np.asarray(o.position, dtype=float),
                                 velocity=np.zeros(2), radius=o.radius,
                                 half_size=(o.size[0] / 2, o.size[1] / 2), yaw=o.yaw, height=o.height)
                   for o in scenario.static_obstacles]
        grid = CellGrid(tuple(scenario.arena))
        values = np.asarray(CellMap.fcd(grid, scenario.goal, statics, quad_radius=QUAD_RADIUS).array(), dtype=float)
        nx, ny = grid.shape
        return values, (0.0, nx * grid.cell, 0.0, ny * grid.cell), float(CLIP)
    except Exception:
        return None


def _footprint_patch(ax, o, position=None, inflate: float = 0.0, **kw):
    """An obstacle's footprint in data coordinates; a box grown by `inflate` gets rounded corners."""
    from matplotlib.patches import Circle, FancyBboxPatch, Rectangle
    from matplotlib.transforms import Affine2D

    x, y = position if position is not None else o.position
    if o.shape == "cylinder":
        return Circle((x, y), o.radius + inflate, **kw)
    w, h = o.size
    if inflate > 0:
        patch = FancyBboxPatch((x - w / 2, y - h / 2), w, h, boxstyle=f"round,pad={inflate}", **kw)
    else:
        patch = Rectangle((x - w / 2, y - h / 2), w, h, **kw)
    patch.set_transform(Affine2D().rotate_around(x, y, o.yaw) + ax.transData)
    return patch


def plot_trajectories(out: Path, ref: str, recs: list[dict], path: Path, colours: dict,
                      condition: str | None = None) -> None:
    """Every planner's tracks in one scenario (under one condition: `generate` gives each condition its
    own figure) over its static cell map; `condition` goes into the title."""
    import matplotlib.pyplot as plt

    scenario = load_world(out, ref)
    fig, ax = plt.subplots(figsize=(8.6, 6.6))
    if scenario is not None:
        sx, sy = scenario.arena
        cmap_info = static_cell_map(scenario)
        if cmap_info is not None:
            from matplotlib.colors import LogNorm

            values, extent, clip = cmap_info
            below = values[values < clip]
            vmax = float(below.max()) if below.size else clip
            vmin = max(float(values.min()), 0.1)
            cmap = plt.get_cmap("Greys").with_extremes(over="#f2b8b0")
            # Log scale: the goal's gentle slope and the obstacles' steep halos both stay visible.
            im = ax.imshow(values.T, origin="lower", extent=extent, cmap=cmap,
                           norm=LogNorm(vmin=vmin, vmax=max(vmax, vmin * 1.01)), alpha=0.4,
                           interpolation="nearest", zorder=0)
            cb = fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02, extend="max")
            cb.set_label(f"static FCD cell weight R_G + Σ 1/R_O [m], log scale  (pink: clipped at {clip:g})",
                         fontsize=8)
        else:
            from quadplan.airframe import QUAD_RADIUS

            for o in scenario.static_obstacles:
                ax.add_patch(_footprint_patch(ax, o, inflate=QUAD_RADIUS, facecolor="#dddddd", edgecolor="none",
                                              zorder=0))
            ax.text(0.01, 0.01, "cell map unavailable: light grey = footprints inflated by the quad radius",
                    transform=ax.transAxes, fontsize=7, color="grey")
        for o in scenario.static_obstacles:
            ax.add_patch(_footprint_patch(ax, o, facecolor="#555555", edgecolor="black", lw=0.8, zorder=2))
        for o in scenario.moving_obstacles:
            ax.add_patch(_footprint_patch(ax, o, facecolor="none", edgecolor="black", ls="--", lw=1.0, zorder=2))
            ax.annotate(f"{o.name} (t = 0)", (o.position[0], o.position[1] + _extent(o) + 0.1), fontsize=7,
                        ha="center", va="bottom", zorder=6)
        ax.plot(*scenario.start, marker="^", color="green", ms=10, ls="none", label="start", zorder=6)
        ax.plot(*scenario.goal, marker="*", color="gold", mec="black", ms=15, ls="none", label="goal", zorder=6)
        from matplotlib.patches import Circle

        ax.add_patch(Circle(scenario.goal, scenario.goal_tolerance, fill=False, ec="black", lw=0.6, ls=":",
                            zorder=6))
        ax.set_xlim(-0.2, sx + 0.2)
        ax.set_ylim(-0.2, sy + 0.2)
        ax.plot([0, sx, sx, 0, 0], [0, 0, sy, sy, 0], color="black", lw=0.8, zorder=1)
    longest_movers = None
    ended = set()
    by_planner: dict[str, list] = {}
    for r in recs:
        by_planner.setdefault(r["planner"], []).append(r)
    for p in _ordered_planners(by_planner):
        group = by_planner[p]
        ok = sum(r["status"] == "success" for r in group)
        first = True
        for r in group:
            traj = _load_trajectory(out, r)
            end = None
            if traj is not None and len(traj["pos"]):
                label = f"{plot_label(p, 30)} ({ok}/{len(group)} ok)" if first else None
                ax.plot(traj["pos"][:, 0], traj["pos"][:, 1], color=colours[p], lw=1.3, alpha=0.85, label=label,
                        zorder=4)
                first = False
                end = traj["pos"][-1, :2]
                mv = traj.get("movers")
                if mv is not None and mv.ndim == 3 and mv.shape[1] and (
                        longest_movers is None or len(mv) > len(longest_movers)):
                    longest_movers = mv
            elif r.get("final_position"):
                end = r["final_position"][:2]
            if r["status"] in _END_MARKERS and end is not None and all(v is not None for v in end):
                ax.plot(*end, marker=_END_MARKERS[r["status"]], mfc="white", mec=colours[p], mew=2.0, ms=9,
                        ls="none", zorder=5)
                ended.add(r["status"])
            fc = r.get("first_collision")
            if fc and fc.get("position"):
                ax.plot(*fc["position"][:2], marker="x", color=colours[p], mew=2.5, ms=10, ls="none", zorder=5)
    tracks = mover_tracks(scenario) if scenario is not None else []
    if tracks:
        for k, xy in enumerate(tracks):
            ax.plot(xy[:, 0], xy[:, 1], color="black", ls=(0, (5, 4)), lw=1.0,
                    label="moving obstacle path (one period)" if k == 0 else None, zorder=3)
    elif longest_movers is not None:  # no scenario to read the motions from: the recorded tracks, faint
        for k in range(longest_movers.shape[1]):
            ax.plot(longest_movers[:, k, 0], longest_movers[:, k, 1], color="black", ls="--", lw=0.8, alpha=0.35,
                    label="moving obstacle track" if k == 0 else None, zorder=3)
    ax.plot([], [], marker="x", color="black", ls="none", mew=2, label="first contact")
    for status in (s for s in _END_MARKERS if s in ended):
        ax.plot([], [], marker=_END_MARKERS[status], mfc="white", mec="black", mew=1.5, ls="none",
                label=f"end of a {status} track")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    seeds = sorted({int(r["seed"]) for r in recs})
    seed_text = f"seed {seeds[0]}" if len(seeds) == 1 else f"{len(seeds)} seeds"
    label = Path(ref).name if ref.endswith(".toml") else ref
    conds = sorted({condition_of(r) for r in recs}, key=natural_key)
    cond_text = f", condition {condition or ', '.join(conds)}" if condition or conds != [ORACLE] else ""
    ax.set_title(f"{label}: tracks of every planner ({seed_text}{cond_text})", fontsize=11)
    ax.legend(loc="upper left", bbox_to_anchor=(1.22 if scenario is not None else 1.02, 1.0), fontsize=8,
              frameon=False)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


_END_MARKERS = {"stuck": "s", "timeout": "D"}
"""Where a track that neither reached the goal nor collided ended."""


def mover_tracks(scenario) -> list[np.ndarray]:
    """One period of each moving obstacle's centre path, (M, 2) each: the waypoint polyline (closed for
    `loop`; a `pingpong` retraces it) or the circle, so that a repeating motion is drawn once."""
    from quadplan.motion import waypoint_path

    tracks = []
    for o in scenario.moving_obstacles:
        m = o.motion
        with contextlib.suppress(Exception):
            if m.kind == "circle":
                c = np.asarray(m.center, dtype=float)
                rad = math.hypot(o.position[0] - c[0], o.position[1] - c[1])
                a = np.linspace(0.0, 2 * math.pi, 181)
                tracks.append(np.column_stack([c[0] + rad * np.cos(a), c[1] + rad * np.sin(a)]))
            else:
                pts = np.asarray(waypoint_path(m, o.position), dtype=float)
                # A closing leg that retraces an earlier one (a loop through one point) would lay two
                # dash patterns over each other and look solid: leave it out.
                while len(pts) > 2 and any(np.allclose(pts[-1], pts[i]) and np.allclose(pts[-2], pts[i + 1])
                                           for i in range(len(pts) - 2)):
                    pts = pts[:-1]
                tracks.append(pts)
    return tracks


def _extent(o) -> float:
    return o.radius if o.shape == "cylinder" else 0.5 * math.hypot(*o.size)


def _load_trajectory(out: Path, rec: dict):
    name = rec.get("trajectory")
    if not name:
        return None
    try:
        with np.load(Path(out) / name) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError):
        return None


# ----------------------------------------------------------------------------------------- top level

def write_tables(out: Path, records: list[dict]) -> None:
    """episodes.csv and episodes.parquet, written atomically."""
    from quadplan.episodelog import atomic_write

    df = episodes_frame(records)
    atomic_write(out / "episodes.csv", df.to_csv(index=False).encode())
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    atomic_write(out / "episodes.parquet", buf.getvalue())


def choose_reference(records: list[dict], run: dict | None, baseline: str | None = None) -> str:
    """The planner the paired comparisons are made against: `baseline` (a spec, normalised), else the
    sweep's own (run.json), else fcdapf when it ran, else the first planner in the records."""
    labels = _ordered_planners(r["planner"] for r in records)
    if baseline is not None:
        from quadplan.planners import parse_planner

        try:
            label = parse_planner(baseline).label
        except (KeyError, ValueError):    # a plug-in that is not loaded here: take the spec as written
            label = baseline
        if labels and label not in labels:
            raise ReportError(f"--baseline: {baseline}: not one of the sweep's planners ({', '.join(labels)})")
        return label
    chosen = (run or {}).get("baseline")
    if chosen in labels:
        return chosen
    return REFERENCE_PLANNER if REFERENCE_PLANNER in labels or not labels else labels[0]


TRAJECTORY_WORLDS = 3
"""Generated worlds per family that get a trajectory figure by default (the lowest seeds): a figure
costs about half a second, and the default suite has 120 generated worlds."""


def _drawn_worlds(records: list[dict], all_trajectories: bool) -> set[str]:
    """The scenarios that get a trajectory figure: every fixed one, and TRAJECTORY_WORLDS of each
    generated family (all of them with `all_trajectories`)."""
    gen = generated_families()
    worlds = sorted({(r["family"], r["scenario"]) for r in records}, key=lambda fw: natural_key(fw[1]))
    drawn, per_family = set(), {}
    for fam, scen in worlds:
        if fam not in gen or all_trajectories or per_family.get(fam, 0) < TRAJECTORY_WORLDS:
            drawn.add(scen)
            per_family[fam] = per_family.get(fam, 0) + 1
    return drawn


def _draw_one(fn, args):
    """One figure, in whatever process: the exception it raised, or None."""
    import matplotlib

    matplotlib.use("Agg")
    try:
        fn(*args)
    except Exception as e:
        return e
    return None


FIGURES_PER_WORKER = 4
"""A spawned worker costs a few seconds of start-up (numpy, matplotlib, scipy): one per this many figures."""


def _draw(figures: list[tuple], workers: int | None = None) -> None:
    """Draw every figure, (function, arguments, warning or None), on `workers` processes (default: one
    per CPU and FIGURES_PER_WORKER figures; 1 = here): each figure is independent and matplotlib draws
    on one core, and the figures are most of the report's time. The workers are forked (they start with
    everything imported) when this process has no other thread, else spawned (forking a process with
    threads, as `bench` may have, can deadlock the child). The figures are the same bytes either way. A
    figure with a warning that fails is reported on stderr; one without re-raises here."""
    import multiprocessing
    import threading

    if workers is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        workers = min(cpus, len(figures) // FIGURES_PER_WORKER)
    if workers < 2:
        errors = [_draw_one(fn, args) for fn, args, _ in figures]
    else:
        from concurrent.futures import ProcessPoolExecutor

        fork = threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods()
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork" if fork else "spawn")) as pool:
            errors = [f.result() for f in [pool.submit(_draw_one, fn, args) for fn, args, _ in figures]]
    for (_, _, what), e in zip(figures, errors, strict=True):
        if e is None:
            continue
        if what is None:
            raise e
        print(f"warning: {what} failed: {type(e).__name__}: {e}", file=sys.stderr)


def generate(out: str | Path, plots: bool = True, baseline: str | None = None,
             all_trajectories: bool = False, workers: int | None = None) -> dict[str, Path]:
    """Regenerate every table, the summary and (unless `plots` is false) the figures of a sweep;
    `baseline` (a planner spec) overrides the sweep's reference for the paired comparisons. Trajectory
    figures: every fixed scenario and the first TRAJECTORY_WORLDS worlds of each generated family, or
    every world with `all_trajectories`. `workers`: processes drawing the figures (`_draw`)."""
    import matplotlib

    matplotlib.use("Agg")
    from quadplan.episodelog import RUN_JSON, atomic_write, scenario_file_name

    out = Path(out)
    records = load_records(out)
    run = None
    with contextlib.suppress(OSError, ValueError):
        run = json.loads((out / RUN_JSON).read_text())
    written = {}
    write_tables(out, records)
    written["csv"], written["parquet"] = out / "episodes.csv", out / "episodes.parquet"
    reference = choose_reference(records, run, baseline)
    stats = aggregate(records)     # once: the bootstrap intervals are most of the statistics' cost
    atomic_write(out / "summary.md", summary_markdown(records, run, reference, stats).encode())
    written["summary"] = out / "summary.md"
    if plots and records:
        pdir = out / "plots"
        pdir.mkdir(exist_ok=True)
        # (function, arguments, what to warn about if it fails, or None: let it raise)
        figures: list[tuple] = [(plot_success, (records, pdir / "success_rate.png", stats), None),
                                (plot_times, (records, pdir / "time_to_goal.png", stats), None)]
        colours = _colours(_ordered_planners(r["planner"] for r in records))
        # One trajectory figure per (scenario, condition): tracks under different conditions are never
        # overlaid. An oracle figure keeps the name it had before conditions existed.
        by_scenario: dict[tuple[str, str], list] = {}
        drawn = _drawn_worlds(records, all_trajectories)
        for r in records:
            if r["scenario"] in drawn:
                by_scenario.setdefault((r["scenario"], condition_of(r)), []).append(r)
        used: set[str] = set()
        for (ref, cond), recs in by_scenario.items():
            label = Path(ref).stem if ref.endswith(".toml") else ref.replace(":", "-")
            suffix = "" if cond == ORACLE else "__" + _slug(cond)
            name = "trajectory_" + _slug(label) + suffix + ".png"
            if name in used:  # two references (or labels) that only differ in replaced characters
                name = ("trajectory_" + scenario_file_name(ref).removesuffix(".toml") + suffix
                        + ("__" + hashlib.sha1(cond.encode()).hexdigest()[:8] if suffix else "") + ".png")
            used.add(name)
            # One odd scenario must not cost the whole report.
            figures.append((plot_trajectories, (out, ref, recs, pdir / name, colours, cond),
                            f"{ref} [{cond}]: trajectory figure"))
        table = condition_table(records, run)
        if len(table) > 1:
            for group in degradation_groups(table):
                figures.append((plot_degradation, (records, group, pdir / f"{group['name']}.png", colours),
                                f"{group['name']}: degradation figure"))
        _draw(figures, workers)
        written["plots"] = pdir
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m quadplan.report",
                                 description="Regenerate episodes.csv/.parquet, summary.md and plots/ of a "
                                 "`quadplan bench` directory from its episodes.jsonl.")
    ap.add_argument("out", metavar="DIR", help="the sweep directory (quadplan bench --out)")
    ap.add_argument("--no-plots", action="store_true", help="tables and summary only")
    ap.add_argument("--all-trajectories", action="store_true", help=f"a trajectory figure for every generated "
                    f"world too (default: the first {TRAJECTORY_WORLDS} of each family, every fixed scenario)")
    ap.add_argument("--baseline", metavar="SPEC", help="planner the paired comparisons are made against "
                    "(default: the sweep's --baseline, else fcdapf when it ran, else the first planner)")
    args = ap.parse_args(argv)
    from quadplan.episodelog import EPISODES, BenchError

    out = Path(args.out)
    if not (out / EPISODES).exists():
        print(f"error: {out}: no {EPISODES} here (not a quadplan bench directory)", file=sys.stderr)
        return 2
    try:
        written = generate(out, plots=not args.no_plots, baseline=args.baseline,
                           all_trajectories=args.all_trajectories)
    except (BenchError, ReportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for path in written.values():
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
