"""A sweep's tables, statistics and figures, from its `episodes.jsonl` alone.

One module a job: `statistics` (intervals and tests), `tables` (the episodes table, aggregation,
summary.md), `figures` (plots/), `section` (a 3-D world's side view: where obstacles cut the vertical
plane through start and goal); this module reads a results directory and writes them all.

`generate(DIR)` writes `episodes.csv`, `episodes.parquet`, `summary.md` and `plots/*.png`; `quadplan
bench` calls it at the end of a sweep, and `python -m quadplan.outputs.report DIR` reruns it on any sweep
directory (after a resume, or after changing this file).

See `quadplan.outputs.report.statistics` for the statistics and `quadplan.outputs.report.tables` for conditions.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import os
import sys
from pathlib import Path

from quadplan.common.text import slug
from quadplan.outputs.report.figures import *  # noqa: F403 - the report's names, also as quadplan.outputs.report.*
from quadplan.outputs.report.figures import (
    _colours,
    load_world,
    plot_degradation,
    plot_difficulty,
    plot_success,
    plot_times,
    plot_trajectories,
)
from quadplan.outputs.report.statistics import *  # noqa: F403 - the report's names, also as quadplan.outputs.report.*
from quadplan.outputs.report.statistics import natural_key
from quadplan.outputs.report.tables import *  # noqa: F403 - the report's names, also as quadplan.outputs.report.*
from quadplan.outputs.report.tables import (
    ORACLE,
    REFERENCE_PLANNER,
    ReportError,
    _ordered_planners,
    aggregate,
    condition_of,
    condition_table,
    degradation_groups,
    difficulty_keys,
    episodes_frame,
    generated_families,
    load_records,
    summary_markdown,
    three_d_families,
)

os.environ.setdefault("MUJOCO_GL", "disable")

# ----------------------------------------------------------------------------------------- top level

def write_tables(out: Path, records: list[dict]) -> None:
    """episodes.csv and episodes.parquet, written atomically."""
    from quadplan.sweeps.episodelog import atomic_write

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
    from quadplan.sweeps.episodelog import atomic_write, read_run_json, scenario_file_name

    out = Path(out)
    records = load_records(out)
    run = read_run_json(out)   # checked (a bad one is one line), never read without a bound
    written = {}
    write_tables(out, records)
    written["csv"], written["parquet"] = out / "episodes.csv", out / "episodes.parquet"
    reference = choose_reference(records, run, baseline)
    stats = aggregate(records)     # once: the bootstrap intervals are most of the statistics' cost
    three_d = three_d_families(records, lambda ref: load_world(out, ref))
    atomic_write(out / "summary.md", summary_markdown(records, run, reference, stats, three_d).encode())
    written["summary"] = out / "summary.md"
    if plots and records:
        from quadplan.common import safeio

        pdir = safeio.make_dir(out / "plots")   # a real directory: not a link to somewhere else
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
            suffix = "" if cond == ORACLE else "__" + slug(cond)
            name = "trajectory_" + slug(label) + suffix + ".png"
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
        if difficulty_keys(records):
            figures.append((plot_difficulty, (records, pdir / "success_vs_difficulty.png", colours),
                            "success against difficulty figure"))
        _draw(figures, workers)
        written["plots"] = pdir
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m quadplan.outputs.report",
                                 description="Regenerate episodes.csv/.parquet, summary.md and plots/ of a "
                                 "`quadplan bench` directory from its episodes.jsonl.")
    ap.add_argument("out", metavar="DIR", help="the sweep directory (quadplan bench --out)")
    ap.add_argument("--no-plots", action="store_true", help="tables and summary only")
    ap.add_argument("--all-trajectories", action="store_true", help=f"a trajectory figure for every generated "
                    f"world too (default: the first {TRAJECTORY_WORLDS} of each family, every fixed scenario)")
    ap.add_argument("--baseline", metavar="SPEC", help="planner the paired comparisons are made against "
                    "(default: the sweep's --baseline, else fcdapf when it ran, else the first planner)")
    args = ap.parse_args(argv)
    from quadplan.common.safeio import UnsafeFile, os_error_text
    from quadplan.sweeps.episodelog import EPISODES, BenchError

    out = Path(args.out)
    if not (out / EPISODES).exists():
        print(f"error: {out}: no {EPISODES} here (not a quadplan bench directory)", file=sys.stderr)
        return 2
    try:
        written = generate(out, plots=not args.no_plots, baseline=args.baseline,
                           all_trajectories=args.all_trajectories)
    except (BenchError, ReportError, UnsafeFile) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:    # a read-only directory, a full disk
        print(f"error: {out}: cannot write the report: {os_error_text(e)}", file=sys.stderr)
        return 2
    for path in written.values():
        print(path)
    return 0
