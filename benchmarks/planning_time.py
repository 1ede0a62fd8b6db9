"""Planning time of the baseline planners: per replan on the paper's world, per tick in closed loop,
and D* Lite's repair against A* from scratch (issue 13, item 3).

    python benchmarks/planning_time.py [--planners astar,thetastar,...] [--repeat 3] [--moving]
                                       [--closed-loop] [--families paper-static,swarm:0..4,...]
                                       [--repair] [--trials 20] [--pure]

1. Synthetic replans (below). 2. `--closed-loop`: whole MuJoCo episodes (recording off) of each
planner on each scenario; every `plan` call is timed (tick mean, p95 over all ticks pooled per
family), and the episode's physics steps per wall second are set against raw `mj_step` on the same
world, measured alongside (benchmarks/perf.py's definition; best of `--repeat` alternating pairs).
Targets: grid planner tick p95 <= 0.5 ms on swarm, every ratio >= 0.25. 3. `--repair`: on the
100 x 100 grid of a swarm world (static layer plus its movers' swept footprints), a fraction of the
cells changes (footprints moved: disc blobs toggled at random places) and the robot steps 0-3 cells
along its path; D* Lite's `update` + `path` is timed against `astar` from scratch on the same grid,
the median of `--trials` over each fraction; then the same comparison on the replans of closed-loop
dstar-lite episodes on `--repair-families` (what it is fed in flight: the cells the movers' swept
footprints entered or left since its last replan, and the robot's new cell), binned by the fraction
changed. Target: the ratio below 1 under ~5 % changed, never above 1.2. `--pure` sets
QUADPLAN_BACKEND=python (the kernels interpreted: the reference) for the whole run.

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
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")
if "--pure" in sys.argv:   # before quadplan is imported: the interpreted kernels throughout
    os.environ["QUADPLAN_BACKEND"] = "python"

import numpy as np

from quadplan.flight.airframe import QUAD_RADIUS
from quadplan.planners.apf import APF
from quadplan.planners.astar import AStar
from quadplan.planners.base import Observation, ObstacleState, PlannerStuck
from quadplan.planners.dstar_lite import DStarLitePlanner
from quadplan.planners.straight import Straight
from quadplan.planners.thetastar import ThetaStar
from quadplan.planners.vo import VelocityObstacle

GRID_PLANNERS = ("astar", "thetastar", "dstar-lite")
DEFAULT_FAMILIES = "paper-static,paper-dynamic,sparse:0..2,dense:0..2,crossing:0..2,trap:0..2,corridor:0..2,swarm:0..4"
REPAIR_FRACTIONS = (0.001, 0.0025, 0.005, 0.01, 0.02, 0.03, 0.05, 0.075, 0.1, 0.2)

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


# -- closed loop ----------------------------------------------------------------------------------


def scenario_refs(spec: str) -> list[str]:
    """'paper-static,swarm:0..4' -> ['paper-static', 'swarm:0', ..., 'swarm:4']."""
    refs = []
    for part in spec.split(","):
        name, _, seeds = part.partition(":")
        if ".." in seeds:
            lo, hi = seeds.split("..")
            refs += [f"{name}:{k}" for k in range(int(lo), int(hi) + 1)]
        else:
            refs.append(part)
    return refs


def timed_episode(scenario, name: str) -> tuple[list[float], float]:
    """One closed-loop episode: every plan() call's wall time (s), and physics steps per wall second."""
    from quadplan.flight.sim import run_episode
    from quadplan.planners import make_planner

    planner = make_planner(name)
    ticks, plan = [], planner.plan

    def timed(obs):
        t0 = time.perf_counter()
        sp = plan(obs)
        ticks.append(time.perf_counter() - t0)
        return sp

    planner.plan = timed
    rec = run_episode(scenario, planner, seed=0).record
    return ticks, rec["sim_time"] / 0.002 / rec["wall_time"]


def closed_loop_table(refs: list[str], names, repeat: int) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from perf import raw_steps_per_second

    from quadplan.worlds.scenario import load_scenario

    print("\nclosed loop: plan() per tick pooled over each family's scenarios; ratio = episode steps/s over raw "
          "mj_step on the same world (best of alternating pairs), median over the family's scenarios")
    print(f"{'planner':<11} {'family':<14} {'n':>2} {'tick mean ms':>12} {'p95 ms':>7} {'max ms':>7} "
          f"{'ratio min':>9} {'ratio med':>9}")
    families: dict[str, list[str]] = {}
    for ref in refs:
        families.setdefault(ref.partition(":")[0], []).append(ref)
    scenarios = {ref: load_scenario(ref) for ref in refs}
    for name in names:
        for family, members in families.items():
            ticks, ratios = [], []
            for ref in members:
                raw, rate = [], []
                for _ in range(repeat):
                    raw.append(raw_steps_per_second(scenarios[ref], 10000))
                    t, r = timed_episode(scenarios[ref], name)
                    rate.append(r)
                ticks += t
                ratios.append(max(rate) / max(raw))
            ms = np.array(ticks) * 1e3
            print(f"{name:<11} {family:<14} {len(members):>2} {ms.mean():>12.3f} {np.percentile(ms, 95):>7.3f} "
                  f"{ms.max():>7.2f} {min(ratios):>9.3f} {np.median(ratios):>9.3f}", flush=True)


# -- D* Lite's repair against A* from scratch -----------------------------------------------------


def swarm_grid(ref: str = "swarm:0"):
    """The occupancy a grid planner sees at the start of a swarm world, its start and goal cells."""
    from quadplan.flight.sim import run_episode
    from quadplan.planners.grid import DEFAULT_MARGIN, OccupancyGrid
    from quadplan.worlds.scenario import load_scenario

    seen = []

    class FirstObservation:   # an observer: keeps what the planner saw at its first tick
        def on_start(self, world, planner):
            pass

        def on_event(self, t, kind, text):
            pass

        def on_tick(self, t, obs, setpoint, debug):
            seen.append(obs)

    run_episode(load_scenario(ref), "straight", observer=FirstObservation())
    obs = seen[0]
    grid = OccupancyGrid.from_observation(obs, margin=DEFAULT_MARGIN, sweep_horizon=1.0)
    start = grid.nearest_free(grid.cell_of(obs.xy))
    goal = grid.nearest_free(grid.cell_of(obs.goal))
    return grid, start, goal


def toggled(grid, fraction: float, rng):
    """A copy of `grid` with about `fraction` of its cells changed, as disc blobs of radius 2-4 cells."""
    from quadplan.planners.grid import OccupancyGrid

    nx, ny = grid.shape
    target = max(1, round(fraction * nx * ny))
    toggle = np.zeros(grid.shape, dtype=bool)
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    while toggle.sum() < target:
        i, j, r = rng.integers(nx), rng.integers(ny), rng.integers(2, 5)
        blob = (ii - i) ** 2 + (jj - j) ** 2 <= r * r
        room = target - toggle.sum()
        cells = np.argwhere(blob & ~toggle)[:room]
        toggle[cells[:, 0], cells[:, 1]] = True
    return OccupancyGrid(grid.arena, grid.resolution, grid.blocked ^ toggle), int(toggle.sum())


def repair_table(trials: int, seed: int = 0) -> None:
    from quadplan.kernels import BACKEND
    from quadplan.planners.astar import astar
    from quadplan.planners.dstar_lite import DStarLite

    base, start, goal = swarm_grid()
    rng = np.random.default_rng(seed)
    print(f"\nD* Lite repair vs A* from scratch ({BACKEND} kernels; 100 x 100 swarm:0 grid; median of {trials} "
          "trials)")
    print(f"{'changed %':>9} {'cells':>6} {'A* ms':>8} {'D* Lite ms':>10} {'ratio':>6}")
    for fraction in REPAIR_FRACTIONS:
        a_times, d_times, cells = [], [], 0
        for _ in range(trials):
            dstar = DStarLite(base, start, goal)
            path = dstar.path() or [start]
            new_start = path[min(int(rng.integers(0, 4)), len(path) - 1)]
            grid, cells = toggled(base, fraction, rng)
            if grid.blocked[new_start]:
                grid.blocked[new_start] = False
            t0 = time.perf_counter()
            dstar.update(grid, new_start)
            d_path = dstar.path()
            t1 = time.perf_counter()
            a_path, a_cost = astar(grid, new_start, goal)
            t2 = time.perf_counter()
            assert (d_path is None) == (a_path is None) and (a_path is None or abs(dstar.cost - a_cost) < 1e-9)
            d_times.append(t1 - t0)
            a_times.append(t2 - t1)
        a, d = np.median(a_times) * 1e3, np.median(d_times) * 1e3
        print(f"{fraction * 100:>9.2f} {cells:>6} {a:>8.3f} {d:>10.3f} {d / a:>6.2f}", flush=True)


def repair_in_flight(refs: list[str]) -> None:
    from quadplan.flight.sim import run_episode
    from quadplan.planners import make_planner
    from quadplan.planners.astar import astar
    from quadplan.worlds.scenario import load_scenario

    rows = []   # (fraction changed, D* Lite update + path s, A* s)
    for ref in refs:
        planner = make_planner("dstar-lite")
        search = planner.search

        def timed(grid, start, goal, planner=planner, search=search):
            dstar = planner._dstar
            if dstar is None or dstar.goal != goal:
                return search(grid, start, goal)
            t0 = time.perf_counter()
            n = dstar.update(grid, start)
            path = dstar.path()
            t1 = time.perf_counter()
            astar(grid, start, goal)
            rows.append((n / grid.blocked.size, t1 - t0, time.perf_counter() - t1))
            return path

        planner.search = timed
        run_episode(load_scenario(ref), planner, seed=0)
    r = np.array(rows).reshape(-1, 3)
    print(f"\nthe same on the {len(r)} replans of dstar-lite episodes on {', '.join(refs)} (median per bin; "
          "sum ratio = total D* Lite time over total A* time)")
    print(f"{'changed %':>11} {'replans':>7} {'A* ms':>8} {'D* Lite ms':>10} {'ratio':>6} {'sum ratio':>9}")
    edges = (0.0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1, 1.0)
    for lo, hi in zip(edges, edges[1:], strict=False):
        m = (r[:, 0] >= lo) & (r[:, 0] < hi)
        if m.any():
            print(f"{lo * 100:>5.1f}-{hi * 100:<5.1f} {int(m.sum()):>7} {np.median(r[m, 2]) * 1e3:>8.3f} "
                  f"{np.median(r[m, 1]) * 1e3:>10.3f} {np.median(r[m, 1] / r[m, 2]):>6.2f} "
                  f"{r[m, 1].sum() / r[m, 2].sum():>9.2f}", flush=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planners", default="astar,thetastar,dstar-lite,apf,vo")
    ap.add_argument("--repeat", type=int, default=3, help="episodes per planner (timings pooled)")
    ap.add_argument("--moving", action="store_true", help="also the world with a crossing cylinder")
    ap.add_argument("--closed-loop", action="store_true", help="tick times and ratios to raw mj_step in MuJoCo")
    ap.add_argument("--families", default=DEFAULT_FAMILIES, help="scenarios for --closed-loop (NAME:A..B ranges)")
    ap.add_argument("--repair", action="store_true", help="D* Lite's repair against A* from scratch")
    ap.add_argument("--trials", type=int, default=20, help="trials per changed fraction for --repair")
    ap.add_argument("--repair-families", default="swarm:0..4,crossing:0..2",
                    help="closed-loop dstar-lite episodes whose replans --repair also times")
    ap.add_argument("--pure", action="store_true", help="QUADPLAN_BACKEND=python: the kernels interpreted")
    args = ap.parse_args(argv)
    names = args.planners.split(",")
    unknown = set(names) - set(PLANNERS)
    if unknown:
        ap.error(f"unknown planner(s): {', '.join(sorted(unknown))}")
    table("experiment 2 (static): planning time per replan, warm replans pooled over repeats",
          PILLARS, names, args.repeat)
    if args.moving:
        table("experiment 2 + crossing cylinder (not in the paper)", PILLARS + (CROSSER,), names, args.repeat)
    if args.closed_loop:
        closed_loop_table(scenario_refs(args.families), names, args.repeat)
    if args.repair:
        repair_table(args.trials)
        repair_in_flight(scenario_refs(args.repair_families))


if __name__ == "__main__":
    main()
