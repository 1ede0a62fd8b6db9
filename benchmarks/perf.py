"""Where an episode's time goes: raw MuJoCo stepping vs whole closed-loop episodes.

    python benchmarks/perf.py [--planners straight,fcdapf,...] [--repeat 3] [--json out.json]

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
import time

os.environ.setdefault("MUJOCO_GL", "disable")

import mujoco  # noqa: E402

from quadplan.planners import planner_names  # noqa: E402
from quadplan.scenario import load_scenario  # noqa: E402
from quadplan.sim import EpisodeConfig, run_episode  # noqa: E402
from quadplan.world import build_world  # noqa: E402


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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="paper-static", help="world to measure on (default paper-static)")
    p.add_argument("--planners", default=None, help="comma-separated planners (default: all registered)")
    p.add_argument("--repeat", type=int, default=3, help="repetitions; the median is reported (default 3)")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario)
    planners = args.planners.split(",") if args.planners else [n for n in planner_names()
                                                               if not n.startswith("test-")]

    raw = statistics.median(raw_steps_per_second(scenario) for _ in range(args.repeat))
    rows = []
    for name in planners:
        rates, rec = [], None
        for _ in range(args.repeat):
            r, rec = episode_steps_per_second(scenario, name)
            rates.append(r)
        rate = statistics.median(rates)
        rows.append({"planner": name, "status": rec["status"], "sim_time": rec["sim_time"],
                     "steps_per_s": rate, "ratio_to_raw": rate / raw,
                     "real_time_factor": rate * 0.002, "tick_p95_ms": rec["planner_tick_p95_ms"]})

    print(f"world: {args.scenario}   raw mj_step: {raw:,.0f} steps/s ({raw * 0.002:,.0f}x real time)")
    print(f"{'planner':<12} {'status':<10} {'sim s':>6} {'steps/s':>10} {'/ raw':>7} {'x real':>8} {'tick p95':>9}")
    for r in rows:
        print(f"{r['planner']:<12} {r['status']:<10} {r['sim_time']:>6.1f} {r['steps_per_s']:>10,.0f} "
              f"{r['ratio_to_raw']:>7.3f} {r['real_time_factor']:>8.0f} {r['tick_p95_ms']:>7.3f}ms")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"scenario": args.scenario, "raw_steps_per_s": raw, "episodes": rows}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
