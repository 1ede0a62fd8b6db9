"""Planning time per replan for the baseline planners on the paper's experiment-2 world.

    python benchmarks/planning_time.py [--planners astar,thetastar,...] [--repeat 3] [--moving]

World (paper, experiment 2): 10 x 10 m arena, start (1, 1), goal (9, 10), four cylinders of radius
0.5 m at (3, 3), (3, 6), (6, 2.5), (6, 7). Observations are synthetic: each planner flies a kinematic
point (velocity through a 0.2 s first-order lag, 20 Hz ticks) from start to goal, and every `plan`
call is timed. A *replan* is a tick on which a grid planner searched (debug()["replanned"]: the
replan period elapsed or the path became blocked); for apf and vo every tick is one. The first
replan (which also rasterises the static map) is reported apart as `cold`.

`--moving` adds a second, non-paper world: the same pillars plus a cylinder crossing the start-goal
line, so that the grid planners replan against a changing map (dstar-lite's incremental case).
Wall-clock numbers depend on the machine; compare planners within one run.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np

from quadplan.airframe import QUAD_RADIUS
from quadplan.planners.apf import APF
from quadplan.planners.astar import AStar
from quadplan.planners.base import Observation, ObstacleState, PlannerStuck
from quadplan.planners.dstar_lite import DStarLitePlanner
from quadplan.planners.straight import Straight
from quadplan.planners.thetastar import ThetaStar
from quadplan.planners.vo import VelocityObstacle

PLANNERS = {cls.name: cls for cls in (AStar, ThetaStar, DStarLitePlanner, APF, VelocityObstacle, Straight)}
START, GOAL, ARENA = (1.0, 1.0), (9.0, 10.0), (10.0, 10.0)
PILLARS = tuple(ObstacleState(f"pillar-{k + 1}", "cylinder", np.array(c), np.zeros(2), radius=0.5)
                for k, c in enumerate([(3.0, 3.0), (3.0, 6.0), (6.0, 2.5), (6.0, 7.0)]))
CROSSER = ObstacleState("crosser", "cylinder", np.array([8.5, 3.0]), np.array([-0.6, 0.6]), radius=0.5,
                        moving=True)
DT, LAG, TIME_LIMIT = 0.05, 0.2, 60.0


def episode(planner, obstacles) -> tuple[list[float], list[bool], str]:
    """Fly one episode; per tick wall time (s) and whether it replanned, plus the outcome."""
    p, v = np.array(START), np.zeros(2)
    ticks, replans = [], []
    for k in range(int(TIME_LIMIT / DT)):
        t = k * DT
        now = tuple(replace(o, position=o.position + o.velocity * t) for o in obstacles)
        obs = Observation(time=t, position=np.array([*p, 1.0]), velocity=np.array([*v, 0.0]), yaw=0.0,
                          goal=np.array(GOAL), goal_tolerance=0.3, arena=ARENA, altitude=1.0,
                          quad_radius=QUAD_RADIUS, obstacles=now)
        if k == 0:
            planner.reset(obs)
        t0 = time.perf_counter()
        try:
            sp = planner.plan(obs)
        except PlannerStuck:
            return ticks, replans, "stuck"
        ticks.append(time.perf_counter() - t0)
        replans.append(bool(planner.debug().get("replanned", True)))
        v += (np.asarray(sp.velocity) - v) * (DT / LAG)
        p = p + v * DT
        if math.dist(p, GOAL) < 0.3:
            return ticks, replans, f"goal {t + DT:.1f} s"
    return ticks, replans, "timeout"


def table(title: str, obstacles, names, repeat: int) -> None:
    print(f"\n{title}")
    print(f"{'planner':<11} {'outcome':>11} {'replans':>7} {'cold ms':>8} {'median ms':>9} {'p95 ms':>8} "
          f"{'tick mean ms':>12}")
    for name in names:
        cold, warm, every, outcome, n = [], [], [], "", 0
        for _ in range(repeat):
            ticks, replanned, outcome = episode(PLANNERS[name](), obstacles)
            times = [t for t, r in zip(ticks, replanned, strict=True) if r]
            cold.append(times[0])
            warm += times[1:]
            every += ticks
            n = len(times)
        ms = np.array(warm) * 1e3
        print(f"{name:<11} {outcome:>11} {n:>7} {np.median(cold) * 1e3:>8.2f} {np.median(ms):>9.2f} "
              f"{np.percentile(ms, 95):>8.2f} {np.mean(every) * 1e3:>12.3f}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planners", default="astar,thetastar,dstar-lite,apf,vo")
    ap.add_argument("--repeat", type=int, default=3, help="episodes per planner (timings pooled)")
    ap.add_argument("--moving", action="store_true", help="also the world with a crossing cylinder")
    args = ap.parse_args(argv)
    names = args.planners.split(",")
    unknown = set(names) - set(PLANNERS)
    if unknown:
        ap.error(f"unknown planner(s): {', '.join(sorted(unknown))}")
    table("experiment 2 (static): planning time per replan, warm replans pooled over repeats",
          PILLARS, names, args.repeat)
    if args.moving:
        table("experiment 2 + crossing cylinder (not in the paper)", PILLARS + (CROSSER,), names, args.repeat)


if __name__ == "__main__":
    main()
