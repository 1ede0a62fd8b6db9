"""Reproduce the FCD / FCDAPF paper's two experiments (§4, Figs. 10 and 11) in MuJoCo.

Experiment 1 (Fig. 10) is `paper-dynamic`: a pillar at (5, 7) and an intruder flying (9, 1) -> (1, 7)
across the diagonal from (1, 1) to (9, 9). The paper says FCD collides with it near (5, 5) and FCDAPF
avoids it near (4.5, 4.5). Experiment 2 (Fig. 11) is `paper-static`: four pillars between (1, 1) and
(9, 10). The paper says both planners reach the goal and FCDAPF gets there faster.

Every episode is flown closed loop (take-off, cascaded controller, rotor actuators, seeded gusts) by
`fcd`, `fcdapf` and the ablation `fcd-online` (FCD's map re-created every tick, which is FCDAPF with
the paper's unit gains k_a = k_rs = k_rd = 1), in both obstacle-distance modes: `centre` (the paper's
R_O to the obstacle centre) and `surface` (quadplan's default, to the inflated footprint). FCDAPF runs
with the default gains of each mode (`cells.FCDAPF_GAINS`); nothing is tuned here. `astar` is the
reference, and `straight` (no avoidance) in experiment 1 checks that the intruder meets the real flight.

Under limited sensing (issue 15): experiments 1 and 2 again, flown by `fcd` and `fcdapf` (default,
surface distance) under the conditions `range-2`, `range-3` and `range-5` (an obstacle whose surface is
farther than R from the quad is not observed): does FCDAPF still give way to the intruder, and does
FCD's one-off map, now built from what it sees at take-off, fail on the static world?

Under perception (issue 24): experiments 1 and 2 again, flown by `fcd` and `fcdapf` under `depth` (the
planner's obstacles are what a 64 x 48 depth camera on the quad built: a voxel map's boxes and tracked
movers, SPEC §8): does FCDAPF still give way to an intruder it must track from depth returns?

Prints a per-episode table, a summary per configuration and the verdict per claim; writes
episodes.json, report.md, fig10-reproduction.png and fig11-reproduction.png to --out, and the committed
page docs/paper-reproduction.md (with its two figures beside it) to --doc: that page is this script's
output (`render_doc`), never edited by hand; tests/test_paper_doc.py re-flies one of its rows and
re-renders it from its own tables to catch a page that no longer matches the code.

    python benchmarks/paper_reproduction.py                 # seeds 0-4: rewrites docs/paper-reproduction.md
    python benchmarks/paper_reproduction.py --seeds 0-9 --doc ''   # an experiment: --out only
"""

from __future__ import annotations

import argparse
import json
import math
import os
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import matplotlib
import numpy as np

from quadplan.flight.airframe import QUAD_RADIUS
from quadplan.flight.sim import EpisodeConfig, run_episode
from quadplan.planners import make_planner
from quadplan.worlds.scenario import load_scenario

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib import patheffects  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

EXPERIMENTS = {1: "paper-dynamic", 2: "paper-static"}
MODES = ("centre", "surface")
FUZZY = ("fcd", "fcd-online", "fcdapf")
PAPER_HIT = (5.0, 5.0)        # Fig. 10(a): FCD collides here
PAPER_AVOID = (4.5, 4.5)      # Fig. 10(b): FCDAPF avoids here
CROSSING = (31 / 7, 31 / 7)   # where the intruder's track crosses the diagonal y = x
SENSING_RANGES = (2.0, 3.0, 5.0)    # m: the conditions range-2, range-3, range-5
SENSING_PLANNERS = ("fcd", "fcdapf")
PERCEPTION = ("depth",)             # the perception conditions the two experiments are flown under
COLOURS = {"fcd": "tab:green", "fcdapf": "tab:blue", "fcd-online": "tab:purple", "astar": "0.35",
           "straight": "0.6"}


# ------------------------------------------------------------------------------------------ running

def configurations() -> list[tuple[int, str, str | None]]:
    """(experiment, planner, distance mode or None) in table order."""
    rows = []
    for exp in EXPERIMENTS:
        rows += [(exp, p, mode) for mode in MODES for p in FUZZY]
        rows += [(exp, "astar", None)] + ([(exp, "straight", None)] if exp == 1 else [])
    return rows


def sensing_configurations() -> list[tuple[int, str, float]]:
    """(experiment, planner, sensing range) in table order, flown with the planners' default distance."""
    return [(exp, p, r) for exp in EXPERIMENTS for r in SENSING_RANGES for p in SENSING_PLANNERS]


def sensing_jobs(seeds: list[int], gust_std: float) -> list[tuple]:
    return [(exp, p, None, s, gust_std, f"range-{r:g}") for exp, p, r in sensing_configurations() for s in seeds]


def perception_configurations() -> list[tuple[int, str, str]]:
    """(experiment, planner, perception condition) in table order, flown with the planners' default distance."""
    return [(exp, p, c) for exp in EXPERIMENTS for c in PERCEPTION for p in SENSING_PLANNERS]


def perception_jobs(seeds: list[int], gust_std: float) -> list[tuple]:
    return [(exp, p, None, s, gust_std, c) for exp, p, c in perception_configurations() for s in seeds]


class _FirstMap:
    """Episode observer: keeps the planner's full weight map at its first tick."""

    def __init__(self):
        self.planner, self.map, self.seen_at_start = None, None, None

    def on_start(self, world, planner):
        self.planner = planner

    def on_tick(self, t, obs, setpoint, debug):
        if self.map is None and hasattr(self.planner, "weight_map"):
            self.map = self.planner.weight_map()
        if self.seen_at_start is None:      # the first cruise tick: what the planner observes then
            self.seen_at_start = len(obs.obstacles)

    def on_event(self, t, kind, text):
        pass


def gains_of(planner) -> tuple[float, float, float] | None:
    """(k_a, k_rs, k_rd) of a fuzzy-cell planner; FCD's map A = R_G + Σ 1/R_O has unit gains."""
    if hasattr(planner, "gains"):
        g = planner.gains
        return (g.k_a, g.k_rs, g.k_rd)
    return (1.0, 1.0, 1.0) if planner.name in FUZZY else None


def closest_approach(telemetry: dict, radius: float, goal) -> dict | None:
    """Closest approach of the ego's centre to the first mover's centre, from the 50 Hz telemetry, and
    the turn-away point: where the ego was nearest the goal before that (its furthest advance)."""
    movers = telemetry["movers"]
    if movers.ndim != 3 or movers.shape[1] == 0:
        return None
    xy = telemetry["pos"][:, :2]
    d = np.hypot(*(xy - movers[:, 0, :2]).T)
    k = int(np.argmin(d))
    j = int(np.argmin(np.hypot(*(xy[:k + 1] - np.asarray(goal)).T)))
    return {"time": float(telemetry["t"][k]), "position": xy[k].tolist(), "mover": movers[k, 0, :2].tolist(),
            "centre_distance": float(d[k]), "gap": float(d[k] - radius - QUAD_RADIUS),
            "turn_time": float(telemetry["t"][j]), "turn_position": xy[j].tolist(),
            "turn_distance": float(d[j])}


def run_one(job: tuple) -> dict:
    """Fly one episode, (experiment, planner, distance mode or None, seed, gust std[, condition]);
    returns the record plus what the tables and figures need."""
    exp, name, mode, seed, gust_std, *rest = job
    condition = rest[0] if rest else "oracle"
    scenario = load_scenario(EXPERIMENTS[exp])
    planner = make_planner(name, **({"distance": mode} if mode else {}))
    observer = _FirstMap()
    ep = run_episode(scenario, planner, seed=seed, config=EpisodeConfig(gust_std=gust_std), observer=observer,
                     condition=condition)
    movers = scenario.moving_obstacles
    return {"experiment": exp, "planner": name, "distance": mode, "seed": seed, "gains": gains_of(planner),
            "condition": condition, "range": ep.record["conditions"]["sensing.range"],
            "seen_at_takeoff": observer.seen_at_start,
            "record": ep.record, "track": ep.telemetry["pos"][:, :2], "track_t": ep.telemetry["t"],
            "closest": closest_approach(ep.telemetry, movers[0].radius, scenario.goal) if movers else None,
            "map0": observer.map}


def parse_seeds(text: str) -> list[int]:
    """'0-4' -> [0, 1, 2, 3, 4]; '0,2,7' and '3' work too."""
    seeds = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        seeds += list(range(int(lo), int(hi or lo) + 1))
    return seeds


# ------------------------------------------------------------------------------------------- tables

def _f(x, fmt=".2f") -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _gains(g) -> str:
    return "—" if g is None else "/".join(f"{v:g}" for v in g)


def where(r: dict) -> str:
    """Collision, or turn-away point and closest approach to the intruder (time, ego position, centre
    distance)."""
    hit = r["record"]["first_collision"]
    if hit:
        return f"hit {hit['obstacle']} t={hit['time']:.2f} {_xy(hit['position'])}"
    c = r["closest"]
    if c is None:
        return "—"
    return (f"turn t={c['turn_time']:.2f} {_xy(c['turn_position'])} d={c['turn_distance']:.2f}; "
            f"closest t={c['time']:.2f} {_xy(c['position'])} d={c['centre_distance']:.2f}")


def _xy(p) -> str:
    return f"({p[0]:.2f}, {p[1]:.2f})"


EPISODE_COLUMNS = ("exp", "distance", "planner", "k_a/k_rs/k_rd", "seed", "status", "t_goal s", "path m",
                   "optimal m", "ratio", "clear static m", "clear moving m", "collision / closest approach")


def episode_rows(results: list[dict]) -> list[tuple]:
    rows = []
    for r in results:
        rec = r["record"]
        rows.append((r["experiment"], r["distance"] or "—", r["planner"], _gains(r["gains"]), r["seed"],
                     rec["status"], _f(rec["time_to_goal"]), _f(rec["path_length"]), _f(rec["optimal_length"]),
                     _f(rec["path_length"] / rec["optimal_length"], ".3f"), _f(rec["min_clearance_static"], ".3f"),
                     _f(rec["min_clearance_dynamic"], ".3f"), where(r)))
    return rows


SUMMARY_COLUMNS = ("exp", "distance", "planner", "k_a/k_rs/k_rd", "status", "t_goal s mean [min, max]",
                   "ratio (successes)", "clear static min", "clear moving min", "collision / approach (mean)")


def groups(results: list[dict]) -> dict[tuple, list[dict]]:
    out: dict[tuple, list[dict]] = {}
    for r in results:
        out.setdefault((r["experiment"], r["planner"], r["distance"]), []).append(r)
    return out


def summary_rows(results: list[dict]) -> list[tuple]:
    rows = []
    for (exp, name, mode), eps in groups(results).items():
        rows.append((exp, mode or "—", name, _gains(eps[0]["gains"]), *_summary_cells(eps)))
    return rows


SENSING_COLUMNS = ("exp", "condition", "planner", "obstacles seen at take-off", "status", "t_goal s mean [min, max]",
                   "ratio (successes)", "clear static min", "clear moving min", "collision / approach (mean)")


def sensing_rows(results: list[dict]) -> list[tuple]:
    """One row per (experiment, sensing range, planner) over the seeds."""
    out: dict[tuple, list[dict]] = {}
    for r in results:
        out.setdefault((r["experiment"], r["condition"], r["planner"]), []).append(r)
    rows = []
    for (exp, cond, name), eps in out.items():
        seen = sorted({r["seen_at_takeoff"] for r in eps if r["seen_at_takeoff"] is not None})
        n = len(load_scenario(EXPERIMENTS[exp]).obstacles)
        rows.append((exp, cond, name, f"{'/'.join(map(str, seen)) or '—'} of {n}", *_summary_cells(eps)))
    return rows


PERCEPTION_COLUMNS = ("exp", "condition", "planner", "map boxes + tracks at take-off", "status",
                      "t_goal s mean [min, max]", "ratio (successes)", "clear static min", "clear moving min",
                      "collision / approach (mean)")


def perception_rows(results: list[dict]) -> list[tuple]:
    """One row per (experiment, perception condition, planner) over the seeds."""
    out: dict[tuple, list[dict]] = {}
    for r in results:
        out.setdefault((r["experiment"], r["condition"], r["planner"]), []).append(r)
    return [(exp, cond, name, _seen(eps) or "—", *_summary_cells(eps)) for (exp, cond, name), eps in out.items()]


def _summary_cells(eps: list[dict]) -> tuple:
    """status, time to goal, path ratio, clearances and collision / approach over a configuration's seeds."""
    recs = [r["record"] for r in eps]
    status = ", ".join(f"{n}/{len(recs)} {s}" for s, n in Counter(r["status"] for r in recs).most_common())
    times = [r["time_to_goal"] for r in recs if r["time_to_goal"] is not None]
    t = f"{np.mean(times):.2f} [{min(times):.2f}, {max(times):.2f}]" if times else "—"
    done = [r["path_length"] / r["optimal_length"] for r in recs if r["status"] == "success"]
    cs = [r["min_clearance_static"] for r in recs if r["min_clearance_static"] is not None]
    cd = [r["min_clearance_dynamic"] for r in recs if r["min_clearance_dynamic"] is not None]
    hits = [r["first_collision"] for r in recs if r["first_collision"]]
    close = [r["closest"] for r in eps if r["closest"] and not r["record"]["first_collision"]]
    parts = []
    if hits:
        names = "/".join(sorted({h["obstacle"] for h in hits}))
        p = np.mean([h["position"] for h in hits], axis=0)
        parts.append(f"{len(hits)} hit {names} t={np.mean([h['time'] for h in hits]):.2f} "
                     f"({p[0]:.2f}, {p[1]:.2f})")
    if close:
        turn = np.mean([c["turn_position"] for c in close], axis=0)
        p = np.mean([c["position"] for c in close], axis=0)
        parts.append(f"{len(close)} turn t={np.mean([c['turn_time'] for c in close]):.2f} {_xy(turn)}, "
                     f"closest t={np.mean([c['time'] for c in close]):.2f} {_xy(p)} "
                     f"d≥{min(c['centre_distance'] for c in close):.2f}")
    return (status, t, f"{np.mean(done):.3f}" if done else "—", _f(min(cs), ".3f") if cs else "—",
            _f(min(cd), ".3f") if cd else "—", "; ".join(parts) or "—")


def text_table(columns, rows) -> str:
    cells = [tuple(map(str, columns))] + [tuple(map(str, r)) for r in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(len(columns))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip() for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def md_table(columns, rows) -> str:
    lines = ["| " + " | ".join(map(str, columns)) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------- verdicts

def verdicts(results: list[dict]) -> list[str]:
    """One paragraph per claim and distance mode, computed from the episodes."""
    g = groups(results)
    out = []
    for mode in MODES:
        fcd, onl, apf = (g[(1, p, mode)] for p in FUZZY)
        n = len(fcd)
        k = _gains(apf[0]["gains"])

        hits = [r["record"]["first_collision"] for r in fcd if r["record"]["status"] == "collision"
                and r["record"]["first_collision"]["obstacle"] == "intruder"]
        if hits:
            p = np.mean([h["position"] for h in hits], axis=0)
            loc = (f"at ({p[0]:.2f}, {p[1]:.2f}), t = {np.mean([h['time'] for h in hits]):.2f} s, "
                   f"{math.dist(p, PAPER_HIT):.2f} m from the paper's (5, 5) and {math.dist(p, CROSSING):.2f} m "
                   f"from the crossing (4.43, 4.43) the scenario's intruder is timed to")
        else:
            loc = "nowhere"
        word = "REPRODUCED" if len(hits) == n else ("PARTLY" if hits else "NOT REPRODUCED")
        out.append(f"[{mode}] Exp. 1, FCD collides with the moving obstacle near (5, 5): {word}. "
                   f"{len(hits)}/{n} seeds hit the intruder, {loc}.")

        ok = [r for r in apf if r["record"]["status"] == "success" and r["record"]["min_clearance_dynamic"] > 0]
        word = "REPRODUCED" if len(ok) == n else ("PARTLY" if ok else "NOT REPRODUCED")
        unit_hits = sum(r["record"]["status"] == "collision" for r in onl)
        text = (f"[{mode}] Exp. 1, FCDAPF avoids the moving obstacle: {word} with k_a/k_rs/k_rd = {k}: "
                f"{len(ok)}/{n} seeds reach the goal without touching it")
        if ok:
            turn = np.mean([r["closest"]["turn_position"] for r in ok], axis=0)
            p = np.mean([r["closest"]["position"] for r in ok], axis=0)
            near = math.dist(turn, PAPER_AVOID) < 0.5 or math.dist(p, PAPER_AVOID) < 0.5
            text += (f", clearance ≥ {min(r['record']['min_clearance_dynamic'] for r in ok):.3f} m, time to goal "
                     f"{np.mean([r['record']['time_to_goal'] for r in ok]):.2f} s, path/optimal "
                     f"{np.mean([r['record']['path_length'] / r['record']['optimal_length'] for r in ok]):.2f}. "
                     f"Near (4.5, 4.5): {'REPRODUCED' if near else 'NOT REPRODUCED'}: it turns away at "
                     f"{_xy(turn)}, t = {np.mean([r['closest']['turn_time'] for r in ok]):.2f} s "
                     f"({math.dist(turn, PAPER_AVOID):.2f} m from (4.5, 4.5)); closest approach at {_xy(p)}, "
                     f"t = {np.mean([r['closest']['time'] for r in ok]):.2f} s, "
                     f"{math.dist(p, PAPER_AVOID):.2f} m from (4.5, 4.5)")
        out.append(text + f". With the paper's unit gains (fcd-online = FCDAPF at 1/1/1) {unit_hits}/{n} seeds "
                   f"collide with the intruder.")

        sfcd, sapf = g[(2, "fcd", mode)], g[(2, "fcdapf", mode)]
        both = sum(r["record"]["status"] == "success" for r in sfcd + sapf)
        out.append(f"[{mode}] Exp. 2, FCD and FCDAPF both reach (9, 10): "
                   f"{'REPRODUCED' if both == 2 * len(sfcd) else 'NOT REPRODUCED'} ({both}/{2 * len(sfcd)} "
                   f"episodes succeed).")

        same_map = sfcd[0]["map0"] is not None and np.array_equal(sfcd[0]["map0"], sapf[0]["map0"])
        pairs = {r["seed"]: r["record"]["time_to_goal"] for r in sfcd}
        dt = [pairs[r["seed"]] - r["record"]["time_to_goal"] for r in sapf
              if r["record"]["time_to_goal"] is not None and pairs.get(r["seed"]) is not None]
        ratio = [np.mean([r["record"]["path_length"] / r["record"]["optimal_length"] for r in rs])
                 for rs in (sfcd, sapf)]
        if same_map:
            word = (f"CANNOT HOLD with k_a/k_rs/k_rd = {k}: on the static world FCDAPF's map equals FCD's cell "
                    f"for cell, so both fly the same (FCD − FCDAPF time = "
                    f"{', '.join(f'{x:+.3f}' for x in dt)} s)")
        elif dt and all(x > 0 for x in dt):
            word = (f"REPRODUCED with k_a/k_rs/k_rd = {k}: FCDAPF is faster in every seed, by "
                    f"{np.mean(dt):.2f} s on average [{min(dt):.2f}, {max(dt):.2f}]")
        else:
            word = (f"NOT REPRODUCED with k_a/k_rs/k_rd = {k}: FCD − FCDAPF time = "
                    f"{', '.join(f'{x:+.2f}' for x in dt)} s")
        out.append(f"[{mode}] Exp. 2, FCDAPF reaches the goal faster than FCD: {word}. "
                   f"Path/optimal: FCD {ratio[0]:.3f}, FCDAPF {ratio[1]:.3f}; with unit gains FCDAPF is FCD.")
    def mean_time(key):
        return np.mean([r["record"]["time_to_goal"] or math.nan for r in g[key]])

    same = all(np.array_equal(g[(2, "fcd", m)][0]["map0"], g[(2, "fcd-online", m)][0]["map0"])
               and [r["record"]["time_to_goal"] for r in g[(2, "fcd", m)]]
               == [r["record"]["time_to_goal"] for r in g[(2, "fcd-online", m)]] for m in MODES)
    out.append("[unit gains] Exp. 2, FCDAPF faster than FCD with the paper's k_a = k_r = 1 (fcd-online = FCDAPF at "
               "1/1/1): " + ("CANNOT HOLD in either mode: with no moving obstacle its map is FCD's, and every "
                             "seed's time to goal equals FCD's." if same else "maps or times differ (see table)."))
    astar = [r["record"] for r in g[(2, "astar", None)]]
    ratio = np.mean([r["path_length"] / r["optimal_length"] for r in astar])
    out.append(f"Across modes on paper-static: FCD with the paper's centre distance takes "
               f"{mean_time((2, 'fcd', 'centre')):.2f} s, FCDAPF with surface distance and its default gains "
               f"{mean_time((2, 'fcdapf', 'surface')):.2f} s; reference A* {mean_time((2, 'astar', None)):.2f} s, "
               f"path/optimal {ratio:.3f}.")
    out.append("Caveat: the default FCDAPF gains (cells.FCDAPF_GAINS) were chosen by hand with these two "
               "experiments in view; where they agree with the paper that is a consistency check, not "
               "independent evidence. The gains are not tuned here.")
    return out


def _seen(eps: list[dict]) -> str:
    return "/".join(map(str, sorted({r["seen_at_takeoff"] for r in eps if r["seen_at_takeoff"] is not None})))


def sensing_verdicts(sensing: list[dict], results: list[dict]) -> list[str]:
    """Per sensing range and experiment, what FCD and FCDAPF did against the oracle (the surface rows of
    `results`), then the answer to issue 15's two questions."""
    def pick(rs, exp, planner, cond=None):
        return [r for r in rs if r["experiment"] == exp and r["planner"] == planner
                and (cond is None or r["condition"] == cond)]

    oracle = [r for r in results if r["distance"] == "surface"]
    out, gave_way, static_fail = [], {}, {}
    o_apf = pick(oracle, 1, "fcdapf")
    o_turn = np.mean([r["closest"]["turn_distance"] for r in o_apf if r["closest"]]) if o_apf else math.nan
    o_clear = min((r["record"]["min_clearance_dynamic"] for r in o_apf), default=math.nan)
    o_fcd = pick(oracle, 1, "fcd")
    o_hits = sum(r["record"]["first_collision"] is not None
                 and r["record"]["first_collision"]["obstacle"] == "intruder" for r in o_fcd)
    o_t = {p: np.mean([r["record"]["time_to_goal"] or math.nan for r in pick(oracle, 2, p)]) for p in SENSING_PLANNERS}
    for rng in SENSING_RANGES:
        cond = f"range-{rng:g}"
        fcd, apf = pick(sensing, 1, "fcd", cond), pick(sensing, 1, "fcdapf", cond)
        n = len(fcd)
        hits = sum(r["record"]["first_collision"] is not None
                   and r["record"]["first_collision"]["obstacle"] == "intruder" for r in fcd)
        ok = [r for r in apf if r["record"]["status"] == "success" and r["record"]["min_clearance_dynamic"] > 0]
        touched = sum(r["record"]["first_collision"] is not None for r in apf)
        others = Counter(r["record"]["status"] for r in apf if r not in ok)
        gave_way[rng] = (len(ok), touched, n)
        turn = np.mean([r["closest"]["turn_distance"] for r in apf if r["closest"]])
        clear = min(r["record"]["min_clearance_dynamic"] for r in apf)
        rest = (" (" + ", ".join(f"{v} {k}" for k, v in others.items()) + ")") if others else ""
        same = "as" if hits == o_hits else "unlike"
        out.append(f"[{cond}] Exp. 1: FCD hits the intruder in {hits}/{n} seeds, {same} under the oracle "
                   f"({o_hits}/{len(o_fcd)}; it sees {_seen(fcd)} of the 2 obstacles at take-off). "
                   f"FCDAPF touches it in {touched}/{n} seeds and reaches the goal without touching it in "
                   f"{len(ok)}/{n}{rest}: it "
                   f"turns away at a mean centre distance of {turn:.2f} m from the intruder (oracle {o_turn:.2f} m) "
                   f"and keeps at least {clear:.3f} m from it (oracle {o_clear:.3f} m).")
        sfcd, sapf = pick(sensing, 2, "fcd", cond), pick(sensing, 2, "fcdapf", cond)
        seen = sorted({r["seen_at_takeoff"] for r in sfcd if r["seen_at_takeoff"] is not None})
        done = [r for r in sfcd if r["record"]["status"] == "success"]
        who = "the others" if done else "all"
        hit = sorted({r["record"]["first_collision"]["obstacle"] for r in sfcd if r["record"]["first_collision"]})
        static_fail[rng] = (len(sfcd) - len(done), len(sfcd), seen)
        t_fcd = np.mean([r["record"]["time_to_goal"] for r in done]) if done else math.nan
        t_apf = [r["record"]["time_to_goal"] for r in sapf if r["record"]["time_to_goal"] is not None]
        out.append(f"[{cond}] Exp. 2: FCD's one-off map holds the {_seen(sfcd)} of the 4 pillars it sees at "
                   f"take-off; {len(done)}/{len(sfcd)} seeds reach the goal"
                   + (f" (mean {t_fcd:.2f} s, oracle {o_t['fcd']:.2f} s)" if done else "")
                   + (f", {who} hit {'/'.join(hit)}" if hit else "")
                   + f". FCDAPF: {len(t_apf)}/{len(sapf)} reach it"
                   + (f" in {np.mean(t_apf):.2f} s (oracle {o_t['fcdapf']:.2f} s)." if t_apf else "."))
    missed = {r["record"]["status"] for r in sensing if r["experiment"] == 1 and r["planner"] == "fcdapf"
              and r["record"]["status"] != "success"}
    fails = [r for r, (k, n, _) in static_fail.items() if k == n]
    holds = [r for r, (k, n, _) in static_fail.items() if k == 0]

    def ms(rs):
        return ", ".join(f"{r:g}" for r in rs) + " m" if rs else "no range"

    touched_any = sum(t for _, t, _ in gave_way.values())
    reached = "; ".join(f"{k}/{n} at {r:g} m" for r, (k, _, n) in gave_way.items())
    out.append(("Answer: FCDAPF still gives way to the intruder: it touches it in no seed at any range"
                if not touched_any else f"Answer: FCDAPF touches the intruder in {touched_any} episodes")
               + f", and reaches the goal in {reached}"
               + (f" (the others end {'/'.join(sorted(missed))} after giving way)" if missed else "")
               + f". FCD's one-off map fails on the static world at {ms(fails)} (it starts blind to the pillars "
               f"farther than R and flies into one of them) and holds at {ms(holds)}, where what it sees at take-off "
               "is enough for its route.")
    return out


def perception_verdicts(perceived: list[dict], results: list[dict]) -> list[str]:
    """Per perception condition, what FCD and FCDAPF did in each experiment against the oracle (the surface
    rows of `results`)."""
    def pick(rs, exp, planner, cond=None):
        return [r for r in rs if r["experiment"] == exp and r["planner"] == planner
                and (cond is None or r["condition"] == cond)]

    def hits(rs, name=None):
        return sum(r["record"]["first_collision"] is not None
                   and (name is None or r["record"]["first_collision"]["obstacle"] == name) for r in rs)

    def outcome(rs):
        return ", ".join(f"{n}/{len(rs)} {k}" for k, n in Counter(r["record"]["status"] for r in rs).most_common())

    def mean_time(rs):
        t = [r["record"]["time_to_goal"] for r in rs if r["record"]["time_to_goal"] is not None]
        return f"{np.mean(t):.2f} s" if t else "—"

    oracle = [r for r in results if r["distance"] == "surface"]
    out = []
    for cond in PERCEPTION:
        fcd, apf = pick(perceived, 1, "fcd", cond), pick(perceived, 1, "fcdapf", cond)
        o_fcd, o_apf = pick(oracle, 1, "fcd"), pick(oracle, 1, "fcdapf")
        clear = [r["record"]["min_clearance_dynamic"] for r in apf if r["record"]["min_clearance_dynamic"] is not None]
        o_clear = [r["record"]["min_clearance_dynamic"] for r in o_apf
                   if r["record"]["min_clearance_dynamic"] is not None]
        out.append(f"[{cond}] Exp. 1: FCD hits the intruder in {hits(fcd, 'intruder')}/{len(fcd)} seeds (oracle "
                   f"{hits(o_fcd, 'intruder')}/{len(o_fcd)}); FCDAPF touches it in {hits(apf, 'intruder')}/{len(apf)} "
                   f"({outcome(apf)}; oracle {outcome(o_apf)}) and keeps at least "
                   f"{min(clear, default=math.nan):.3f} m from it (oracle {min(o_clear, default=math.nan):.3f} m).")
        for planner in SENSING_PLANNERS:
            rs, o = pick(perceived, 2, planner, cond), pick(oracle, 2, planner)
            out.append(f"[{cond}] Exp. 2: {planner.upper()} {outcome(rs)}, mean time to goal {mean_time(rs)} "
                       f"(oracle {outcome(o)}, {mean_time(o)}), {hits(rs)} collisions.")
    return out


# ------------------------------------------------------------------------------------------ figures

_HALO = [patheffects.withStroke(linewidth=2.5, foreground="white")]
MARKS = (2.0, 4.0, 6.0, 8.0, 10.0)   # s: time marks on the intruder's track and the bold ego track


def _mark(ax, p, text, colour, dx=5, dy=-10):
    ax.annotate(text, p, xytext=(dx, dy), textcoords="offset points", fontsize=7, color=colour, zorder=10,
                path_effects=_HALO)


def _draw_world(ax, scenario):
    """Pillars to scale, the intruder's dashed track with time marks, start and goal."""
    for ob in scenario.static_obstacles:
        ax.add_patch(Circle(ob.position, ob.radius, fc="sienna", ec="k", lw=0.8, zorder=3))
    for ob in scenario.moving_obstacles:
        ax.plot(*ob.position_at(np.linspace(0.0, 12.0, 241)).T, "--", color="magenta", lw=1.3, zorder=4,
                label="intruder track, t = 0 disc (2 s marks)")
        ax.add_patch(Circle(ob.position, ob.radius, fc="none", ec="magenta", lw=1.0, zorder=4))
        for tm in MARKS:
            p = ob.position_at(tm)
            ax.plot(*p, "o", color="magenta", ms=3.5, zorder=5)
            _mark(ax, p, f"{tm:g} s", "magenta")
    ax.plot(*scenario.start, "s", color="k", ms=7, zorder=6, label="start")
    ax.plot(*scenario.goal, "*", color="gold", mec="k", ms=14, zorder=6, label="goal")
    ax.add_patch(Rectangle((0, 0), *scenario.arena, fc="none", ec="k", lw=1.0, zorder=5))
    ax.set(xlim=(-0.3, scenario.arena[0] + 0.3), ylim=(-0.3, scenario.arena[1] + 0.3), xlabel="x (m)",
           ylabel="y (m)", aspect="equal")


def _draw_background(ax, values, scenario, norm):
    """The weight map, one pixel per cell, with a few contours."""
    nx, ny = values.shape
    image = ax.imshow(values.T, origin="lower", extent=(0, scenario.arena[0], 0, scenario.arena[1]),
                      cmap="Greys", norm=norm, interpolation="nearest", zorder=0)
    xs = (np.arange(nx) + 0.5) * scenario.arena[0] / nx
    ys = (np.arange(ny) + 0.5) * scenario.arena[1] / ny
    ax.contour(xs, ys, values.T, levels=[1, 2, 4, 6, 8, 10, 12, 15, 30], colors="0.45", linewidths=0.4, zorder=1)
    return image


def _draw_runs(ax, eps, colour, label, scenario):
    """Every seed's track (the first seed bold, with 2 s marks), its collision (x, with the intruder
    there to scale) or turn-away point (triangle) and closest approach (circle)."""
    first = eps[0]["seed"]
    mover = scenario.moving_obstacles[0] if scenario.moving_obstacles else None
    for r in sorted(eps, key=lambda r: -r["seed"]):
        bold = r["seed"] == first
        ax.plot(*r["track"].T, color=colour, lw=2.0 if bold else 0.8, alpha=1.0 if bold else 0.6, zorder=7,
                label=f"{label} (seed {first} bold, 2 s marks; seeds {first + 1}… thin)" if bold else None)
        hit, c = r["record"]["first_collision"], r["closest"]
        if bold:
            for tm in MARKS:
                k = int(np.searchsorted(r["track_t"], tm))
                if k < len(r["track_t"]) and not (hit and tm > hit["time"]):
                    ax.plot(*r["track"][k], "o", color=colour, ms=3.5, zorder=8)
        if hit:
            ax.plot(*hit["position"], "x", color="red", ms=10, mew=2.5, zorder=9,
                    label="collision (intruder disc at contact)" if bold else None)
            if bold and mover is not None and hit["obstacle"] == mover.name:
                ax.add_patch(Circle(mover.position_at(hit["time"]), mover.radius, fc="none", ec="red", lw=1.2,
                                    zorder=8))
                _mark(ax, hit["position"], f"hit t={hit['time']:.1f} s", "red", dx=-60, dy=6)
        elif c is not None:
            ax.plot(*c["turn_position"], "^", mfc="white", mec=colour, ms=7, mew=1.5, zorder=9,
                    label="turn-away point (furthest advance)" if bold else None)
            ax.plot(*c["position"], "o", mfc="white", mec=colour, ms=7, mew=1.5, zorder=9,
                    label="closest approach (intruder disc then)" if bold else None)
            if bold:
                ax.add_patch(Circle(c["mover"], mover.radius, fc="none", ec=colour, lw=1.5, zorder=8))
                ax.plot(*np.array([c["position"], c["mover"]]).T, ":", color=colour, lw=1.2, zorder=8)
                _mark(ax, c["position"], f"closest t={c['time']:.1f} s\nd={c['centre_distance']:.2f} m",
                      colour, dx=10, dy=-22)
                _mark(ax, c["turn_position"], f"turn t={c['turn_time']:.1f} s", colour, dx=8, dy=-3)


def figure(results: list[dict], exp: int, path: Path) -> None:
    """Fig. 10 or 11: rows = distance mode, columns = (a) FCD over its frozen map and (b) FCDAPF over
    its map at the first planner tick (t ≈ 1.2 s, before the intruder starts at 1.46 s)."""
    scenario = load_scenario(EXPERIMENTS[exp])
    g = groups(results)
    norm = LogNorm(vmin=0.5, vmax=300.0)
    fig, axes = plt.subplots(2, 2, figsize=(11, 11), constrained_layout=True)
    image, legend = None, {}
    for row, mode in enumerate(MODES):
        for col, name in enumerate(("fcd", "fcdapf")):
            ax = axes[row, col]
            eps = sorted(g[(exp, name, mode)], key=lambda r: r["seed"])
            image = _draw_background(ax, eps[0]["map0"], scenario, norm)
            _draw_world(ax, scenario)
            if exp == 2:   # the other planner and A* for comparison, first seed only
                other = "fcdapf" if name == "fcd" else "fcd"
                for ref, style in ((other, "--"), ("astar", ":")):
                    r = min(g[(exp, ref, None if ref == "astar" else mode)], key=lambda r: r["seed"])
                    ax.plot(*r["track"].T, style, color=COLOURS[ref], lw=1.3, zorder=6,
                            label=f"{ref} (seed {r['seed']}) for comparison")
            _draw_runs(ax, eps, COLOURS[name], name, scenario)
            st = Counter(r["record"]["status"] for r in eps)
            times = [r["record"]["time_to_goal"] for r in eps if r["record"]["time_to_goal"] is not None]
            tg = f", mean t_goal {np.mean(times):.2f} s" if times else ""
            k = _gains(eps[0]["gains"])
            what = "FCD map A = R_G + Σ 1/R_O" if name == "fcd" else f"FCDAPF map F, k_a/k_rs/k_rd = {k}, t ≈ 1.2 s"
            ax.set_title(f"({'ab'[col]}) {name.upper()}, {mode} distance: "
                         f"{', '.join(f'{v}/{len(eps)} {s}' for s, v in st.items())}{tg}\n"
                         f"background: {what}", fontsize=9)
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                legend.setdefault(lab, h)
    fig.colorbar(image, ax=axes, shrink=0.5, label="cell weight (log scale; 300 = clip)")
    fig.legend(legend.values(), legend.keys(), loc="outside lower center", ncol=3, fontsize=8)
    what = "a static and a moving obstacle" if exp == 1 else "four static pillars"
    seeds = sorted(r["seed"] for r in g[(exp, "fcd", "centre")])
    fig.suptitle(f"Fig. {9 + exp} reproduction: experiment {exp} ({EXPERIMENTS[exp]}, {what}), MuJoCo closed "
                 f"loop, seeds {', '.join(map(str, seeds))}")
    fig.savefig(path, dpi=72)
    plt.close(fig)


# ------------------------------------------------------------------------------------------ the page

DOC = Path(__file__).resolve().parent.parent / "docs" / "paper-reproduction.md"

_DOC_INTRO = """\
# Reproducing the FCD / FCDAPF paper's experiments in MuJoCo

<!-- Written by benchmarks/paper_reproduction.py: do not edit by hand, change the script and rerun it.
     tests/test_paper_doc.py fails when this page and the code disagree. -->

The paper is "Quadrotor Path Planning Based On Modified Fuzzy Cell Decomposition Algorithm". Its §4 has
two experiments, each comparing FCD (fuzzy cell decomposition, §3.1–3.2) with FCDAPF (FCD plus the
modified potential field, §3.3–3.4):

| | paper | claims |
|---|---|---|
{exp1}
{exp2}

`benchmarks/paper_reproduction.py` flies both experiments and writes this page: every number on it
comes from one run of

```
{command}      # {n} episodes
```

## Method

- **Worlds.** Experiment 1 is the built-in scenario `paper-dynamic`, experiment 2 is `paper-static`
  (`quadplan/worlds/scenarios/*.toml`). The paper gives only the centres. The rest is ours: pillar radius
  0.5 m, an intruder of radius 0.3 m flying its straight track at 1.2 m/s from t = 1.46 s and halting at
  (1, 7). That timing was chosen so that the intruder crosses the diagonal y = x at (4.43, 4.43) at
  t = 6.22 s, which is when the ego, flying the diagonal at 1 m/s, gets there (measured in MuJoCo).
- **Flight.** Every episode is the full closed loop. The quad rests on the floor at the start, takes
  off to 1 m, then flies the planner's setpoints (20 Hz) through the cascaded controller and the four
  rotor actuators, with MuJoCo physics at 500 Hz. Collisions are MuJoCo contacts. Clearances come from
  `mj_geomDistance` (quad collision geometry to obstacle geometry). The episode ends at the first of
  success (within 0.3 m of the goal), collision, timeout (60 s) and stuck.
- **Seeds and gusts.** Seeds {seeds}. Each seed drives an Ornstein–Uhlenbeck gust force on the airframe
  ({gust} N std per horizontal axis, τ = 1 s). Nothing else is random.
- **Planners**, all with the paper's crisp rule base (Fig. 6, argmin of the eight neighbours), 0.1 m
  cells and the default grid following:
  - `fcd`: map A = R_G + Σ 1/R_O (Fig. 3), built once before take-off. The intruder stays, for FCD,
    where it stood at t = 0.
  - `fcdapf`: map F = k_a R_G + Σ k_rs/R_s + Σ k_rd/R_d (eqs. 7–10), rebuilt every tick from the
    observed obstacles. Its gains are the defaults of each distance mode (`cells.FCDAPF_GAINS`, the
    k_a/k_rs/k_rd column below).
  - `fcd-online` (ablation): FCD's map rebuilt every tick. This is exactly FCDAPF with the paper's
    unit gains k_a = k_rs = k_rd = 1: both compute the same sum in the same order.
  - `astar` (reference, a global grid planner with a pure-pursuit follower) and, in experiment 1,
    `straight` (no avoidance). `straight` checks that the intruder really meets the flown trajectory.
- **Distance modes.** `centre` is the paper's R_O, the distance from a cell to the obstacle's centre.
  `surface` (quadplan's default) is the distance to the footprint inflated by the quad's radius
  ({radius:g} m). Both modes are run for all three fuzzy planners.
- **Closest approach** is computed from the 50 Hz telemetry: the ego's centre against the intruder's
  centre (`d`, centre to centre; contact at d = {contact:.2f} m). The **turn-away point** is where the
  ego was nearest the goal before that closest approach, i.e. its furthest advance before it gave way.
- **No tuning.** No gain or parameter was changed for this page. The FCDAPF defaults were set earlier,
  by hand, with these experiments in view (see the docstring of `cells.FCDAPF_GAINS`). Where they
  agree with the paper, that is a consistency check, not independent evidence.

## Results

Summary over seeds {seeds}. Times are in s, lengths and clearances in m. "ratio" is path length /
`optimal_length` (the exact shortest path around the quad-inflated obstacles), averaged over the
successful episodes. A negative clearance is the penetration depth at contact.
"""

_PAPER_ROWS = {
    "exp1": "| 1 (Fig. 10) | start (1, 1), goal (9, 9), a static obstacle at (5, 7), a dynamic obstacle flying "
            "(9, 1) → (1, 7) | FCD collides with it \"at the position of (5, 5)\"; FCDAPF \"will avoid the "
            "moving obstacle … at the position of (4.5, 4.5)\" |",
    "exp2": "| 2 (Fig. 11) | start (1, 1), goal (9, 10), pillars at (3, 3), (3, 6), (6, 2.5), (6, 7) | both reach "
            "the goal; with FCDAPF \"the quadrotor rapidly moves to the goal position\" (faster than FCD) |",
}

_DOC_FIGURES = """\
### Fig. 10: experiment 1

![Fig. 10 reproduction](fig10-reproduction.png)

Rows: centre distance (top), surface distance (bottom). Columns: (a) FCD, over its frozen map; (b)
FCDAPF, over its map at the first planner tick (t ≈ 1.2 s, before the intruder starts at 1.46 s), so
the intruder's repulsion sits at its start (9, 1). The first seed is drawn bold, with 2 s marks; the
others are thin. The magenta dashed line is the intruder's track, with 2 s marks. A red x marks a
collision, with the intruder's disc at the moment of contact. Triangle = turn-away point, circle =
closest approach, with the intruder's disc at that moment (first seed). Pillars and discs are drawn to
scale. The grey scale is the map value (log, 300 = clip).

### Fig. 11: experiment 2

![Fig. 11 reproduction](fig11-reproduction.png)

Same layout. The dashed line is the other planner's first-seed track, the dotted line A*'s. In centre
mode the FCD and FCDAPF panels are identical when the maps are the same.
"""

_DOC_NOTES = """\
## What to keep in mind

- **The collision place in experiment 1 is our design.** The intruder's timing was fitted so that
  `straight` meets it at the crossing, and FCD flies that same diagonal. "FCD collides" is therefore a
  real finding: FCD's frozen map does not see the intruder move. "Near (5, 5)" is not a test of
  anything. The paper's (5, 5) also lies 0.8 m off the straight track (9, 1) → (1, 7), whose
  x = 5 point is (5, 4). Either its intruder does not fly a straight line or the point is approximate.
- **How FCDAPF avoids the intruder is not the paper's small swerve.** Compare its turn-away point and
  closest approach in the tables: the moving repulsion pushes it back and to the west, ahead of the
  intruder, along the intruder's own track; the intruder (1.2 m/s) is faster than the ego's 1 m/s
  cruise, and the closest approach comes about when the intruder halts at (1, 7). Whether it would
  also escape a mover that kept going was not tested.
- **FCDAPF may overhang the arena edge** on that escape: the map treats cells outside the arena as
  walls (value 300), with no inflation, and the arena has no physical wall in MuJoCo, so the quad's
  centre can come within its radius of the boundary. In a walled room of the same size such a route
  would touch the wall (not tested).
- **FCD's flights in experiment 1 are the same in both modes** as long as the discrete argmin picks the
  same diagonal cells until contact, whichever distance is used: compare the two FCD rows.
- **Centre-mode clearance on paper-static is thin**: in centre mode 1/R at contact is only 1/0.77 =
  1.3, a soft barrier (see the static clearance column).
"""


_DOC_SENSING = """\
Issue 15 asks what the two experiments become when the planner no longer sees every obstacle. Here
both are flown again by `fcd` and `fcdapf` (their default, surface distance; the oracle figures to
compare with are the `surface` rows above) under the conditions `range-2`, `range-3` and `range-5`:
an obstacle whose footprint is farther than R from the quad's centre is not in the planner's
observation (SPEC §6, `quadplan/flight/sensing.py`). Same seeds and gusts. What a planner remembers is its
own business:

- `fcd` builds its one-off map at reset from the obstacles within R of the start and never updates
  it. The climb is vertical, so the obstacles it observes at its first tick ("obstacles seen at
  take-off") are those of its map.
- `fcdapf` rebuilds its map every tick from what is within R now, and remembers nothing: an obstacle
  that leaves the range leaves the map.
"""


_DOC_PERCEPTION = """\
Issue 24 asks the same of a planner that sees through its own sensor. Here both experiments are flown
again by `fcd` and `fcdapf` (surface distance) under `depth`: a 64 x 48 depth camera on the quad's body
(87 x 58 deg, 8 m, 20 Hz, 1 cm per metre of range noise, 1 % dropout), whose returns build a voxel map
(`map.resolution`, {resolution:g} m) and whose unexplained returns are tracked (SPEC §8,
`quadplan/perception/pipeline.py`). The planner's obstacles are the map's occupied voxels merged into
boxes and the tracked movers as moving cylinders:
many more obstacles than the scenario's two or four ("map boxes + tracks at take-off"), each a sliver
of a surface, so planners that add a term per obstacle weigh a pillar by how much of it was seen. FCD's
one-off map is what the camera saw from the floor before take-off: at 4.5 cm above the floor every
return lies in the floor's voxel and is dropped, so its map is empty. Same seeds and gusts.
"""


def _md_rows(columns, rows) -> str:
    return md_table(columns, rows)


def render_doc(seeds: list[int], gust_std: float, summary: list[tuple], episodes: list[tuple],
               verdict: list[str], sensing: list[tuple] | None = None, sensing_verdict: list[str] | None = None,
               perception: list[tuple] | None = None, perception_verdict: list[str] | None = None) -> str:
    """The page docs/paper-reproduction.md from the run's tables and verdicts (strings or numbers as
    the tables print them); everything else on it is this script's text. `sensing`, `sensing_verdict`:
    the section under limited sensing (absent when None)."""
    span = f"{seeds[0]}–{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) else ", ".join(map(str, seeds))
    arg = f"{seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) else ",".join(map(str, seeds))
    intruder = load_scenario(EXPERIMENTS[1]).moving_obstacles[0]
    command = "python benchmarks/paper_reproduction.py --seeds " + arg
    if gust_std != EpisodeConfig().gust_std:
        command += f" --gust-std {gust_std:g}"
    n = len(episodes) + (len(sensing) * len(seeds) if sensing else 0) + (len(perception) * len(seeds) if perception
                                                                         else 0)
    intro = _DOC_INTRO.format(command=command, n=n, seeds=span, gust=f"{gust_std:g}",
                              radius=QUAD_RADIUS, contact=intruder.radius + QUAD_RADIUS, **_PAPER_ROWS)
    return (f"{intro}\n{_md_rows(SUMMARY_COLUMNS, summary)}\n\n"
            f"<details><summary>Per episode ({len(episodes)} rows)</summary>\n\n"
            f"{_md_rows(EPISODE_COLUMNS, episodes)}\n\n</details>\n\n{_DOC_FIGURES}\n## Verdicts\n\n"
            + "\n".join(f"- {v}" for v in verdict) + "\n\n" + _sensing_section(sensing, sensing_verdict)
            + _perception_section(perception, perception_verdict) + _DOC_NOTES)


def _sensing_section(rows: list[tuple] | None, verdict: list[str] | None) -> str:
    if rows is None:
        return ""
    return (f"## Under limited sensing\n\n{_DOC_SENSING}\n{_md_rows(SENSING_COLUMNS, rows)}\n\n"
            "### Verdicts under limited sensing\n\n" + "\n".join(f"- {v}" for v in verdict or ()) + "\n\n")


def _perception_section(rows: list[tuple] | None, verdict: list[str] | None) -> str:
    if rows is None:
        return ""
    from quadplan.perception.occupancy import DEFAULT_RESOLUTION

    intro = _DOC_PERCEPTION.format(resolution=DEFAULT_RESOLUTION)
    return (f"## Under perception\n\n{intro}\n{_md_rows(PERCEPTION_COLUMNS, rows)}\n\n"
            "### Verdicts under perception\n\n" + "\n".join(f"- {v}" for v in verdict or ()) + "\n\n")


def parse_doc(text: str) -> dict:
    """The inputs of `render_doc` read back from a page it wrote: seeds, gust_std, the two tables'
    rows (as strings) and the verdicts."""
    def rows(header: tuple) -> list[tuple]:
        head = "| " + " | ".join(header) + " |"
        lines = text.split("\n")
        k = lines.index(head) + 2
        out = []
        while k < len(lines) and lines[k].startswith("| "):
            out.append(tuple(lines[k][2:-2].split(" | ")))
            k += 1
        return out

    command = text.split("python benchmarks/paper_reproduction.py --seeds ", 1)[1].split("  ", 1)[0].split()
    seeds = parse_seeds(command[0])
    gust = float(command[2]) if len(command) > 2 else EpisodeConfig().gust_std
    def bullets(heading: str) -> list[str] | None:
        if heading not in text:
            return None
        body = text.split(heading, 1)[1].split("\n\n", 1)[0]
        return [line[2:] for line in body.split("\n")]

    sensing = "| " + " | ".join(SENSING_COLUMNS) + " |" in text
    perception = "| " + " | ".join(PERCEPTION_COLUMNS) + " |" in text
    return {"seeds": seeds, "gust_std": gust, "summary": rows(SUMMARY_COLUMNS), "episodes": rows(EPISODE_COLUMNS),
            "verdict": bullets("\n## Verdicts\n\n"), "sensing": rows(SENSING_COLUMNS) if sensing else None,
            "sensing_verdict": bullets("\n### Verdicts under limited sensing\n\n"),
            "perception": rows(PERCEPTION_COLUMNS) if perception else None,
            "perception_verdict": bullets("\n### Verdicts under perception\n\n")}


# --------------------------------------------------------------------------------------------- main

def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--seeds", default="0-4", help="seeds, e.g. 0-4 or 0,2,5")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/out/paper"), help="output directory")
    ap.add_argument("--gust-std", type=float, default=EpisodeConfig().gust_std,
                    help="gust force std per horizontal axis, N (0 = calm)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    ap.add_argument("--doc", default=str(DOC), help="the page to (re)write, with its figures beside it; '' = none")
    args = ap.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    jobs = [(exp, p, mode, s, args.gust_std) for exp, p, mode in configurations() for s in seeds]
    jobs += sensing_jobs(seeds, args.gust_std) + perception_jobs(seeds, args.gust_std)
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            flown = list(pool.map(run_one, jobs))
    else:
        flown = [run_one(j) for j in jobs]
    results = [r for r in flown if r["condition"] == "oracle"]
    perceived = [r for r in flown if r["condition"] in PERCEPTION]
    sensing = [r for r in flown if r["condition"] not in ("oracle", *PERCEPTION)]

    args.out.mkdir(parents=True, exist_ok=True)
    head = (f"Paper reproduction: seeds {seeds}, gusts {args.gust_std:g} N std (tau 1 s), "
            f"{len(results)} MuJoCo episodes. Distances: centre = the paper's R_O to the obstacle centre, "
            f"surface = to the footprint inflated by the quad radius. Gains k_a/k_rs/k_rd; "
            f"FCD and fcd-online have unit gains.")
    ep_rows, sum_rows, verdict = episode_rows(results), summary_rows(results), verdicts(results)
    sense_rows, sense_verdict = sensing_rows(sensing), sensing_verdicts(sensing, results)
    perc_rows, perc_verdict = perception_rows(perceived), perception_verdicts(perceived, results)
    print(head, "\n\nPer episode:\n" + text_table(EPISODE_COLUMNS, ep_rows))
    print("\nSummary over seeds:\n" + text_table(SUMMARY_COLUMNS, sum_rows))
    print("\nVerdicts:\n" + "\n".join(f"- {v}" for v in verdict))
    print("\nUnder limited sensing:\n" + text_table(SENSING_COLUMNS, sense_rows))
    print("\n" + "\n".join(f"- {v}" for v in sense_verdict))
    print("\nUnder perception:\n" + text_table(PERCEPTION_COLUMNS, perc_rows))
    print("\n" + "\n".join(f"- {v}" for v in perc_verdict))

    for exp in EXPERIMENTS:
        figure(results, exp, args.out / f"fig{9 + exp}-reproduction.png")
    (args.out / "report.md").write_text(
        f"{head}\n\n## Summary over seeds\n\n{md_table(SUMMARY_COLUMNS, sum_rows)}\n\n## Per episode\n\n"
        f"{md_table(EPISODE_COLUMNS, ep_rows)}\n\n## Verdicts\n\n" + "\n".join(f"- {v}" for v in verdict) + "\n\n"
        f"## Under limited sensing\n\n{md_table(SENSING_COLUMNS, sense_rows)}\n\n"
        + "\n".join(f"- {v}" for v in sense_verdict) + "\n\n"
        f"## Under perception\n\n{md_table(PERCEPTION_COLUMNS, perc_rows)}\n\n"
        + "\n".join(f"- {v}" for v in perc_verdict) + "\n")
    keep = [{k: v for k, v in r.items() if k not in ("track", "track_t", "map0")}
            for r in results + sensing + perceived]
    (args.out / "episodes.json").write_text(json.dumps(keep, indent=1, default=float))
    print(f"\nwrote {args.out}/report.md, episodes.json, fig10-reproduction.png, fig11-reproduction.png")
    if args.doc:
        doc = Path(args.doc)
        doc.parent.mkdir(parents=True, exist_ok=True)
        for exp in EXPERIMENTS:
            figure(results, exp, doc.parent / f"fig{9 + exp}-reproduction.png")
        doc.write_text(render_doc(seeds, args.gust_std, sum_rows, ep_rows, verdict, sense_rows, sense_verdict,
                                  perc_rows, perc_verdict))
        print(f"wrote {doc} and its figures")


if __name__ == "__main__":
    main()
