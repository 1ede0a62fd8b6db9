"""The forest study and the dodge study (issue 23): how planners fare in seeded 3-D worlds, with intervals.

Forest: success rate, collision rate, time to goal and ∫‖j‖² dt against the forest family's tree
`spacing` × the planners' commanded `speed`, one generated world per seed (`forest[spacing=S]:0-{N-1}`),
each world flown once per (planner, speed). Dodge: success and collision rate against the dodge family's
`level` (easy, medium, hard) at the planners' default speed.

The episodes are run by the sweep machinery (`quadplan.sweeps`: worker processes, the durable log
episodes.jsonl, run.json); a killed run loses nothing, and the same command again continues it (the
finished episodes of --out are reused, checked to be the same experiment). The page --doc (default
docs/forest-study.md) and its figures are written from those records alone (`render_doc`); the page is
this script's output, never edited by hand.

    python benchmarks/forest_study.py --quick                      # a small run, minutes
    python benchmarks/forest_study.py --planners astar3d,fcdapf --worlds 20 --workers 2
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from pathlib import Path

import matplotlib
import numpy as np

from quadplan.outputs.report.statistics import CONFIDENCE, bootstrap_median_ci, wilson_interval
from quadplan.planners import make_planner
from quadplan.sweeps.bench import BenchError, check_out_dir, has_results, plan_sweep, read_episodes, run_sweep
from quadplan.sweeps.episodelog import read_run_json
from quadplan.worlds.scenario import expand_scenario_refs

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PLANNERS = ("astar3d", "thetastar3d", "minsnap", "apf3d", "mppi", "fcdapf", "astar")
OPTIONAL_PLANNERS = ("dstar-lite3d", "vo3d")   # studied too once they are registered
TWO_D = ("fcdapf", "astar")
SPACINGS = (2.5, 3.0, 4.0, 6.0)    # m: the forest family allows [2, 8]; 2.5 is dense, 6 sparse
SPEEDS = (1.0, 2.0, 3.0, 4.0)      # m/s: heading-mode planners track 4 (3.9 m/s measured), see the page
LEVELS = ("easy", "medium", "hard")
WORLDS = 20                        # per cell: a 20/20 success says "above 84 %"
QUICK = {"planners": "astar3d,fcdapf", "spacings": "3,6", "speeds": "1,3", "worlds": 3, "levels": "easy,hard",
         "dodge_worlds": 3}
DOC = Path(__file__).resolve().parent.parent / "docs" / "forest-study.md"
FOREST_FIGURE = "images/forest-study.png"     # relative to the page
DODGE_FIGURE = "images/dodge-study.png"


def default_planners() -> list[str]:
    from quadplan.planners import planner_names

    names = set(planner_names())
    return [p for p in PLANNERS + OPTIONAL_PLANNERS if p in names]


def _floats(text: str, option: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise BenchError(f"{option}: {text!r}: expected comma-separated numbers") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise BenchError(f"{option}: {text!r}: expected comma-separated finite numbers")
    return list(dict.fromkeys(values))


def _label(planner: str, speed: float | None) -> str:
    spec = planner if speed is None else f"{planner}[speed={speed:g}]"
    try:
        return make_planner(spec).label
    except KeyError as e:
        raise BenchError(f"--planners: {e.args[0]}") from None
    except ValueError as e:    # a SpecError: a speed out of the planner's range
        raise BenchError(f"--speeds: {e}") from None


def _world_label(family: str, key: str, value) -> str:
    """The normalised family label of `family[key=value]` (defaults dropped), as the records name it."""
    ref = f"{family}[{key}={value:g}]:0" if isinstance(value, float) else f"{family}[{key}={value}]:0"
    return expand_scenario_refs([ref], None)[0][0].rpartition(":")[0]


# ------------------------------------------------------------------------------------------ running

def run_study(name: str, planners: dict[str, tuple], worlds: dict[str, object], n: int, out: Path,
              workers: int, progress: str) -> tuple[dict, float]:
    """Fly every planner label on worlds `FAMILY_LABEL:0-(n-1)` for each family label into `out` (resumed
    when it holds an earlier run); returns the records by key and the wall time over all sessions (s)."""
    refs = [f"{fam}:0-{n - 1}" for fam in worlds]
    sweep = plan_sweep(planners=list(planners), scenarios=refs, seeds="0", baseline=next(iter(planners)))
    resume = has_results(out)
    check_out_dir(out, resume)
    print(f"{name}: {len(sweep.jobs)} episodes into {out}" + (" (resuming)" if resume else ""), file=sys.stderr)
    result = run_sweep(sweep, out, workers=workers, resume=resume, progress=progress,
                       command=shlex.join(sys.argv))
    if result.interrupted or result.lost:
        raise SystemExit(f"{name}: interrupted ({result.lost or 'Ctrl-C'}); run the same command to continue")
    info = read_run_json(out) or {}
    wall = sum(s.get("duration_s") or 0.0 for s in [*info.get("previous_sessions", []), info])
    wanted = {j.key for j in sweep.jobs}
    return {k: r for k, r in read_episodes(out).items() if k in wanted}, wall


def _episode_time(records: dict) -> float:
    return sum(r.get("wall_time") or 0.0 for r in records.values())


# ------------------------------------------------------------------------------------------ statistics

def cell(recs: list[dict]) -> dict:
    """The four figures of one cell: success and collision counts with Wilson intervals; the medians of
    time to goal and of ∫‖j‖² dt over the successful episodes with percentile-bootstrap intervals; and
    the median of the episodes' maximum speed (what the commanded speed became)."""
    n = len(recs)
    ok = [r for r in recs if r["status"] == "success"]
    hits = sum(r["status"] == "collision" for r in recs)
    times = [r["time_to_goal"] for r in ok]
    jerks = [r["jerk_integral"] for r in ok if r["jerk_integral"] is not None]
    return {"n": n, "success": len(ok), "success_ci": wilson_interval(len(ok), n), "collision": hits,
            "collision_ci": wilson_interval(hits, n),
            "time": float(np.median(times)) if times else math.nan, "time_ci": bootstrap_median_ci(times),
            "jerk": float(np.median(jerks)) if jerks else math.nan, "jerk_ci": bootstrap_median_ci(jerks),
            "max_speed": float(np.median(speeds)) if (speeds := [r["max_speed"] for r in recs
                                                                 if r["max_speed"] is not None]) else math.nan}


def cells(records: dict, rows: list[tuple], cols: list[tuple]) -> dict:
    """{(row value, column value): cell} where rows are (value, planner label) and cols (value, family
    label) pairs picked out of the records."""
    out = {}
    for rv, plabel in rows:
        for cv, flabel in cols:
            recs = [r for r in records.values() if r["planner"] == plabel and r["family"] == flabel]
            out[(rv, cv)] = cell(recs)
    return out


# ------------------------------------------------------------------------------------------ the page

def _rate(k: int, n: int, ci) -> str:
    return "—" if n == 0 else f"{k}/{n} = {k / n:.0%} [{ci[0]:.0%}, {ci[1]:.0%}]"


def _median(x: float, ci, fmt: str) -> str:
    return "—" if not math.isfinite(x) else f"{x:{fmt}} [{ci[0]:{fmt}}, {ci[1]:{fmt}}]"


FOREST_COLUMNS = ("planner", "spacing m", "speed m/s", "success [95 % CI]", "collision [95 % CI]",
                  "time to goal s, median [CI]", "∫‖j‖² dt m²/s⁵, median [CI]", "max speed m/s, median")
DODGE_COLUMNS = ("planner", "level", "success [95 % CI]", "collision [95 % CI]", "time to goal s, median [CI]")


def forest_rows(table: dict, planners: list[str], spacings: list[float], speeds: list[float]) -> list[tuple]:
    rows = []
    for p in planners:
        for s in spacings:
            for v in speeds:
                c = table[((p, v), s)]
                rows.append((p, f"{s:g}", f"{v:g}", _rate(c["success"], c["n"], c["success_ci"]),
                             _rate(c["collision"], c["n"], c["collision_ci"]), _median(c["time"], c["time_ci"], ".1f"),
                             _median(c["jerk"], c["jerk_ci"], ".0f"),
                             "—" if not math.isfinite(c["max_speed"]) else f"{c['max_speed']:.2f}"))
    return rows


def dodge_rows(table: dict, planners: list[str], levels: list[str]) -> list[tuple]:
    rows = []
    for p in planners:
        for lv in levels:
            c = table[(p, lv)]
            rows.append((p, lv, _rate(c["success"], c["n"], c["success_ci"]),
                         _rate(c["collision"], c["n"], c["collision_ci"]), _median(c["time"], c["time_ci"], ".1f")))
    return rows


def md_table(columns, rows) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    return "\n".join(lines + ["| " + " | ".join(map(str, r)) + " |" for r in rows])


def _errorbar(ax, x, table_cells, label, **kw):
    k = np.array([c["success"] for c in table_cells], dtype=float)
    n = np.array([c["n"] for c in table_cells], dtype=float)
    rate = np.divide(k, n, out=np.full_like(k, np.nan), where=n > 0)
    lo = np.array([c["success_ci"][0] for c in table_cells])
    hi = np.array([c["success_ci"][1] for c in table_cells])
    ax.errorbar(x, 100 * rate, yerr=100 * np.array([rate - lo, hi - rate]), capsize=3, marker="o", label=label, **kw)


def forest_figure(table: dict, planners: list[str], spacings: list[float], speeds: list[float], path: Path):
    fig, axes = plt.subplots(1, len(spacings), figsize=(3.2 * len(spacings) + 1.5, 3.4), sharey=True, squeeze=False)
    for ax, s in zip(axes[0], spacings, strict=True):
        for j, p in enumerate(planners):
            shift = (j - (len(planners) - 1) / 2) * 0.04 * (max(speeds) - min(speeds) or 1)   # bars side by side
            _errorbar(ax, np.array(speeds) + shift, [table[((p, v), s)] for v in speeds], p,
                      linestyle="--" if p in TWO_D else "-")
        ax.set_title(f"spacing {s:g} m")
        ax.set_xlabel("commanded speed, m/s")
        ax.set_xticks(speeds)
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success rate, % (95 % Wilson)")
    axes[0][-1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def dodge_figure(table: dict, planners: list[str], levels: list[str], path: Path):
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    x = np.arange(len(levels), dtype=float)
    for j, p in enumerate(planners):
        _errorbar(ax, x + (j - (len(planners) - 1) / 2) * 0.05, [table[(p, lv)] for lv in levels], p,
                  linestyle="--" if p in TWO_D else "-")
    ax.set_xticks(x, levels)
    ax.set_xlabel("dodge level")
    ax.set_ylabel("success rate, % (95 % Wilson)")
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


_INTRO = """\
# The forest study and the dodge study

<!-- Written by benchmarks/forest_study.py: do not edit by hand, change the script and rerun it.
     tests/test_forest_study.py checks that a page it writes holds its records' numbers. -->

Every number and figure on this page comes from one run of

```
{command}
```

{counts} Wall time: {wall}. Elapsed is the sweep's own measure summed over the sessions of its results
directory (a directory resumed with more planners counts their sessions too); episode time is the sum
of the records' `wall_time` (each episode's own, without worker start-up), on this machine's {cpus}
shared cores.

## Method

- **Worlds.** Forest: the generated family `forest[spacing=S]` (trees of varied radius and height,
  Poisson-disc spaced at mean nearest-neighbour distance S, in a 24 × 14 × 6 m arena), worlds
  `forest[spacing=S]:0` … `:{last_forest}` for each spacing S. Dodge: `dodge[level=L]:0` … `:{last_dodge}`
  (balls thrown across the route when the nominal ego gets there). Each world is flown once per
  planner configuration, with the world's seed as the episode seed (gusts); the worlds are the
  independent units.
- **Flight.** Full closed loop in MuJoCo: take-off, the planner's setpoints at 20 Hz, the cascaded
  controller, rotor actuators, 500 Hz physics; the episode ends at success, collision, timeout or stuck
  (`quadplan.flight.sim.EpisodeConfig` defaults). Episodes run through the sweep executor
  (`quadplan.sweeps`), whose log holds every record.
- **Planners** with their defaults, the forest ones at `speed` = {speeds} m/s. {planner_note}
  The 2-D planners (`{two_d}`, dashed in the figures) fly at their cruise altitude and see the 3-D
  world's planar cut (`planar_view`).
- **Speeds.** The controller limits the velocity of position and trajectory setpoints to
  `Gains.v_max_xy` = {v_max:g} m/s; heading (velocity) setpoints are flown as commanded, within the
  30° tilt limit. Measured on `forest[spacing=8]:0` before the study: `astar3d[speed=4]` reached a
  maximum speed of 3.9 m/s and `fcdapf[speed=3]` 3.05 m/s, while `minsnap[speed=3]` reached only
  1.5 m/s (its trajectory setpoints are within v_max_xy and its own acceleration limits). The
  commanded speed is therefore an upper bound; the table's last column (the median over the cell's
  episodes of the maximum speed flown) shows what each planner made of it.
- **Metrics.** Success and collision: the episode's status. Time to goal: sim time at success.
  ∫‖j‖² dt: the record's `jerk_integral` (jerk from the 50 Hz telemetry's velocity differences, from
  take-over to the end). Times and jerk are taken over the successful episodes only.
- **Intervals** ({conf:.0%}): success and collision rates with Wilson score intervals
  (`statistics.wilson_interval`: the worlds are independent, one episode each); time to goal and
  ∫‖j‖² dt as medians (they are skewed) with percentile-bootstrap intervals
  (`statistics.bootstrap_median_ci`, 4000 resamples, fixed seed). A cell with no success shows `—`.
"""


def render_doc(*, command: str, cpus: int, forest: dict | None, dodge: dict | None) -> str:
    """The page from the studies' tables. `forest`: {table, planners, spacings, speeds, worlds, wall,
    episodes}; `dodge`: {table, planners, levels, worlds, wall, episodes}; either may be None (not run)."""
    from quadplan.flight.control import Gains

    parts, walls = [], []
    if forest:
        parts.append(f"Forest: {len(forest['planners'])} planners × {len(forest['spacings'])} spacings × "
                     f"{len(forest['speeds'])} speeds × {forest['worlds']} worlds = {forest['episodes']} episodes.")
        walls.append(f"forest {forest['wall'] / 60:.1f} min elapsed, {forest['episode_time'] / 60:.1f} min of episodes")
    if dodge:
        parts.append(f"Dodge: {len(dodge['planners'])} planners × {len(dodge['levels'])} levels × "
                     f"{dodge['worlds']} worlds = {dodge['episodes']} episodes.")
        walls.append(f"dodge {dodge['wall'] / 60:.1f} min elapsed, {dodge['episode_time'] / 60:.1f} min of episodes")
    planners = (forest or dodge)["planners"]
    missing = [p for p in OPTIONAL_PLANNERS if p not in planners and p not in default_planners()]
    left_out = [p for p in default_planners() if p not in planners]
    note = (f"Studied: {', '.join(f'`{p}`' for p in planners)}"
            + (f"; registered but not in this run: {', '.join(f'`{p}`' for p in left_out)}" if left_out else "")
            + (f"; not registered when this ran: {', '.join(f'`{p}`' for p in missing)}." if missing else "."))
    text = _INTRO.format(
        command=command, counts=" ".join(parts), wall=", ".join(walls), cpus=cpus,
        last_forest=(forest["worlds"] - 1) if forest else "—", last_dodge=(dodge["worlds"] - 1) if dodge else "—",
        speeds=", ".join(f"{v:g}" for v in forest["speeds"]) if forest else "—", planner_note=note,
        two_d="`, `".join(p for p in planners if p in TWO_D), v_max=Gains().v_max_xy, conf=CONFIDENCE)
    if forest:
        text += (f"\n## Forest: success against speed, per spacing\n\n![forest study]({FOREST_FIGURE})\n\n"
                 "Success rate with its 95 % Wilson interval; one panel per tree spacing, one line per planner "
                 "(points of one speed set side by side).\n\n"
                 + md_table(FOREST_COLUMNS, forest_rows(forest["table"], forest["planners"], forest["spacings"],
                                                        forest["speeds"])) + "\n")
    if dodge:
        text += (f"\n## Dodge: success against level\n\n![dodge study]({DODGE_FIGURE})\n\n"
                 "At each planner's default speed.\n\n"
                 + md_table(DODGE_COLUMNS, dodge_rows(dodge["table"], dodge["planners"], dodge["levels"])) + "\n")
    return text


def parse_table(text: str, columns: tuple) -> list[tuple]:
    """The rows of the page's table with these columns, as strings."""
    lines = text.split("\n")
    k = lines.index("| " + " | ".join(columns) + " |") + 2
    rows = []
    while k < len(lines) and lines[k].startswith("| "):
        rows.append(tuple(lines[k][2:-2].split(" | ")))
        k += 1
    return rows


# --------------------------------------------------------------------------------------------- main

HELP = """\
Forest study: every planner (at each --speeds value) on --worlds generated worlds of each forest
--spacings value; dodge study: every planner (default speed) on --dodge-worlds worlds of each --levels
value. Episodes go to OUT/forest and OUT/dodge (episodes.jsonl, run.json, scenarios/, as `quadplan bench`
writes them); running the same command again continues an interrupted run. The page --doc and its
figures (docs/images/forest-study.png, dodge-study.png beside it) are then written from the records.
--quick: a small configuration (astar3d and fcdapf, spacings 3 and 6, speeds 1 and 3, 3 worlds;
dodge easy and hard, 3 worlds), a few minutes; its page goes to OUT/forest-study.md unless --doc is given."""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=HELP,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--planners", help="comma-separated planner names (default: the 3-D planners registered "
                    f"among {', '.join(PLANNERS[:5] + OPTIONAL_PLANNERS)}, and {', '.join(TWO_D)})")
    ap.add_argument("--spacings", help=f"forest tree spacings, m (default {','.join(f'{s:g}' for s in SPACINGS)})")
    ap.add_argument("--speeds", help=f"commanded speeds, m/s (default {','.join(f'{v:g}' for v in SPEEDS)})")
    ap.add_argument("--worlds", type=int, help=f"forest worlds per cell (default {WORLDS})")
    ap.add_argument("--levels", help=f"dodge levels (default {','.join(LEVELS)}); '' skips the dodge study")
    ap.add_argument("--dodge-worlds", type=int, help=f"dodge worlds per level (default {WORLDS})")
    ap.add_argument("--skip-forest", action="store_true", help="run the dodge study alone")
    ap.add_argument("--quick", action="store_true", help="a small run (see below); explicit options override it")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/out/forest-study"), help="results directory")
    ap.add_argument("--doc", help=f"the page to write (default {DOC}; with --quick OUT/forest-study.md); "
                    "'' = none")
    ap.add_argument("--progress", choices=("bar", "log", "none"), default="bar")
    args = ap.parse_args(argv)
    try:
        return _main(args, argv)
    except BenchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def _main(args, argv) -> int:
    import os

    quick = QUICK if args.quick else {}

    def opt(name, default):
        value = getattr(args, name)
        return value if value is not None else quick.get(name, default)

    names = opt("planners", None)
    planners = default_planners() if names is None else [p for p in names.split(",") if p]
    spacings = _floats(str(opt("spacings", ",".join(map(str, SPACINGS)))), "--spacings")
    speeds = _floats(str(opt("speeds", ",".join(map(str, SPEEDS)))), "--speeds")
    levels_text = opt("levels", ",".join(LEVELS))
    levels = [lv for lv in levels_text.split(",") if lv]
    worlds, dodge_worlds = opt("worlds", WORLDS), opt("dodge_worlds", WORLDS)
    for name, n in (("--worlds", worlds), ("--dodge-worlds", dodge_worlds)):
        if n < 1:
            raise BenchError(f"{name}: {n}: need at least 1")
    for p in planners:
        try:
            make_planner(p)
        except KeyError as e:
            raise BenchError(f"--planners: {e.args[0]}") from None
    doc = Path(args.doc) if args.doc else None if args.doc == "" else (
        args.out / "forest-study.md" if args.quick else DOC)
    t0 = time.perf_counter()
    forest = dodge = None
    if not args.skip_forest:
        labels = {_label(p, v): (p, v) for p in planners for v in speeds}
        fams = {_world_label("forest", "spacing", s): s for s in spacings}
        records, wall = run_study("forest", labels, fams, worlds, args.out / "forest", args.workers, args.progress)
        table = cells(records, [((p, v), lb) for lb, (p, v) in labels.items()],
                      [(s, fl) for fl, s in fams.items()])
        forest = {"table": table, "planners": planners, "spacings": spacings, "speeds": speeds, "worlds": worlds,
                  "wall": wall, "episodes": len(records), "episode_time": _episode_time(records)}
    if levels:
        labels = {_label(p, None): (p, None) for p in planners}
        fams = {_world_label("dodge", "level", lv): lv for lv in levels}
        records, wall = run_study("dodge", labels, fams, dodge_worlds, args.out / "dodge", args.workers,
                                  args.progress)
        table = cells(records, [(p, lb) for lb, (p, _) in labels.items()], [(lv, fl) for fl, lv in fams.items()])
        dodge = {"table": table, "planners": planners, "levels": levels, "worlds": dodge_worlds, "wall": wall,
                 "episodes": len(records), "episode_time": _episode_time(records)}
    if forest is None and dodge is None:
        raise BenchError("--skip-forest: and no --levels: nothing to run")
    print(f"flown in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if doc is not None:
        if forest:
            forest_figure(forest["table"], planners, spacings, speeds, doc.parent / FOREST_FIGURE)
        if dodge:
            dodge_figure(dodge["table"], planners, levels, doc.parent / DODGE_FIGURE)
        command = "python benchmarks/forest_study.py " + shlex.join(argv if argv is not None else sys.argv[1:])
        doc.parent.mkdir(parents=True, exist_ok=True)
        doc.write_text(render_doc(command=command.rstrip(), cpus=os.cpu_count() or 1, forest=forest, dodge=dodge))
        print(f"wrote {doc} and its figures", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
