"""The grid planners' parts against another tree, in one process (issue 21's kernel figures).

    python benchmarks/grid_parts.py --before /path/to/tree [--planners astar,thetastar] [--worlds paper-static,swarm:1]
                                    [--rounds 30]

Each tree flies the world once with the planner and keeps its observations; at the tick a third of the way
in, each part is then timed on that tick's inputs, the two trees in turn, `--rounds` rounds of 50 calls,
keeping each side's fastest: the search from the quad's cell to the goal's, the grid of a replan (the static
layer copied, the movers' footprints packed and marked), the nearest free cell, the follower's tick, and a
replan's path for the follower (`world_path` and `set_path`). `--before` as for suite_vs_c.py (its package
copied as `quadplan_before`).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")
sys.path.insert(0, str(Path(__file__).resolve().parent))
from suite_vs_c import _episode_runners, renamed_copy  # noqa: E402


def parts(package: str, planner: str, world: str) -> dict:
    """The parts of `package`'s planner at a tick of its own flight of `world` (seed 0), as callables."""
    load, run = _episode_runners(package)
    make = importlib.import_module(f"{package}.planners").make_planner
    world_path = importlib.import_module(f"{package}.planners.grid").world_path
    seen = []

    class Keep:
        def on_start(self, *args):
            pass

        def on_tick(self, t, obs, setpoint, debug):
            seen.append(obs)

        def on_event(self, *args):
            pass

    run(load(world), planner, seed=0, observer=Keep())
    p = make(planner)
    p.reset(seen[0])
    p.plan(seen[0])
    obs = seen[len(seen) // 3]
    grid = p.current_grid(obs)
    start, goal = grid.nearest_free(grid.cell_of(obs.xy)), p._goal_cell
    cells = p.search(grid, start, goal)
    return {"search": lambda: p.search(grid, start, goal),
            "grid of a replan": lambda: p.current_grid(obs),
            "nearest free cell": lambda: grid.nearest_free(grid.cell_of(obs.xy)),
            "follower's tick": lambda: p.follower.setpoint(obs.xy, 1.0),
            "a replan's path": lambda: p.follower.set_path(world_path(grid, obs.xy, cells, obs.goal))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before", required=True, type=Path)
    ap.add_argument("--planners", default="astar,thetastar")
    ap.add_argument("--worlds", default="paper-static,swarm:1")
    ap.add_argument("--rounds", type=int, default=30)
    args = ap.parse_args(argv)
    sys.path.insert(0, tempfile.mkdtemp())
    renamed_copy(args.before, Path(sys.path[0]))
    print(f"{'planner':10s} {'world':14s} {'part':18s} {'now us':>8s} {'before us':>10s} {'ratio':>6s}")
    for planner in args.planners.split(","):
        for world in args.worlds.split(","):
            now, before = parts("quadplan", planner, world), parts("quadplan_before", planner, world)
            for name in now:
                best = {"now": float("inf"), "before": float("inf")}
                for r in range(args.rounds):
                    for side in (("now", "before") if r % 2 else ("before", "now")):
                        f = (now if side == "now" else before)[name]
                        t0 = time.perf_counter()
                        for _ in range(50):
                            f()
                        best[side] = min(best[side], (time.perf_counter() - t0) / 50)
                print(f"{planner:10s} {world:14s} {name:18s} {best['now'] * 1e6:8.2f} {best['before'] * 1e6:10.2f} "
                      f"{best['now'] / best['before']:6.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
