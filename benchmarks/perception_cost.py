"""What perception costs per scan, measured side by side in one run (issue 24's speed figures).

    python benchmarks/perception_cost.py [--rounds 7] [--scans 40] [--json out.json]

The rays' cost: `RayCaster.scan` (the pattern turned by the attitude, one `mujoco.mj_multiRay`, the noise
models, the `Scan`) for the default 64 × 48 depth camera and the 16 × 360 LiDAR, against `mj_multiRay`
alone on the same world-frame rays from the same pose, on a `forest` world (3-D, trees) and on `crossing`
(a 2-D family, movers). Poses: along the start-goal line at the flight height, facing the goal, the
movers where they are at mid-flight. Each round times every (world, sensor, method) back to back over
`--scans` scans per pose; a figure is its fastest round (the machine is shared: ratios drift less than
absolute times).

The pipeline after the rays (quadplan/perception/pipeline.py: the returns filtered, `explains`, the tracker,
the map's integration, then per tick the boxes and tracks as obstacles), measured inside flown episodes
under the default depth camera (64 × 48, 20 Hz) and the LiDAR, on the same two worlds, each stage timed
around its call. Per scan: `mj_multiRay` alone (timed around its call inside `RayCaster.scan`), the whole
`RayCaster.scan`, and the rest of perception against each: "after scan" is everything but
`RayCaster.scan`; "after multiRay" everything but `mj_multiRay` (the scan's turn of the rays, its noise
models and its `Scan` too), the issue's measure (target: at most 1.0 × `mj_multiRay`). And the whole
episode's wall time under `depth` and `lidar-16` against `oracle`, the same planner, scenario and seed,
flown in turn in each round (`--episodes-only` / `--scans-only` run one part).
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

from quadplan.flight.sim import EpisodeRun  # noqa: E402
from quadplan.perception import rays as rays_module  # noqa: E402
from quadplan.perception.rays import DEPTH, LIDAR, RayCaster, depth_directions, lidar_directions  # noqa: E402
from quadplan.worlds.scenario import load_scenario  # noqa: E402
from quadplan.worlds.world import build_world  # noqa: E402

WORLDS = ("forest:0", "crossing:0")
FLIGHTS = (("crossing:0", "vo"), ("crossing:0", "straight"), ("forest:0", "astar3d"), ("forest:0", "straight"))
CONDITIONS = ("oracle", "depth", "lidar-16")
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


def fly(ref: str, planner: str, condition: str, stages: dict | None = None) -> float:
    """Fly one episode (seed 0) and return its wall time, s; `stages` collects per-stage seconds and counts."""
    from quadplan.planners import make_planner

    p = make_planner(planner)
    run = EpisodeRun(load_scenario(ref), planner, 0, None, None, p, condition=condition)
    t0 = time.perf_counter()
    obs = run.start()
    if stages is not None:
        _instrument(run._sensor._perception, stages)
    try:
        p.seed(0)
        p.reset(obs)
        while (obs := run.next_tick()) is not None:
            try:
                sp = p.plan(obs)
            except Exception as e:  # noqa: BLE001 - a stuck planner ends its episode, as in run_episode
                run.end_with("stuck", str(e))
                break
            run.apply(sp)
    finally:
        rays_module.mujoco = mujoco
    return time.perf_counter() - t0


class _TimedMuJoCo:
    """The mujoco module as the rays module sees it, with `mj_multiRay` timed into `stages["multiray"]`."""

    def __init__(self, stages: dict):
        self._stages = stages

    def __getattr__(self, name):
        return getattr(mujoco, name)

    def mj_multiRay(self, *args):
        t0 = time.perf_counter()
        mujoco.mj_multiRay(*args)
        self._stages["multiray"] = self._stages.get("multiray", 0.0) + time.perf_counter() - t0


def _instrument(perception, stages: dict) -> None:
    """Time mj_multiRay, the rays, the scan's whole processing and the whole capture around their calls (the
    instance's methods wrapped, the rays module's mujoco swapped for a timed one until the flight ends; the
    code under test is unchanged)."""
    def timed(name, f):
        def call(*args, **kwargs):
            t0 = time.perf_counter()
            out = f(*args, **kwargs)
            stages[name] = stages.get(name, 0.0) + time.perf_counter() - t0
            stages[name + "#"] = stages.get(name + "#", 0) + 1
            return out
        return call

    rays_module.mujoco = _TimedMuJoCo(stages)
    perception.caster.scan = timed("rays", perception.caster.scan)
    perception._scan = timed("scan", perception._scan)
    perception.capture = timed("capture", perception.capture)


def measure_pipeline(rounds: int) -> list[dict]:
    """Per scan: mj_multiRay and the rays against the pipeline after them, in flown episodes (the round with
    the least after mj_multiRay)."""
    rows = []
    for ref in WORLDS:
        for condition in ("depth", "lidar-16"):
            best = None
            for _ in range(rounds):
                stages: dict = {}
                fly(ref, "straight", condition, stages)
                scans, ticks = stages["rays#"], stages["capture#"]
                multiray, rays = stages["multiray"] / scans, stages["rays"] / scans
                after = (stages["capture"] - stages["rays"]) / scans      # all but RayCaster.scan, per scan
                rest = (stages["capture"] - stages["multiray"]) / scans   # all but mj_multiRay, per scan
                row = dict(world=ref, condition=condition, scans=scans, ticks=ticks, multiray_us=multiray * 1e6,
                           rays_us=rays * 1e6, map_track_us=(stages["scan"] - stages["rays"]) / scans * 1e6,
                           obstacles_us_per_tick=(stages["capture"] - stages["scan"]) / ticks * 1e6,
                           after_us=after * 1e6, ratio=after / rays, rest_us=rest * 1e6,
                           rest_ratio=rest / multiray)
                if best is None or row["rest_us"] < best["rest_us"]:
                    best = row
            rows.append(best)
    return rows


def measure_episodes(rounds: int) -> list[dict]:
    """Whole-episode wall time per condition, fastest of `rounds` (conditions flown in turn each round)."""
    rows = []
    for ref, planner in FLIGHTS:
        fly(ref, planner, "depth")     # warm-up (kernels compiled, caches filled)
        times = {c: [] for c in CONDITIONS}
        for _ in range(rounds):
            for c in CONDITIONS:
                times[c].append(fly(ref, planner, c))
        best = {c: min(v) for c, v in times.items()}
        rows.append(dict(world=ref, planner=planner, **{f"{c}_s": best[c] for c in CONDITIONS},
                         **{f"{c}_ratio": best[c] / best["oracle"] for c in CONDITIONS[1:]}))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--scans", type=int, default=40, help="scans per pose per round")
    parser.add_argument("--json", help="also write the rows to this file")
    parser.add_argument("--flights", type=int, default=3, help="rounds of flown episodes")
    parser.add_argument("--scans-only", action="store_true", help="the rays alone")
    parser.add_argument("--episodes-only", action="store_true", help="the pipeline and the episodes alone")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.scans < 1 or args.flights < 1:
        print("error: perception_cost: --rounds, --scans and --flights must be >= 1", file=sys.stderr)
        return 2
    out = {}
    if not args.episodes_only:
        out["rays"] = _print_rays(args, measure(args.rounds, args.scans))
    if not args.scans_only:
        out["pipeline"] = rows = measure_pipeline(args.flights)
        print(f"\nThe pipeline after the rays, per scan, in flown episodes (planner straight, seed 0; fastest of "
              f"{args.flights})")
        print(f"{'':28} | {'multiRay':>8} {'scan':>5} | {'map+track':>9} {'obstacles':>9} | {'after scan':>14} | "
              f"{'after multiRay':>14}")
        print(f"{'world':12} {'condition':9} {'scans':>5} | {'us':>8} {'us':>5} | {'us':>9} {'us/tick':>9} | "
              f"{'us':>6} {'ratio':>7} | {'us':>6} {'ratio':>7}")
        for r in rows:
            print(f"{r['world']:12} {r['condition']:9} {r['scans']:5d} | {r['multiray_us']:8.0f} {r['rays_us']:5.0f} | "
                  f"{r['map_track_us']:9.0f} {r['obstacles_us_per_tick']:9.0f} | {r['after_us']:6.0f} "
                  f"{r['ratio']:7.2f} | {r['rest_us']:6.0f} {r['rest_ratio']:7.2f}")
        out["episodes"] = rows = measure_episodes(args.flights)
        print(f"\nWhole episodes, wall time (seed 0; fastest of {args.flights})")
        print(f"{'world':12} {'planner':9} | {'oracle s':>8} {'depth s':>8} {'lidar s':>8} | {'depth x':>7} "
              f"{'lidar x':>7}")
        for r in rows:
            print(f"{r['world']:12} {r['planner']:9} | {r['oracle_s']:8.2f} {r['depth_s']:8.2f} {r['lidar-16_s']:8.2f}"
                  f" | {r['depth_ratio']:7.2f} {r['lidar-16_ratio']:7.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


def _print_rays(args, rows: list[dict]) -> list[dict]:
    print(f"RayCaster.scan against mj_multiRay alone on the same rays (fastest of {args.rounds} rounds, "
          f"{args.scans} scans x {POSES} poses each; mujoco {mujoco.__version__})")
    print(f"{'world':12} {'sensor':13} {'rays':>5} {'obst':>4} {'hits':>5} | {'scan us':>8} {'us/ray':>7} | "
          f"{'multiRay us':>11} {'us/ray':>7} | {'ratio':>5}")
    for r in rows:
        print(f"{r['world']:12} {r['sensor']:13} {r['rays']:5d} {r['obstacles']:4d} {r['hit_share']:5.0%} | "
              f"{r['scan_us']:8.0f} {r['scan_us_per_ray']:7.3f} | {r['multiray_us']:11.0f} "
              f"{r['multiray_us_per_ray']:7.3f} | {r['ratio']:5.2f}")
    return rows


if __name__ == "__main__":
    sys.exit(main())
