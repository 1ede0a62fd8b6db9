"""The occupancy map's cost against the rays it integrates, side by side in one run.

    python benchmarks/occupancy_speed.py [--scenarios dense:0,crossing:0] [--poses 20] [--repeat 5]

In each scenario (pillars and boxes everywhere; an open field with movers), from poses along its
start-goal line (1 m up, facing the goal), it casts a 64 x 48 depth scan (87 x 58 deg, 8 m) and a
16 x 360 LiDAR scan (+-15 deg, 8 m) with one `mujoco.mj_multiRay` call each, then integrates each scan
into an `OccupancyMap` over the arena (4 m high) at 0.1 and 0.2 m, pose after pose as a flight would.
Reported per scan, in microseconds: the rays, the map's `integrate`, `explains` of the scan's points
and `boxes()` after it (a new version each scan here: no cache), and the map's share of the rays'
cost. Returns from the floor (below one voxel) count as no return, as perception drops them: the ray
clears up to the floor. Times are CPU time of this process (the machine is shared: a preempted call
is not charged), each the best of `repeat` passes over the same poses, the rays and the map
alternating within each pass.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from quadplan.perception.occupancy import OccupancyMap  # noqa: E402
from quadplan.worlds.scenario import load_scenario  # noqa: E402
from quadplan.worlds.world import build_world  # noqa: E402

RANGE = 8.0
HEIGHT = 4.0


def pinhole(width, height, hfov, vfov) -> np.ndarray:
    """Unit rays (width x height, 3) of a camera looking along +x, row-major from the top left."""
    u = np.tan(np.radians(hfov) / 2) * np.linspace(1, -1, width)
    v = np.tan(np.radians(vfov) / 2) * np.linspace(1, -1, height)
    vv, uu = np.meshgrid(v, u, indexing="ij")
    rays = np.stack([np.ones_like(uu), uu, vv], axis=-1).reshape(-1, 3)
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def spinning(channels, vfov, azimuths) -> np.ndarray:
    elevation = np.radians(np.linspace(-vfov / 2, vfov / 2, channels))[:, None]
    azimuth = np.linspace(0, 2 * math.pi, azimuths, endpoint=False)[None, :]
    return np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                     np.sin(elevation) + 0 * azimuth], axis=-1).reshape(-1, 3)


def poses(scenario, n):
    (x0, y0), (x1, y1) = scenario.start, scenario.goal
    heading = math.atan2(y1 - y0, x1 - x0)
    rot = np.array([[math.cos(heading), -math.sin(heading), 0], [math.sin(heading), math.cos(heading), 0], [0, 0, 1]])
    for s in np.linspace(0.05, 0.95, n):
        yield np.array([x0 + s * (x1 - x0), y0 + s * (y1 - y0), 1.0]), rot


def cast(world, origin, vec, geomid, dist):
    mujoco.mj_multiRay(world.model, world.data, origin, vec.reshape(-1), None, True, world.quad_body, geomid, dist,
                       None, len(dist), RANGE)


def run(world, scenario, rays, resolution, n_poses, repeat):
    """Best-of-`repeat` microseconds per scan: (rays, integrate, explains, boxes), and the voxels walked."""
    sx, sy = scenario.arena
    n = len(rays)
    geomid, dist = np.empty(n, np.int32), np.empty(n)
    best = np.full(4, np.inf)
    for _ in range(repeat):
        grid = OccupancyMap((0, 0, 0), (sx, sy, HEIGHT), resolution)
        total = np.zeros(4)
        for origin, rot in poses(scenario, n_poses):
            vec = rays @ rot.T
            t0 = time.process_time()
            cast(world, origin, vec, geomid, dist)
            t1 = time.process_time()
            returned = (dist >= 0) & (dist <= RANGE)
            ends = origin + np.where(returned, dist, RANGE)[:, None] * vec
            hit = returned & (ends[:, 2] >= resolution)
            t2 = time.process_time()
            grid.integrate(origin, ends, hit)
            t3 = time.process_time()
            grid.explains(ends[hit])
            t4 = time.process_time()
            grid.boxes()
            t5 = time.process_time()
            total += (t1 - t0, t3 - t2, t4 - t3, t5 - t4)
        best = np.minimum(best, total / n_poses * 1e6)
    return best


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenarios", default="dense:0,crossing:0", help="2-D scenarios (default dense:0,crossing:0)")
    p.add_argument("--poses", type=int, default=20, help="poses along the start-goal line (default 20)")
    p.add_argument("--repeat", type=int, default=5, help="passes, the best kept (default 5)")
    args = p.parse_args(argv)
    scans = {"depth 64x48": pinhole(64, 48, 87.0, 58.0), "lidar 16x360": spinning(16, 30.0, 360)}
    for ref in args.scenarios.split(","):
        scenario = load_scenario(ref)
        world = build_world(scenario)
        for res in (0.1, 0.2):                   # compile first
            run(world, scenario, scans["depth 64x48"][:10], res, 2, 1)
        print(f"{ref}: {scenario.arena[0]:g} x {scenario.arena[1]:g} x {HEIGHT:g} m, range {RANGE:g} m, "
              f"{args.poses} poses, best of {args.repeat} (us per scan)")
        print(f"{'scan':14s} {'res':>5s} {'rays':>8s} {'integrate':>10s} {'explains':>9s} {'boxes':>8s} "
              f"{'integrate/rays':>15s} {'all/rays':>9s}")
        for name, rays in scans.items():
            for res in (0.1, 0.2):
                cost = run(world, scenario, rays, res, args.poses, args.repeat)
                print(f"{name:14s} {res:5.1f} {cost[0]:8.0f} {cost[1]:10.0f} {cost[2]:9.0f} {cost[3]:8.0f} "
                      f"{cost[1] / cost[0]:15.2f} {cost[1:].sum() / cost[0]:9.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
