"""The grid planners' speed side by side with another checkout (e.g. main with its C), in one run.

    python benchmarks/grid_speed.py --against /path/to/other/checkout [--rounds 3]
                                    [--planners astar,thetastar,dstar-lite] [--families paper-static,swarm:0..2,...]
                                    [--startup]

Both checkouts fly the same closed-loop episodes (recording off) in worker processes, alternating
(this, other, this, other, ...) so that load on the machine falls on both alike. The episodes are
deterministic, so each tick's time (and each episode's wall time) is taken at its least disturbed,
the minimum over the rounds. Per planner x family: plan() time per tick (mean over all
ticks pooled over the family's scenarios), on the ticks that replanned and on the others, and the
episode wall time (sum over the family); the ratio is this checkout's over the other's.

`--startup`: the time a fresh process takes to import the grid planners and run each grid kernel
once (mark, line of sight, path check, nearest free cell, A*, Theta*, D* Lite), with an empty numba
cache (cold: compiling) and again with the cache it left (warm), in both checkouts.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve()
DEFAULT_FAMILIES = "paper-static,paper-dynamic,sparse:0..2,dense:0..2,crossing:0..2,trap:0..2,corridor:0..2,swarm:0..2"


# -- in a worker (the checkout under test is on sys.path) --------------------------------------------


def fly(planners: list[str], refs: list[str]) -> dict:
    """Per planner and scenario: plan() seconds of every tick, whether it replanned, episode wall time."""
    from quadplan.flight.sim import run_episode
    from quadplan.planners import make_planner
    from quadplan.worlds.scenario import load_scenario

    scenarios = {ref: load_scenario(ref) for ref in refs}
    out: dict = {}
    for name in planners:
        run_episode(scenarios[refs[0]], name, seed=0)      # warm up: caches, first calls
        for ref in refs:
            planner = make_planner(name)
            plan, ticks = planner.plan, []

            def timed(obs, plan=plan, planner=planner, ticks=ticks):
                t0 = time.perf_counter()
                sp = plan(obs)
                ticks.append((time.perf_counter() - t0, planner._replanned))
                return sp

            planner.plan = timed
            rec = run_episode(scenarios[ref], planner, seed=0).record
            out[f"{name} | {ref}"] = {"ticks": ticks, "wall": rec["wall_time"]}
    return out


def startup() -> float:
    """Import the grid planners and run each grid kernel once; seconds from before the imports."""
    t0 = time.perf_counter()
    import numpy as np

    from quadplan.planners.astar import astar
    from quadplan.planners.base import ObstacleState
    from quadplan.planners.dstar_lite import DStarLitePlanner
    from quadplan.planners.grid import OccupancyGrid
    from quadplan.planners.thetastar import theta_star

    mover = ObstacleState("m", "cylinder", np.array([2.0, 2.0]), np.array([0.5, 0.2]), radius=0.3, moving=True)
    box = ObstacleState("b", "box", np.array([1.0, 3.0]), np.zeros(2), half_size=(0.3, 0.2), yaw=0.4)
    grid = OccupancyGrid.from_obstacles((4.0, 4.0), [mover, box], 0.3, 0.1, sweep_horizon=1.0)
    start, goal = grid.nearest_free((0, 0)), grid.nearest_free((39, 39))
    grid.line_of_sight(start, goal)
    astar(grid, start, goal)
    theta_star(grid, start, goal)
    planner = DStarLitePlanner()     # D* Lite and the path check through the shell
    from quadplan.planners.base import Observation

    for k in range(12):
        obs = Observation(time=0.1 * k, position=np.array([0.3, 0.3, 1.0]), velocity=np.zeros(3), yaw=0.0,
                          goal=np.array([3.7, 3.7]), goal_tolerance=0.3, arena=(4.0, 4.0), altitude=1.0,
                          quad_radius=0.1, obstacles=(mover, box))
        if k == 0:
            planner.reset(obs)
        planner.plan(obs)
    return time.perf_counter() - t0


def worker(args) -> None:
    if args.worker == "startup":
        print(json.dumps({"seconds": startup()}))
    else:
        from planning_time import scenario_refs  # ('NAME:A..B' ranges; imports quadplan, hence here)

        print(json.dumps(fly(args.planners.split(","), scenario_refs(args.families))))


# -- the driver ----------------------------------------------------------------------------------------


def run_in(tree: Path, argv: list[str], env: dict | None = None) -> dict:
    env = {**os.environ, "MUJOCO_GL": "disable", "PYTHONPATH": str(tree), **(env or {})}
    out = subprocess.run([sys.executable, str(HERE), *argv], cwd=tree, env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def least_disturbed(runs: list[dict]) -> dict:
    """The episodes are deterministic (the same ticks in every round): each tick's time and each
    episode's wall time at their least disturbed, the minimum over the rounds."""
    out = {}
    for key in runs[0]:
        ticks = [run[key]["ticks"] for run in runs]
        assert all(len(t) == len(ticks[0]) for t in ticks), f"{key}: the rounds flew different episodes"
        out[key] = {"ticks": [(min(t[k][0] for t in ticks), ticks[0][k][1]) for k in range(len(ticks[0]))],
                    "wall": min(run[key]["wall"] for run in runs)}
    return out


def by_family(cells: dict) -> dict:
    """Per planner | family: ms per plan() call (all ticks, replanning ones, the others) and the
    episode wall time summed over the family's scenarios."""
    pooled: dict = {}
    for key, cell in cells.items():
        name, ref = key.split(" | ")
        p = pooled.setdefault(f"{name} | {ref.partition(':')[0]}", {"ticks": [], "wall": 0.0})
        p["ticks"] += cell["ticks"]
        p["wall"] += cell["wall"]
    out = {}
    for key, p in pooled.items():
        ms = [t * 1e3 for t, _ in p["ticks"]]
        replan = [t * 1e3 for t, r in p["ticks"] if r]
        rest = [t * 1e3 for t, r in p["ticks"] if not r]
        out[key] = {"tick": statistics.fmean(ms), "replan": statistics.fmean(replan) if replan else math.nan,
                    "rest": statistics.fmean(rest) if rest else math.nan, "wall": p["wall"]}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--against", type=Path, help="the other checkout (its C extensions built)")
    p.add_argument("--rounds", type=int, default=3, help="alternating rounds of episodes (0: --startup alone)")
    p.add_argument("--planners", default="astar,thetastar,dstar-lite")
    p.add_argument("--families", default=DEFAULT_FAMILIES)
    p.add_argument("--startup", action="store_true", help="also cold and warm start of a process")
    p.add_argument("--worker", choices=("fly", "startup"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        worker(args)
        return 0
    if args.against is None:
        p.error("--against is required")
    this, other = HERE.parents[1], args.against.resolve()
    fly_argv = ["--worker", "fly", "--planners", args.planners, "--families", args.families]
    runs: dict[str, list[dict]] = {"this": [], "other": []}
    for r in range(args.rounds):
        for side, tree in (("this", this), ("other", other)):
            runs[side].append(run_in(tree, fly_argv))
        print(f"round {r + 1} of {args.rounds} done", file=sys.stderr, flush=True)
    best = {side: by_family(least_disturbed(r)) for side, r in runs.items() if r}
    print(f"this: {this}   other: {other}   {args.rounds} alternating rounds, each tick and episode at its "
          "least disturbed; ms per plan() call, s of episode wall time summed over the family; ratio = this / other")
    print(f"{'planner | family':<26} {'tick':>7} {'other':>7} {'ratio':>6}   {'replan':>7} {'other':>7} {'ratio':>6}   "
          f"{'no-replan':>9} {'other':>7} {'ratio':>6}   {'wall s':>7} {'other':>7} {'ratio':>6}")
    for key in best.get("this", {}):
        a, b = best["this"][key], best["other"][key]
        row = f"{key:<26}"
        for k, width in (("tick", 7), ("replan", 7), ("rest", 9), ("wall", 7)):
            row += f" {a[k]:>{width}.3f} {b[k]:>7.3f} {a[k] / b[k]:>6.2f}  "
        print(row)
    if args.startup:
        print("\nstartup: import the grid planners and run each grid kernel once (s); numba cache empty / warm")
        for side, tree in (("this", this), ("other", other)):
            with tempfile.TemporaryDirectory() as cache:
                env = {"NUMBA_CACHE_DIR": cache}
                cold = run_in(tree, ["--worker", "startup"], env)["seconds"]
                warm = min(run_in(tree, ["--worker", "startup"], env)["seconds"] for _ in range(3))
            print(f"  {side:<6} {str(tree):<24} cold {cold:7.3f}   warm {warm:7.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
