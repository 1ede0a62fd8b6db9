"""The 3-D planners' cost, measured side by side in one run against MuJoCo's own stepping (issue 23).

    python benchmarks/planners3d_speed.py [--seeds 0-4] [--planners astar3d,mppi,...] [--json out.json]

1. Every 3-D planner x 3-D family: whole closed-loop episodes (controller, planner, observation, metrics;
   no observer, as in a sweep without recordings) in physics steps per wall second, as a ratio to `mj_step`
   alone on the same world (perf.py's `raw_steps_per_second`); the median per cell, the worst cell (target
   >= 0.25) and the mix's efficiency (steps over all episodes at the raw rate / their wall time; target >= 0.3).
2. The planners' tick times (mean, p95) per family, the first tick (the map, the cost-to-go's first
   search) apart from the rest.
3. `astar3d`'s replans on forest worlds: p95 of the ticks that replanned (target <= 5 ms).
4. `mppi`'s tick at 256 samples x 30 steps (target <= 2 ms).

Ratios, because the machine is shared and noisy: absolute times drift, ratios much less.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from perf import raw_steps_per_second  # noqa: E402

from quadplan.flight.sim import EpisodeConfig, run_episode  # noqa: E402
from quadplan.planners import REGISTRY, make_planner, planner_names  # noqa: E402
from quadplan.sweeps.bench import warm_kernels  # noqa: E402
from quadplan.worlds.scenario import load_scenario  # noqa: E402

FAMILIES_3D = ("forest", "windows", "canopy", "urban", "dodge")


def _seeds(text: str) -> list[int]:
    a, _, b = text.partition("-")
    return list(range(int(a), int(b or a) + 1))


def run(planners: list[str], seeds: list[int]) -> dict:
    """The cells: every planner on every family's worlds, flown as a sweep flies them (no observer: one would
    ask the planner for its debug values every tick, which only a recording does)."""
    warm_kernels()
    cells, ticks, at_raw, wall = {}, {}, 0.0, 0.0
    for family in FAMILIES_3D:
        for seed in seeds:
            s = load_scenario(f"{family}:{seed}")
            raw = raw_steps_per_second(s, 5000)
            for name in planners:
                ep = run_episode(s, make_planner(name), seed=seed, config=EpisodeConfig())
                rec = ep.record
                steps = rec["sim_time"] / 0.002
                raw = max(raw, raw_steps_per_second(s, 5000))
                cells.setdefault((name, family), []).append(steps / rec["wall_time"] / raw)
                at_raw += steps / raw
                wall += rec["wall_time"]
                ticks.setdefault((name, family), []).append((rec["planner_tick_mean_ms"], rec["planner_tick_p95_ms"],
                                                             rec["status"]))
    median = {f"{p} | {f}": statistics.median(v) for (p, f), v in sorted(cells.items())}
    worst = min(median.items(), key=lambda kv: kv[1])
    tick_table = {f"{p} | {f}": {"mean_ms": statistics.median(x[0] for x in v),
                                 "p95_ms": statistics.median(x[1] for x in v),
                                 "success": sum(x[2] == "success" for x in v), "episodes": len(v)}
                  for (p, f), v in sorted(ticks.items())}
    return {"median_ratio": median, "worst_cell": {"cell": worst[0], "ratio": worst[1]},
            "efficiency": at_raw / wall, "ticks": tick_table}


def astar3d_replans(seeds: list[int]) -> dict:
    """Replan times of astar3d on forest worlds: each replanning tick timed on its own (the planner's
    plan() called with the episode's observations, the first tick apart)."""
    from quadplan.flight.sim import EpisodeRun

    first, later = [], []
    for seed in seeds:
        s = load_scenario(f"forest:{seed}")
        p = make_planner("astar3d[replan_period=0.001]")       # every tick replans
        run_ = EpisodeRun(s, "astar3d", planner=p)
        obs = run_.start()
        p.seed(seed)
        p.reset(obs)
        k = 0
        while (obs := run_.next_tick()) is not None:
            t0 = time.perf_counter()
            sp = p.plan(obs)
            ms = (time.perf_counter() - t0) * 1e3
            (first if k == 0 else later).append(ms)
            run_.apply(sp)
            k += 1
    return {"first_tick_ms_median": statistics.median(first), "replan_ms_mean": statistics.mean(later),
            "replan_ms_p95": float(np.percentile(later, 95)), "replans": len(later)}


def mppi_tick(seeds: list[int]) -> dict:
    out = []
    for seed in seeds:
        s = load_scenario(f"forest:{seed}")
        rec = run_episode(s, "mppi", seed=seed).record
        out.append((rec["planner_tick_mean_ms"], rec["planner_tick_p95_ms"]))
    return {"samples": 256, "horizon": 30, "tick_ms_mean": statistics.median(x[0] for x in out),
            "tick_ms_p95": statistics.median(x[1] for x in out)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4", help="seeds A-B of every 3-D family (default 0-4)")
    ap.add_argument("--planners", default=None, help="comma-separated (default: every registered dims = 3 planner)")
    ap.add_argument("--json", type=Path, default=None, help="write the results here too")
    args = ap.parse_args(argv)
    planner_names()
    planners = args.planners.split(",") if args.planners else [n for n, c in REGISTRY.items() if c.dims == 3]
    seeds = _seeds(args.seeds)
    results = {"planners": planners, "seeds": args.seeds, **run(planners, seeds),
               "astar3d_forest": astar3d_replans(seeds), "mppi_forest": mppi_tick(seeds)}
    print(f"3-D mix efficiency {results['efficiency']:.3f} (target >= 0.3); worst cell "
          f"{results['worst_cell']['cell']} {results['worst_cell']['ratio']:.3f} (target >= 0.25)")
    for cell, ratio in results["median_ratio"].items():
        t = results["ticks"][cell]
        print(f"  {cell:<28} ratio {ratio:.3f}   tick {t['mean_ms']:.2f} ms mean, {t['p95_ms']:.2f} ms p95   "
              f"{t['success']}/{t['episodes']} success")
    a = results["astar3d_forest"]
    print(f"astar3d on forest: replan p95 {a['replan_ms_p95']:.2f} ms (target <= 5), mean "
          f"{a['replan_ms_mean']:.2f} ms, first tick {a['first_tick_ms_median']:.1f} ms (median), "
          f"{a['replans']} replans")
    m = results["mppi_forest"]
    print(f"mppi on forest at 256 x 30: tick {m['tick_ms_mean']:.2f} ms mean, {m['tick_ms_p95']:.2f} ms p95 "
          f"(target <= 2)")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
