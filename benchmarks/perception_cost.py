"""What perception costs per scan, measured side by side in one run (issue 24's speed figures).

    python benchmarks/perception_cost.py [--rounds 7] [--scans 40] [--json out.json]

The rays' cost: `RayCaster.scan` (the pattern turned by the attitude, one `mujoco.mj_multiRay`, the noise
models, the `Scan`) for the default 64 × 48 depth camera and the 16 × 360 LiDAR, against `mj_multiRay`
alone on the same world-frame rays from the same pose, on a `forest` world (3-D, trees) and on `crossing`
(a 2-D family, movers). Poses: along the start-goal line at the flight height, facing the goal, the
movers where they are at mid-flight. Each round times every (world, sensor, method) back to back over
`--scans` scans per pose; a figure is its fastest round (the machine is shared: ratios drift less than
absolute times). The pipeline's own stages (map, tracking) are for the pipeline to add here.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import mujoco
import numpy as np

os.environ.setdefault("MUJOCO_GL", "disable")

from quadplan.perception.rays import DEPTH, LIDAR, RayCaster, depth_directions, lidar_directions  # noqa: E402
from quadplan.worlds.scenario import load_scenario  # noqa: E402
from quadplan.worlds.world import build_world  # noqa: E402

WORLDS = ("forest:0", "crossing:0")
SENSORS = {
    "depth 64x48": (lambda: depth_directions(DEPTH["width"], DEPTH["height"], DEPTH["hfov"], DEPTH["vfov"],
                                             DEPTH["pitch"]), DEPTH),
    "lidar 16x360": (lambda: lidar_directions(LIDAR["channels"], LIDAR["vfov"], LIDAR["azimuth_samples"]), LIDAR),
}
POSES = 5


def poses(world) -> list[tuple[np.ndarray, np.ndarray]]:
    """(position, quaternion) along the start-goal line at the flight height, facing the goal."""
    s = world.scenario
    start = np.array([*s.start, s.start_altitude])
    goal = np.array(s.goal3 if s.goal_z is not None else [*s.goal, start[2]])
    yaw = math.atan2(goal[1] - start[1], goal[0] - start[0])
    quat = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    return [(start + f * (goal - start), quat) for f in np.linspace(0.1, 0.9, POSES)]


def place(world, position, quat) -> None:
    a = world.qpos_adr
    world.data.qpos[a:a + 3] = position
    world.data.qpos[a + 3:a + 7] = quat
    mujoco.mj_forward(world.model, world.data)


def measure(rounds: int, scans: int) -> list[dict]:
    cases = []
    for ref in WORLDS:
        world = build_world(load_scenario(ref))
        world.move_obstacles(world.scenario.time_limit / 4)
        for sensor, (pattern, spec) in SENSORS.items():
            caster = RayCaster(world.model, world.data, world.quad_body, pattern(), spec["range"],
                               noise=spec["noise"], dropout=spec["dropout"], rng=np.random.default_rng(0))
            cases.append(dict(world=world, ref=ref, sensor=sensor, caster=caster, scan=[], multiray=[], hits=0))

    def time_scan(case):
        w = case["world"]
        total = 0.0
        for position, quat in poses(w):
            place(w, position, quat)
            t0 = time.perf_counter()
            for _ in range(scans):
                scan = case["caster"].scan()
            total += time.perf_counter() - t0
            case["hits"] += int(scan.hit.sum())
        return total / (POSES * scans)

    def time_multiray(case):
        w, c = case["world"], case["caster"]
        n = c.rays
        geoms, dist = np.empty(n, np.int32), np.empty(n)
        total = 0.0
        for position, quat in poses(w):
            place(w, position, quat)
            origin = w.data.xpos[w.quad_body].copy()
            rays = (c.directions @ w.data.xmat[w.quad_body].reshape(3, 3).T).reshape(-1)
            t0 = time.perf_counter()
            for _ in range(scans):
                mujoco.mj_multiRay(w.model, w.data, origin, rays, None, 1, w.quad_body, geoms, dist, None, n, c.range)
            total += time.perf_counter() - t0
        return total / (POSES * scans)

    for case in cases:            # warm-up
        time_scan(case)
        time_multiray(case)
    for _ in range(rounds):
        for case in cases:
            case["scan"].append(time_scan(case))
            case["multiray"].append(time_multiray(case))
    rows = []
    for case in cases:
        n = case["caster"].rays
        scan, multiray = min(case["scan"]), min(case["multiray"])
        rows.append(dict(world=case["ref"], sensor=case["sensor"], rays=n, obstacles=len(case["world"].obstacles),
                         scan_us=scan * 1e6, multiray_us=multiray * 1e6, scan_us_per_ray=scan * 1e6 / n,
                         multiray_us_per_ray=multiray * 1e6 / n, ratio=scan / multiray,
                         hit_share=case["hits"] / ((rounds + 1) * POSES * n)))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--scans", type=int, default=40, help="scans per pose per round")
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.scans < 1:
        print("error: perception_cost: --rounds and --scans must be >= 1", file=sys.stderr)
        return 2
    rows = measure(args.rounds, args.scans)
    print(f"RayCaster.scan against mj_multiRay alone on the same rays (fastest of {args.rounds} rounds, "
          f"{args.scans} scans x {POSES} poses each; mujoco {mujoco.__version__})")
    print(f"{'world':12} {'sensor':13} {'rays':>5} {'obst':>4} {'hits':>5} | {'scan us':>8} {'us/ray':>7} | "
          f"{'multiRay us':>11} {'us/ray':>7} | {'ratio':>5}")
    for r in rows:
        print(f"{r['world']:12} {r['sensor']:13} {r['rays']:5d} {r['obstacles']:4d} {r['hit_share']:5.0%} | "
              f"{r['scan_us']:8.0f} {r['scan_us_per_ray']:7.3f} | {r['multiray_us']:11.0f} "
              f"{r['multiray_us_per_ray']:7.3f} | {r['ratio']:5.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
