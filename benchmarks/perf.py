"""Performance of the whole stack, measured side by side in one run, against the targets of issues 8 and 13.

    python benchmarks/perf.py [--planners straight,fcdapf,...] [--repeat 3] [--sweep-repeat 2] [--quick]
                               [--suite-seeds 0-4] [--rss-episodes 3000] [--rss-seconds 180] [--json out.json]

1. raw `mj_step` on the paper-static world vs whole closed-loop episodes of every planner (ratio);
2. the fast fuzzy path vs skfuzzy's ControlSystemSimulation per decision (benchmarks/fuzzy_speed.py);
3. the fcdapf planner tick at cell sizes 0.2, 0.1, 0.05, 0.025 m (benchmarks/fuzzy_speed.py);
4. recording on vs off (benchmarks/recording_cost.py);
5. sweep throughput of the default suite with 1 and 2 workers (benchmarks/sweep_throughput.py);
6. suite efficiency: the default suite's physics steps over its episode wall time, as a fraction of raw
   `mj_step` on each episode's own world (sum of steps / raw rate over sum of wall times), and the median
   ratio per planner x family;
7. a worker's memory: resident set size at the start and end of a long run of short episodes.

Physics is cheap (MuJoCo steps this airframe at a few hundred thousand steps per second from Python),
so the cost of an episode is ours: controller, planner, observation, metrics. Every figure is
measured side by side in one run and reported as a ratio to the raw `mj_step` rate on the same world,
because the machines are shared and noisy: absolute numbers drift, ratios much less.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

import mujoco  # noqa: E402

from quadplan.flight.sim import EpisodeConfig, run_episode  # noqa: E402
from quadplan.planners import planner_names  # noqa: E402
from quadplan.worlds.scenario import load_scenario  # noqa: E402
from quadplan.worlds.world import build_world  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fuzzy_speed  # noqa: E402
import recording_cost  # noqa: E402
import sweep_throughput  # noqa: E402

TARGETS = {"fcdapf_ratio": 0.5, "fuzzy_speedup": 1000.0, "tick_flatness": 1.5, "recording": 1.3,
           "sweep_scaling": 1.7, "suite_efficiency": 0.4, "worst_planner_family": 0.25, "rss_growth_mb": 10.0}
AT_LEAST = {"fcdapf_ratio", "fuzzy_speedup", "sweep_scaling", "suite_efficiency", "worst_planner_family"}


def raw_steps_per_second(scenario, steps: int = 20000) -> float:
    """mj_step alone on the scenario's world, the quad hovering in mid-air at its rotors' hover thrust."""
    w = build_world(scenario)
    m, d = w.model, w.data
    d.qpos[w.qpos_adr + 2] = scenario.altitude
    hover = w.model.body_subtreemass[w.quad_body] * 9.81 / 4
    d.ctrl[w.actuators] = hover
    d.act[[m.actuator_actadr[a] for a in w.actuators]] = hover
    mujoco.mj_forward(m, d)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return steps / (time.perf_counter() - t0)


def episode_steps_per_second(scenario, planner: str, seed: int = 0) -> tuple[float, dict]:
    """A whole closed-loop episode (controller, planner, observation, metrics; recording off)."""
    rec = run_episode(scenario, planner, seed=seed, config=EpisodeConfig()).record
    steps = rec["sim_time"] / 0.002
    return steps / rec["wall_time"], rec


def episode_table(scenario, planners, repeat: int) -> tuple[float, list[dict]]:
    """Per planner, `repeat` alternating pairs (raw `mj_step`, episode); the ratio is best over best, the
    runs least disturbed by other load on the machine, measured moments apart."""
    raws, rows = [], []
    for name in planners:
        raw, rates, rec = [], [], None
        for _ in range(repeat):
            raw.append(raw_steps_per_second(scenario))
            r, rec = episode_steps_per_second(scenario, name)
            rates.append(r)
        raws += raw
        rate = max(rates)
        rows.append({"planner": name, "status": rec["status"], "sim_time": rec["sim_time"],
                     "steps_per_s": rate, "ratio_to_raw": rate / max(raw),
                     "real_time_factor": rate * 0.002, "tick_p95_ms": rec["planner_tick_p95_ms"]})
    return statistics.median(raws), rows


def suite_efficiency(seeds: str | None) -> dict:
    """The default suite (1 worker, in this process) against raw `mj_step` on each episode's world.

    Raw rates are measured for every world of the suite before and after the sweep, the best of the
    two kept (the least disturbed by other load). Steps of an episode = sim_time / 0.002."""
    from quadplan.sweeps import bench

    sweep = bench.plan_sweep(None, None, seeds)
    worlds = sorted({job.scenario for job in sweep.jobs})
    raw = {ref: raw_steps_per_second(load_scenario(ref), 5000) for ref in worlds}
    with tempfile.TemporaryDirectory() as tmp:
        bench.run_sweep(sweep, Path(tmp) / "out", workers=1, progress="none")
        recs = list(bench.read_episodes(Path(tmp) / "out").values())
    raw = {ref: max(rate, raw_steps_per_second(load_scenario(ref), 5000)) for ref, rate in raw.items()}
    steps = {id(r): r["sim_time"] / 0.002 for r in recs}
    at_raw = sum(steps[id(r)] / raw[r["scenario"]] for r in recs)    # s the suite's physics alone would take
    wall = sum(r["wall_time"] for r in recs)
    cells: dict[tuple[str, str], list[float]] = {}
    for r in recs:
        family = sweep.families.get(r["scenario"], r["scenario"])
        cells.setdefault((r["planner"], family), []).append(steps[id(r)] / r["wall_time"] / raw[r["scenario"]])
    table = {f"{p} | {f}": statistics.median(v) for (p, f), v in sorted(cells.items())}
    return {"episodes": len(recs), "steps": sum(steps.values()), "episode_wall_s": wall, "at_raw_s": at_raw,
            "efficiency": at_raw / wall, "median_ratio": table}


def rss_mb() -> float:
    """Resident set size now (Linux /proc), else the peak so far (getrusage)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def memory_over_a_long_run(episodes: int, seconds: float, seeds: str | None) -> dict:
    """What a sweep worker does, many times: short (3 s) episodes of every planner on every world of the
    default suite, in turn, in this process. RSS after one warm-up round (every world compiled and
    cached, every planner imported) and at the end; peak from getrusage."""
    from quadplan.sweeps import bench

    jobs = bench.plan_sweep(None, None, seeds).jobs
    short = {}
    for job in jobs:
        if job.scenario not in short:
            short[job.scenario] = dataclasses.replace(load_scenario(job.scenario), time_limit=3.0)
    cfg = EpisodeConfig()
    for job in {(j.scenario, j.planner): j for j in jobs}.values():       # warm-up round
        run_episode(short[job.scenario], job.planner, seed=job.seed, config=cfg)
    start, t0, n = rss_mb(), time.perf_counter(), 0
    samples = [(0, start)]                  # (episodes, RSS MB) every 500 episodes: growth or a plateau
    for job in itertools.cycle(jobs):
        if n >= episodes or time.perf_counter() - t0 > seconds:
            break
        run_episode(short[job.scenario], job.planner, seed=job.seed + 1000 * (n // len(jobs)), config=cfg)
        n += 1
        if n % 500 == 0:
            samples.append((n, rss_mb()))
    end = rss_mb()
    return {"episodes": n, "seconds": time.perf_counter() - t0, "rss_start_mb": start, "rss_end_mb": end,
            "growth_mb": end - start, "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "samples": samples}


def recording_ratio(scenario, planner: str, repeat: int) -> float:
    """Best recorded / best unrecorded wall time, alternating runs so that load drifts hit both, after
    one recorded episode that pays the once-per-process costs (importing rerun, rendering the layout;
    `recording_cost.py` reports them apart). At least 5 pairs: a best of 2 or 3 is mostly noise here."""
    on, off = [], []
    with tempfile.TemporaryDirectory() as tmp:
        recording_cost.timed(scenario, planner, 0, Path(tmp) / "warm-up.rrd")
        for i in range(max(repeat, 5)):
            off.append(recording_cost.timed(scenario, planner, 0, None)[0])
            on.append(recording_cost.timed(scenario, planner, 0, Path(tmp) / f"{i}.rrd")[0])
    return min(on) / min(off)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="paper-static", help="world to measure on (default paper-static)")
    p.add_argument("--planners", default=None, help="comma-separated planners (default: all registered)")
    p.add_argument("--repeat", type=int, default=3,
                   help="repetitions; the best (least disturbed) run is reported (default 3)")
    p.add_argument("--sweep-repeat", type=int, default=2,
                   help="pairs of 1- and 2-worker runs of the default suite, ~2 min each (default 2)")
    p.add_argument("--quick", action="store_true", help="only section 1 (episodes vs raw physics)")
    p.add_argument("--sections", default="1,2,3,4,5,6,7", help="which sections to run (default all)")
    p.add_argument("--suite-seeds", default=None, help="seeds of the suite in sections 6 and 7 (default: the "
                                                       "default suite's)")
    p.add_argument("--rss-episodes", type=int, default=3000, help="episodes of section 7 (default 3000)")
    p.add_argument("--rss-seconds", type=float, default=180.0, help="time budget of section 7 (default 180 s)")
    p.add_argument("--python-segment", action="store_true",
                   help="fly the Python physics segment (with the compiled controller) in sections 1, 6 and 7: "
                        "the loop before the compiled segment, for comparison")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = p.parse_args(argv)
    if args.python_segment:
        import quadplan.flight.sim

        quadplan.flight.sim._CSegment = None
    scenario = load_scenario(args.scenario)
    planners = args.planners.split(",") if args.planners else [n for n in planner_names()
                                                               if not n.startswith("test-")]
    sections = {1} if args.quick else {int(x) for x in args.sections.split(",")}
    out: dict = {"scenario": args.scenario, "python_segment": args.python_segment}
    checks = {}
    if 1 in sections:
        raw, rows = episode_table(scenario, planners, args.repeat)
        out.update(raw_steps_per_s=raw, episodes=rows)
        print(f"1. world: {args.scenario}   raw mj_step: {raw:,.0f} steps/s ({raw * 0.002:,.0f}x real time)")
        print(f"   {'planner':<12} {'status':<10} {'sim s':>6} {'steps/s':>10} {'/ raw':>7} {'x real':>8} "
              f"{'tick p95':>9}")
        for r in rows:
            print(f"   {r['planner']:<12} {r['status']:<10} {r['sim_time']:>6.1f} {r['steps_per_s']:>10,.0f} "
                  f"{r['ratio_to_raw']:>7.3f} {r['real_time_factor']:>8.0f} {r['tick_p95_ms']:>7.3f}ms")
        by_name = {r["planner"]: r for r in rows}
        if "fcdapf" in by_name:
            checks["fcdapf_ratio"] = by_name["fcdapf"]["ratio_to_raw"]

    if 2 in sections:
        fuzzy = fuzzy_speed.time_decisions(2000)
        out["fuzzy"] = fuzzy
        print("2. fuzzy decision: " + ", ".join(f"{k} {v['fast_us']:.2f} us vs skfuzzy {v['skfuzzy_ms']:.2f} ms "
                                                 f"= {v['ratio']:,.0f}x" for k, v in fuzzy.items()))
        checks["fuzzy_speedup"] = min(v["ratio"] for v in fuzzy.values())

    if 3 in sections:
        from quadplan.planners.fcd import FCDAPF
        ticks = {cell: fuzzy_speed.time_ticks(FCDAPF, cell, 300) for cell in (0.2, 0.1, 0.05, 0.025)}
        out["ticks"] = {str(k): v for k, v in ticks.items()}
        print("3. fcdapf tick median / p95 (us): " + ", ".join(
            f"{c} m {v['median_us']:.0f} / {v['p95_us']:.0f}" for c, v in ticks.items()))
        medians = [v["median_us"] for v in ticks.values()]
        checks["tick_flatness"] = max(medians) / min(medians)

    if 4 in sections:
        # The file's near-fixed cost (~20 ms of rerun work) weighs most on the shortest episodes: both paper
        # worlds are measured, the worse one is checked.
        rec = {name: recording_ratio(load_scenario(name), "fcdapf", args.repeat)
               for name in ("paper-static", "paper-dynamic")}
        out["recording_ratio"] = rec
        checks["recording"] = max(rec.values())
        print(f"4. recording on / off (fcdapf, best of {max(args.repeat, 5)}): "
              + ", ".join(f"{k} {v:.3f}" for k, v in rec.items()))

    if 5 in sections:
        # The default suite (`quadplan bench` with no options): what a user's sweep scales like. Pairs of
        # 1- and 2-worker runs alternate; each count's best run is the least disturbed by other load.
        runs = [sweep_throughput.run(None, None, None, w) for _ in range(args.sweep_repeat) for w in (1, 2)]
        sweep = [max((r for r in runs if r["workers"] == w), key=lambda r: r["sim_s_per_s"]) for w in (1, 2)]
        out["sweep"] = [{k: v for k, v in r.items() if k != "records"} for r in runs]
        checks["sweep_scaling"] = sweep[1]["sim_s_per_s"] / sweep[0]["sim_s_per_s"]
        print(f"5. sweep (best of {args.sweep_repeat}): 1 worker {sweep[0]['sim_s_per_s']:.1f} sim-s/s, 2 workers "
              f"{sweep[1]['sim_s_per_s']:.1f} sim-s/s = {checks['sweep_scaling']:.2f}x")

    if 6 in sections:
        suite = suite_efficiency(args.suite_seeds)
        out["suite"] = suite
        checks["suite_efficiency"] = suite["efficiency"]
        checks["worst_planner_family"] = min(suite["median_ratio"].values())
        print(f"6. suite: {suite['episodes']} episodes, {suite['steps']:,.0f} steps in {suite['episode_wall_s']:.1f} s "
              f"of episode wall time, {suite['at_raw_s']:.1f} s at raw mj_step: efficiency {suite['efficiency']:.3f}")
        print("   median ratio to raw per planner | family:")
        for cell, ratio in suite["median_ratio"].items():
            print(f"     {cell:<36} {ratio:.3f}")

    if 7 in sections:
        # In a fresh process, as a sweep's worker is: what this one ran before is not the worker's memory.
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(1) as pool:
            mem = pool.apply(memory_over_a_long_run, (args.rss_episodes, args.rss_seconds, args.suite_seeds))
        out["memory"] = mem
        checks["rss_growth_mb"] = mem["growth_mb"]
        print(f"7. memory over {mem['episodes']} short episodes ({mem['seconds']:.0f} s): RSS "
              f"{mem['rss_start_mb']:.1f} -> {mem['rss_end_mb']:.1f} MB (growth {mem['growth_mb']:+.1f} MB), "
              f"peak {mem['peak_mb']:.1f} MB")
        print("   RSS by episodes: " + ", ".join(f"{k}: {v:.1f}" for k, v in mem["samples"]))

    print("targets:")
    for key, value in checks.items():
        goal, at_least = TARGETS[key], key in AT_LEAST
        ok = value >= goal if at_least else value <= goal
        sign, verdict = (">=" if at_least else "<="), ("met" if ok else "NOT met")
        print(f"   {key:<20} {value:>10.3f}   target {sign} {goal:<6} {verdict}")
    out["checks"] = checks
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
