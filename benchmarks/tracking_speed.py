"""What tracking costs per scan, against the scan's own rays, measured side by side in one run.

    python benchmarks/tracking_speed.py [--rounds 5]

The default depth camera (64 x 48 = 3,072 rays, quadplan.perception.rays.DEPTH) on two sequences of
scans at 20 Hz, recorded once:
- `crossing:0 movers`: the quad hovering at the start facing the goal for 12 s while the two movers cross
  the view; the tracker gets the returns off the floor (what the pipeline hands it once the static map
  explains the rest: here there is no static obstacle), 100-700 points a scan;
- `forest:0 all`: five poses along the start-goal line among the trees, every return off the floor
  (the first scans of an episode, before the map explains anything), a few hundred points;
- `forest:0 +floor`: the same with the floor's returns too, nearly every ray's: the size of a whole scan.
Per sequence, each round times `Tracker.update` over the whole sequence (a fresh tracker, the sensor's
origin given), `cluster` alone on the same points, and `mujoco.mj_multiRay` for the scan's 3,072 rays from
the same poses in the same world states; a figure is its fastest round (the machine is shared: the ratio
drifts less than absolute times).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "disable")

import mujoco  # noqa: E402

from quadplan.perception.rays import DEPTH, RayCaster, depth_directions  # noqa: E402
from quadplan.perception.tracking import Tracker, cluster  # noqa: E402
from quadplan.worlds.scenario import load_scenario  # noqa: E402
from quadplan.worlds.world import build_world  # noqa: E402

RATE = 20.0
FLOOR = 0.1          # m: returns below are the floor's


def facing(world, fraction: float) -> tuple[np.ndarray, float]:
    """The point `fraction` along the start-goal line at the start altitude, and the yaw to the goal."""
    s = world.scenario
    start = np.array([*s.start, s.start_altitude])
    goal = np.array([*s.goal, s.start_altitude])
    return start + fraction * (goal - start), math.atan2(goal[1] - start[1], goal[0] - start[0])


def record(ref: str, states, floor: float = FLOOR) -> dict:
    """Scan `ref`'s world in each (time, fraction along the line) state: per scan the world state, the
    origin and the points above `floor`."""
    world = build_world(load_scenario(ref))
    camera = RayCaster(world.model, world.data, world.quad_body,
                       depth_directions(DEPTH["width"], DEPTH["height"], DEPTH["hfov"], DEPTH["vfov"], DEPTH["pitch"]),
                       DEPTH["range"], noise=DEPTH["noise"], dropout=DEPTH["dropout"], rng=np.random.default_rng(0))
    scans = []
    for t, fraction in states:
        set_state(world, t, fraction)
        scan = camera.scan()
        points = scan.points
        scans.append((t, fraction, scan.origin, np.ascontiguousarray(points[points[:, 2] > floor])))
    return dict(world=world, camera=camera, scans=scans)


def set_state(world, t: float, fraction: float) -> None:
    position, yaw = facing(world, fraction)
    world.data.qpos[world.qpos_adr:world.qpos_adr + 7] = [*position, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    world.move_obstacles(t)
    mujoco.mj_forward(world.model, world.data)


def time_tracker(case) -> float:
    tracker = Tracker()
    t0 = time.perf_counter()
    for t, _, origin, points in case["scans"]:
        tracker.update(t, points, origin=origin)
    return (time.perf_counter() - t0) / len(case["scans"])


def time_cluster(case) -> float:
    t0 = time.perf_counter()
    for _, _, _, points in case["scans"]:
        cluster(points, 0.3)
    return (time.perf_counter() - t0) / len(case["scans"])


def time_multiray(case) -> float:
    w, camera = case["world"], case["camera"]
    n = camera.rays
    geoms, dist = np.empty(n, np.int32), np.empty(n)
    total = 0.0
    for t, fraction, _, _ in case["scans"]:
        set_state(w, t, fraction)
        origin = w.data.xpos[w.quad_body].copy()
        rays = (camera.directions @ np.ascontiguousarray(w.data.xmat[w.quad_body].reshape(3, 3).T)).reshape(-1)
        t0 = time.perf_counter()
        mujoco.mj_multiRay(w.model, w.data, origin, rays, None, 1, w.quad_body, geoms, dist, None, n, camera.range)
        total += time.perf_counter() - t0
    return total / len(case["scans"])


def measure(rounds: int) -> list[dict]:
    cases = {
        "crossing:0 movers": record("crossing:0", [(n / RATE, 0.0) for n in range(int(12 * RATE))]),
        "forest:0 all": record("forest:0", [(0.0, f) for f in np.linspace(0.1, 0.9, 5) for _ in range(8)]),
        "forest:0 +floor": record("forest:0", [(0.0, f) for f in np.linspace(0.1, 0.9, 5) for _ in range(8)],
                                  floor=-math.inf),
    }
    times = {name: dict(update=[], cluster=[], multiray=[]) for name in cases}
    for _ in range(rounds + 1):           # the first round warms up (and is dropped)
        for name, case in cases.items():
            times[name]["update"].append(time_tracker(case))
            times[name]["cluster"].append(time_cluster(case))
            times[name]["multiray"].append(time_multiray(case))
    rows = []
    for name, case in cases.items():
        best = {k: min(v[1:]) for k, v in times[name].items()}
        sizes = [len(p) for _, _, _, p in case["scans"]]
        rows.append(dict(case=name, scans=len(sizes), points_mean=float(np.mean(sizes)), points_max=max(sizes),
                         rays=case["camera"].rays, update_us=best["update"] * 1e6, cluster_us=best["cluster"] * 1e6,
                         multiray_us=best["multiray"] * 1e6, ratio=best["update"] / best["multiray"]))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args(argv)
    if args.rounds < 1:
        print("error: tracking_speed: --rounds must be >= 1", file=sys.stderr)
        return 2
    rows = measure(args.rounds)
    print(f"Tracker.update against mj_multiRay for the scan's rays (default depth camera; fastest of "
          f"{args.rounds} rounds; mujoco {mujoco.__version__})")
    print(f"{'case':18} {'scans':>5} {'points':>11} | {'update us':>9} {'cluster us':>10} | "
          f"{'multiRay us':>11} | {'update/rays':>11}")
    for r in rows:
        print(f"{r['case']:18} {r['scans']:5d} {r['points_mean']:5.0f}/{r['points_max']:<5d} | {r['update_us']:9.0f} "
              f"{r['cluster_us']:10.0f} | {r['multiray_us']:11.0f} | {r['ratio']:11.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
