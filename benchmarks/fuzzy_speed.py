"""Speed of the FCD / FCDAPF decision: fast heading inference vs skfuzzy, and planner ticks vs cell size.

    python benchmarks/fuzzy_speed.py [--decisions 2000] [--ticks 400] [--json out.json]

1. Per-decision time of `fuzzy.HeadingInference` (the planners' fast path) against
   `skfuzzy.control.ControlSystemSimulation.compute()` (`fuzzy.ReferenceHeading`), both rule modes, on
   fresh random inputs (skfuzzy caches repeated inputs, so none repeats).
2. Planner tick time (median, p95) of `fcdapf` (and `fcd`) at cells of 0.2, 0.1, 0.05 and 0.025 m on
   the paper's static world (four cylinders r = 0.5 m at (3, 3), (3, 6), (6, 2.5), (6, 7), start (1, 1),
   goal (9, 10)), along the kinematic path the planner itself produces. The decision reads only the
   cells around the quad, so the tick should not grow as the grid gets finer; the cost of the full map
   (what a planner that re-creates every cell each tick would pay) is shown beside it.

No MuJoCo: only the planner is timed.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import numpy as np

from quadplan.planners.base import Observation, ObstacleState
from quadplan.planners.fcd import FCD, FCDAPF
from quadplan.planners.fuzzy import HeadingInference, ReferenceHeading

PAPER_STATIC = tuple(
    ObstacleState(f"pillar-{k + 1}", "cylinder", np.array(c, float), np.zeros(2), radius=0.5)
    for k, c in enumerate([(3.0, 3.0), (3.0, 6.0), (6.0, 2.5), (6.0, 7.0)]))
START, GOAL = (1.0, 1.0), (9.0, 10.0)


def observe(t: float, xy) -> Observation:
    return Observation(time=t, position=np.array([xy[0], xy[1], 1.0]), velocity=np.zeros(3), yaw=0.0,
                       goal=np.array(GOAL), goal_tolerance=0.3, arena=(10.0, 10.0), altitude=1.0,
                       quad_radius=0.27, obstacles=PAPER_STATIC)


def time_decisions(n: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    inputs = rng.uniform(0, 300, (n, 8)).tolist()
    out = {}
    for rules in ("paper", "mamdani"):
        fast, ref = HeadingInference(rules), ReferenceHeading(rules)
        t0 = time.perf_counter()
        for _ in range(20):
            for u in inputs:
                fast(u)
        fast_s = (time.perf_counter() - t0) / (20 * n)
        m = min(n, 500)
        t0 = time.perf_counter()
        for u in inputs[:m]:
            ref.heading(u)
        ref_s = (time.perf_counter() - t0) / m
        out[rules] = {"fast_us": fast_s * 1e6, "skfuzzy_ms": ref_s * 1e3, "ratio": ref_s / fast_s}
    return out


def time_ticks(cls, cell: float, ticks: int, dt: float = 0.05) -> dict:
    """Fly the kinematic point on the planner's own setpoints and time every `plan` call."""
    planner = cls(cell=cell)
    xy = np.array(START)
    planner.reset(observe(0.0, xy))
    samples = []
    t = 0.0
    while len(samples) < ticks:
        if math.dist(xy, GOAL) < 0.3:          # start over: time only ticks of real flight
            xy = np.array(START)
            planner.reset(observe(t, xy))
        obs = observe(t, xy)
        t0 = time.perf_counter()
        sp = planner.plan(obs)
        samples.append(time.perf_counter() - t0)
        if sp.velocity is not None:
            xy = xy + np.array(sp.velocity) * dt
        else:
            step = np.array(sp.position) - xy
            n = float(np.linalg.norm(step))
            xy = xy + (step if n <= planner.speed * dt else step / n * planner.speed * dt)
        t += dt
    t0 = time.perf_counter()
    planner.weight_map()
    full = time.perf_counter() - t0
    samples.sort()
    return {"median_us": statistics.median(samples) * 1e6,
            "p95_us": samples[int(0.95 * (len(samples) - 1))] * 1e6,
            "full_map_ms": full * 1e3, "cells": planner._grid.shape[0] * planner._grid.shape[1]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=2000)
    parser.add_argument("--ticks", type=int, default=400)
    parser.add_argument("--json", help="also write the numbers to this file")
    args = parser.parse_args(argv)

    decisions = time_decisions(args.decisions)
    print("per decision          fast path    skfuzzy ControlSystemSimulation    ratio")
    for rules, r in decisions.items():
        print(f"  {rules:8s}          {r['fast_us']:7.2f} µs    {r['skfuzzy_ms']:8.2f} ms"
              f"                    {r['ratio']:9.0f}×")

    ticks = {}
    print("\nplanner tick on paper-static   cell (m)   cells    median (µs)   p95 (µs)   full map (ms)")
    for cls in (FCDAPF, FCD):
        for cell in (0.2, 0.1, 0.05, 0.025):
            r = time_ticks(cls, cell, args.ticks)
            ticks[f"{cls.name}@{cell}"] = r
            print(f"  {cls.name:28s} {cell:8.3f} {r['cells']:8d} {r['median_us']:12.1f} {r['p95_us']:10.1f}"
                  f" {r['full_map_ms']:14.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"decisions": decisions, "ticks": ticks}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
