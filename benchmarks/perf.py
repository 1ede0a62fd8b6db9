"""Performance of the whole stack, measured side by side in one run, against the targets of issue 8.

    python benchmarks/perf.py [--planners straight,fcdapf,...] [--repeat 3] [--sweep-repeat 2] [--quick]
                               [--json out.json]

1. raw `mj_step` on the paper-static world vs whole closed-loop episodes of every planner (ratio);
2. the fast fuzzy path vs skfuzzy's ControlSystemSimulation per decision (benchmarks/fuzzy_speed.py);
3. the fcdapf planner tick at cell sizes 0.2, 0.1, 0.05, 0.025 m (benchmarks/fuzzy_speed.py);
4. recording on vs off (benchmarks/recording_cost.py);
5. sweep throughput of the default suite with 1 and 2 workers (benchmarks/sweep_throughput.py).

Physics is cheap (MuJoCo steps this airframe at a few hundred thousand steps per second from Python),
so the cost of an episode is ours: controller, planner, observation, metrics. Every figure is
measured side by side in one run and reported as a ratio to the raw `mj_step` rate on the same world,
because the machines are shared and noisy: absolute numbers drift, ratios much less.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

import mujoco  # noqa: E402

from quadplan.planners import planner_names  # noqa: E402
from quadplan.scenario import load_scenario  # noqa: E402
from quadplan.sim import EpisodeConfig, run_episode  # noqa: E402
from quadplan.world import build_world  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fuzzy_speed  # noqa: E402
import recording_cost  # noqa: E402
import sweep_throughput  # noqa: E402

TARGETS = {"fcdapf_ratio": 0.25, "fuzzy_speedup": 1000.0, "tick_flatness": 1.5, "recording": 1.3,
           "sweep_scaling": 1.7}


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
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario)
    planners = args.planners.split(",") if args.planners else [n for n in planner_names()
                                                               if not n.startswith("test-")]
    out: dict = {"scenario": args.scenario}
    raw, rows = episode_table(scenario, planners, args.repeat)
    out.update(raw_steps_per_s=raw, episodes=rows)
    print(f"1. world: {args.scenario}   raw mj_step: {raw:,.0f} steps/s ({raw * 0.002:,.0f}x real time)")
    print(f"   {'planner':<12} {'status':<10} {'sim s':>6} {'steps/s':>10} {'/ raw':>7} {'x real':>8} {'tick p95':>9}")
    for r in rows:
        print(f"   {r['planner']:<12} {r['status']:<10} {r['sim_time']:>6.1f} {r['steps_per_s']:>10,.0f} "
              f"{r['ratio_to_raw']:>7.3f} {r['real_time_factor']:>8.0f} {r['tick_p95_ms']:>7.3f}ms")
    checks = {}
    by_name = {r["planner"]: r for r in rows}
    if "fcdapf" in by_name:
        checks["fcdapf_ratio"] = by_name["fcdapf"]["ratio_to_raw"]

    if not args.quick:
        fuzzy = fuzzy_speed.time_decisions(2000)
        out["fuzzy"] = fuzzy
        print("2. fuzzy decision: " + ", ".join(f"{k} {v['fast_us']:.2f} us vs skfuzzy {v['skfuzzy_ms']:.2f} ms "
                                                 f"= {v['ratio']:,.0f}x" for k, v in fuzzy.items()))
        checks["fuzzy_speedup"] = min(v["ratio"] for v in fuzzy.values())

        from quadplan.planners.fcd import FCDAPF
        ticks = {cell: fuzzy_speed.time_ticks(FCDAPF, cell, 300) for cell in (0.2, 0.1, 0.05, 0.025)}
        out["ticks"] = {str(k): v for k, v in ticks.items()}
        print("3. fcdapf tick median / p95 (us): " + ", ".join(
            f"{c} m {v['median_us']:.0f} / {v['p95_us']:.0f}" for c, v in ticks.items()))
        medians = [v["median_us"] for v in ticks.values()]
        checks["tick_flatness"] = max(medians) / min(medians)

        # The file's near-fixed cost (~20 ms of rerun work) weighs most on the shortest episodes: both paper
        # worlds are measured, the worse one is checked.
        rec = {name: recording_ratio(load_scenario(name), "fcdapf", args.repeat)
               for name in ("paper-static", "paper-dynamic")}
        out["recording_ratio"] = rec
        checks["recording"] = max(rec.values())
        print(f"4. recording on / off (fcdapf, best of {max(args.repeat, 5)}): "
              + ", ".join(f"{k} {v:.3f}" for k, v in rec.items()))

        # The default suite (`quadplan bench` with no options): what a user's sweep scales like. Pairs of
        # 1- and 2-worker runs alternate; each count's best run is the least disturbed by other load.
        runs = [sweep_throughput.run(None, None, None, w) for _ in range(args.sweep_repeat) for w in (1, 2)]
        sweep = [max((r for r in runs if r["workers"] == w), key=lambda r: r["sim_s_per_s"]) for w in (1, 2)]
        out["sweep"] = [{k: v for k, v in r.items() if k != "records"} for r in runs]
        checks["sweep_scaling"] = sweep[1]["sim_s_per_s"] / sweep[0]["sim_s_per_s"]
        print(f"5. sweep (best of {args.sweep_repeat}): 1 worker {sweep[0]['sim_s_per_s']:.1f} sim-s/s, 2 workers "
              f"{sweep[1]['sim_s_per_s']:.1f} sim-s/s = {checks['sweep_scaling']:.2f}x")

    print("targets:")
    for key, value in checks.items():
        goal, at_least = TARGETS[key], key in ("fcdapf_ratio", "fuzzy_speedup", "sweep_scaling")
        ok = value >= goal if at_least else value <= goal
        sign, verdict = (">=" if at_least else "<="), ("met" if ok else "NOT met")
        print(f"   {key:<14} {value:>10.3f}   target {sign} {goal:<6} {verdict}")
    out["checks"] = checks
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
