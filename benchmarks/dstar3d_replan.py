"""dstar-lite3d's incremental replan against a fresh astar3d search, side by side on the same grids.

    python benchmarks/dstar3d_replan.py [--scenario forest:3] [--seed 0]

A closed-loop episode of dstar-lite3d on the scenario with a mover added (a ball of radius 0.3 m
patrolling across the route at mid-arena, at the cruise altitude, 1 m/s). At every replan the grid the
shell built (static layer plus the mover's swept footprint) is given to D* Lite (`update` + `path`,
timed) and to astar3d's search (voxel_search guided by the static map's reverse cost-to-go, kept across
replans as astar3d keeps it; timed), and their costs are compared. The first replan (D* Lite's initial
search over the whole tie plateau) is reported apart as `cold`. Wall-clock numbers depend on the machine;
compare the two within one run.
"""

from __future__ import annotations

import argparse
import time
import tomllib

import numpy as np

from quadplan.flight.sim import EpisodeConfig, run_episode
from quadplan.kernels import voxel_search as vs
from quadplan.planners.dstar_lite3d import DStarLite3DPlanner
from quadplan.planners.grid3d import SPACE
from quadplan.worlds.scenario import load_scenario, parse_scenario, scenario_to_toml


class SideBySide(DStarLite3DPlanner):
    """dstar-lite3d, with astar3d's search run and timed on every grid it is given."""

    uses_reverse = True        # the shell keeps the static reverse search astar3d is guided by

    def reset(self, obs) -> None:
        super().reset(obs)
        self.rows: list[tuple[float, float, int, bool]] = []     # (dstar ms, astar ms, changed, same cost)

    def search(self, blocked, start, goal, reverse):
        t0 = time.perf_counter()
        path, cost = super().search(blocked, start, goal, reverse)
        t1 = time.perf_counter()
        work, n = SPACE.arrays(blocked.size)
        _, expect = vs.voxel_search(blocked, start, goal, False, *reverse(), *work, n)
        t2 = time.perf_counter()
        self.rows.append(((t1 - t0) * 1e3, (t2 - t1) * 1e3, self._dstar.changed, cost == expect))
        return path, cost


def with_mover(ref: str):
    s = load_scenario(ref)
    doc = tomllib.loads(scenario_to_toml(s))
    x = (s.start[0] + s.goal[0]) / 2
    z = s.start_z if s.start_z is not None else s.altitude
    doc["name"] = f"{s.name}-mover"
    doc.setdefault("obstacles", []).append({
        "name": "patrol", "shape": "sphere", "position": [x, 0.5, z], "radius": 0.3,
        "motion": {"kind": "waypoints", "points": [[x, s.arena[1] - 0.5, z]], "speed": 1.0}})
    return parse_scenario(doc, f"{s.name}-mover.toml")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="forest:3")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    s = with_mover(args.scenario)
    run_episode(s, DStarLite3DPlanner(), seed=args.seed)          # compile and warm caches
    planner = SideBySide()
    rec = run_episode(s, planner, seed=args.seed, config=EpisodeConfig(gust_std=0.0)).record
    rows = np.array([r[:3] for r in planner.rows])
    print(f"{s.name}: {rec['status']}, {len(rows)} replans, costs equal on {sum(r[3] for r in planner.rows)}")
    print(f"cold (first replan): dstar-lite3d {rows[0, 0]:.1f} ms, astar3d {rows[0, 1]:.1f} ms")
    warm = rows[1:]
    if len(warm):
        for label, q in (("median", 50), ("p95", 95)):
            d, a = np.percentile(warm[:, 0], q), np.percentile(warm[:, 1], q)
            print(f"warm {label}: dstar-lite3d {d:.2f} ms, astar3d {a:.2f} ms, ratio {d / a:.2f}")
        print(f"voxels changed per replan: median {np.median(warm[:, 2]):.0f}, max {warm[:, 2].max():.0f}")
        print(f"per-replan ratio dstar/astar: median {np.median(warm[:, 0] / warm[:, 1]):.2f}")


if __name__ == "__main__":
    main()
