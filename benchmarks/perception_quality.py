"""How well perception sees, against the truth (issue 24's quality figures).

    python benchmarks/perception_quality.py [--seeds 3] [--first-seed 0] [--only maps|tracks]
        [--conditions depth,lidar-16] [--json out.json]

The map, in static worlds scanned along flown episodes (`paper-static` with astar, `forest` with astar3d,
under `depth` and `lidar-16`, default noise), at the episode's end:
  precision  the occupied voxels whose centre lies within 1.5 voxels of a true surface (the voxel itself or
             its neighbour holds the surface): the obstacles' solids, the floor, a ceiling;
  recall     the true surface voxels in view found: every voxel that holds a noise-free return of some scan
             (the same rays cast again without noise or dropout, the floor and the arena's top left out as
             the pipeline leaves them out) that the map explains (it or a face neighbour is occupied).
The tracks, on `crossing` (movers crossing the route) flown by vo under `depth` and `lidar-16`: at each tick
a true mover is in view when the newest scan returned from it; it is tracked when a moving obstacle of the
planner's observation lies within MATCH m of it. Position and velocity RMS errors are over the tracked
(mover, tick) pairs (horizontal: crossing is a 2-D world), the untracked share over the in-view pairs, and
the false share is the moving obstacles the planner saw farther than MATCH from every true mover.
Targets (issue 24): precision and recall >= 0.95; position RMS <= 0.15 m, velocity RMS <= 0.3 m/s.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

os.environ.setdefault("MUJOCO_GL", "disable")

from quadplan.flight.sensing import _solid_distance  # noqa: E402
from quadplan.flight.sim import EpisodeRun  # noqa: E402
from quadplan.perception.rays import RayCaster  # noqa: E402
from quadplan.planners import PlannerStuck, make_planner  # noqa: E402
from quadplan.worlds.scenario import load_scenario  # noqa: E402

MAPS = (("paper-static", "astar"), ("forest", "astar3d"))
CONDITIONS = ("depth", "lidar-16")
MATCH = 1.0             # m: a moving obstacle this close to a true mover is its track


def fly(ref: str, planner: str, condition: str, seed: int, on_tick=None, on_scan=None) -> EpisodeRun:
    """Fly one episode; `on_scan(perception, scan)` after every scan, `on_tick(run, view)` at every tick."""
    p = make_planner(planner)
    run = EpisodeRun(load_scenario(ref), planner, seed, None, None, p, condition=condition)
    view = run.start()
    perception = run._sensor._perception
    if on_scan is not None:
        cast = perception.caster.scan

        def scan():
            out = cast()
            on_scan(perception, out)
            return out
        perception.caster.scan = scan
    p.seed(seed)
    p.reset(view)
    while (view := run.next_tick()) is not None:
        if on_tick is not None:
            on_tick(run, view)
        try:
            sp = p.plan(view)
        except PlannerStuck as e:
            run.end_with("stuck", str(e))
            break
        run.apply(sp)
    return run


def map_quality(ref: str, planner: str, condition: str, seed: int) -> dict:
    truth_voxels: set[tuple[int, int, int]] = set()
    twin = {}

    def on_scan(perception, scan):
        if "caster" not in twin:       # the same rays without noise or dropout
            c = perception.caster
            twin["caster"] = RayCaster(c.model, c.data, c.body, c.directions, c.range, rng=np.random.default_rng(0))
        exact = twin["caster"].scan()
        pts = exact.points
        pts = pts[(pts[:, 2] >= perception._floor) & (pts[:, 2] <= perception._top)]
        m = perception.map
        idx = np.floor((pts - m.lower) / m.resolution).astype(int)
        inside = np.all((idx >= 0) & (idx < np.array(m.shape)), axis=1)
        truth_voxels.update(map(tuple, idx[inside].tolist()))

    run = fly(f"{ref}:{seed}" if ref == "forest" else ref, planner, condition, seed, on_scan=on_scan)
    m = run._sensor._perception.map
    s = run.scenario
    occupied = m.occupied_voxels()
    centres = m.lower + (occupied + 0.5) * m.resolution
    obstacles = run.truth.obstacles
    near = np.zeros(len(centres), bool)
    for k, (x, y, z) in enumerate(centres.tolist()):
        d = min([abs(z)] + ([abs(s.arena_height - z)] if s.ceiling else [])
                + [abs(_solid_distance(o, float(o.position[0]), float(o.position[1]), x, y, z)) for o in obstacles])
        near[k] = d <= 1.5 * m.resolution
    seen = np.array(sorted(truth_voxels), dtype=float).reshape(-1, 3)
    found = m.explains(m.lower + (seen + 0.5) * m.resolution) if len(seen) else np.zeros(0, bool)
    return dict(world=f"{ref}:{seed}" if ref == "forest" else ref, planner=planner, condition=condition, seed=seed,
                status=run.status, occupied=len(occupied), precision=float(near.mean()) if len(near) else math.nan,
                surface_voxels=len(seen), recall=float(found.mean()) if len(found) else math.nan)


def track_quality(condition: str, seed: int) -> dict:
    pos, vel = [], []
    tally = dict(in_view=0, untracked=0, reported=0, false=0)

    def on_tick(run, view):
        truth = run.truth
        visible = run._sensor.last_visible
        movers = [(o, v) for o, v in zip(truth.obstacles, visible, strict=True) if o.moving]
        tracks = view.moving_obstacles
        for o, seen in movers:
            if not seen:
                continue
            tally["in_view"] += 1
            d = [float(np.linalg.norm(k.position - o.position)) for k in tracks]
            if not d or min(d) > MATCH:
                tally["untracked"] += 1
                continue
            k = tracks[int(np.argmin(d))]
            pos.append(min(d))
            vel.append(float(np.linalg.norm(k.velocity - o.velocity)))
        for k in tracks:
            tally["reported"] += 1
            if all(np.linalg.norm(k.position - o.position) > MATCH for o, _ in movers):
                tally["false"] += 1

    run = fly(f"crossing:{seed}", "vo", condition, seed, on_tick=on_tick)
    return dict(world=f"crossing:{seed}", condition=condition, seed=seed, status=run.status, pairs=len(pos),
                position_rms=_rms(pos), velocity_rms=_rms(vel),
                untracked_share=tally["untracked"] / tally["in_view"] if tally["in_view"] else math.nan,
                false_share=tally["false"] / tally["reported"] if tally["reported"] else math.nan, **tally)


def _rms(values: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if values else math.nan


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="N seeds per world and condition")
    parser.add_argument("--first-seed", type=int, default=0,
                        help="seeds first..first+N-1 (develop on seeds the reported figures do not use)")
    parser.add_argument("--only", choices=("maps", "tracks"), help="measure only the map or only the tracks")
    parser.add_argument("--conditions", default=",".join(CONDITIONS),
                        help="comma-separated, of " + ", ".join(CONDITIONS))
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args(argv)
    conditions = [c for c in args.conditions.split(",") if c]
    if args.seeds < 1 or args.first_seed < 0 or not conditions or not set(conditions) <= set(CONDITIONS):
        print("error: perception_quality: --seeds must be >= 1, --first-seed >= 0, --conditions of "
              + ", ".join(CONDITIONS), file=sys.stderr)
        return 2
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    maps = [] if args.only == "tracks" else [map_quality(ref, planner, c, seed) for ref, planner in MAPS
                                             for c in conditions for seed in seeds]
    if maps:
        _print_maps(maps)
    tracks = [] if args.only == "maps" else [track_quality(c, seed) for c in conditions for seed in seeds]
    if tracks:
        _print_tracks(tracks, conditions)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"maps": maps, "tracks": tracks}, f, indent=1)
    return 0


def _print_maps(maps: list[dict]) -> None:
    print("The map against true surfaces, at the end of flown episodes (precision: occupied voxels within 1.5 "
          "voxels of a surface; recall: surface voxels in view explained)")
    print(f"{'world':14} {'planner':8} {'condition':9} {'status':8} | {'occupied':>8} {'precision':>9} | "
          f"{'surface':>7} {'recall':>6}")
    for r in maps:
        print(f"{r['world']:14} {r['planner']:8} {r['condition']:9} {r['status']:8} | {r['occupied']:8d} "
              f"{r['precision']:9.3f} | {r['surface_voxels']:7d} {r['recall']:6.3f}")


def _print_tracks(tracks: list[dict], conditions: list[str]) -> None:
    print(f"\nTracks of movers on crossing (vo), against the truth (matched within {MATCH} m)")
    print(f"{'world':12} {'condition':9} {'status':8} | {'pairs':>5} {'pos RMS m':>9} {'vel RMS m/s':>11} | "
          f"{'in view':>7} {'untracked':>9} | {'false':>5}")
    for r in tracks:
        print(f"{r['world']:12} {r['condition']:9} {r['status']:8} | {r['pairs']:5d} {r['position_rms']:9.3f} "
              f"{r['velocity_rms']:11.3f} | {r['in_view']:7d} {r['untracked_share']:9.1%} | {r['false_share']:5.1%}")
    for c in conditions:
        rows = [r for r in tracks if r["condition"] == c]
        n = sum(r["pairs"] for r in rows)
        p = math.sqrt(sum(r["position_rms"] ** 2 * r["pairs"] for r in rows if r["pairs"]) / n) if n else math.nan
        v = math.sqrt(sum(r["velocity_rms"] ** 2 * r["pairs"] for r in rows if r["pairs"]) / n) if n else math.nan
        iv, rep = sum(r["in_view"] for r in rows), sum(r["reported"] for r in rows)
        print(f"pooled {c:9}: position RMS {p:.3f} m, velocity RMS {v:.3f} m/s over {n} pairs; untracked "
              f"{sum(r['untracked'] for r in rows) / iv if iv else math.nan:.1%} of {iv} in view; false "
              f"{sum(r['false'] for r in rows) / rep if rep else math.nan:.1%} of {rep} reported; "
              f"{sum(r['status'] != 'success' for r in rows)} flights not successful")


if __name__ == "__main__":
    sys.exit(main())
