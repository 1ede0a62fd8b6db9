"""Check that every generated world is feasible for every built-in planner, over many seeds per family.

For each family and seed, `generate(FAMILY, SEED)` and then check, independently of the generator's
own connected-component test:
- a grid planner's search finds a path: A* (quadplan.planners.astar, the planners' own 8-connected
  search) from the start's cell to the goal's cell on the planners' own occupancy grid
  (`OccupancyGrid.from_obstacles` at 0.1 m), inflated by the quad's radius + FEASIBILITY_MARGIN,
  holding the static obstacles and the movers that halt for good at their final point;
- start and goal keep CLEARANCE from every obstacle over the whole episode (static footprints
  exactly; movers by the smallest distance of their path, a bound for any horizon).
A 3-D family's world (quadplan.worlds.families3d) is checked on the voxel grid instead (0.1 m over the
arena's volume, the obstacles at rest for good inflated by QUAD_RADIUS + FEASIBILITY_MARGIN across and
the quad's half-height + FEASIBILITY_MARGIN up and down): start and goal voxels free and joined through
face neighbours only (stricter than the generator's 26-connected check); start and goal keep CLEARANCE
horizontally from every obstacle at every height (so the take-off column is clear).

    python benchmarks/feasibility.py                    # 10,000 seeds per family, 2-D and 3-D
    python benchmarks/feasibility.py --seeds 500 --family dense --family forest

Prints one line per family (feasible count, failures, seconds) and exits 1 if any world fails.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from scipy import ndimage

from quadplan.planners.astar import astar
from quadplan.worlds.families import CLEARANCE, FEASIBILITY_MARGIN, REGISTRY, feasibility_grid, generate
from quadplan.worlds.families3d import FAMILIES_3D, feasibility_voxels
from quadplan.worlds.geometry import bounding_radius
from quadplan.worlds.motion import min_center_distance


def world_ok_3d(family: str, seed: int) -> str | None:
    """None when the 3-D world `FAMILY:SEED` is feasible, else what fails."""
    s = generate(family, seed)
    grid = feasibility_voxels(s.obstacles, (*s.arena, s.arena_height), s.ceiling)
    ends = [(*s.start, s.start_altitude), s.goal3]
    if not (grid.free(ends[0]) and grid.free(ends[1])):
        return "start or goal voxel blocked"
    labels, _ = ndimage.label(~grid.blocked)
    if labels[grid.index_of(ends[0])] != labels[grid.index_of(ends[1])]:
        return "start and goal not joined on the voxel grid"
    return _ends_clear(s)


def world_ok(family: str, seed: int) -> str | None:
    """None when `FAMILY:SEED` is feasible, else what fails."""
    if family in FAMILIES_3D:
        return world_ok_3d(family, seed)
    s = generate(family, seed)
    grid = feasibility_grid(s.obstacles, s.arena, FEASIBILITY_MARGIN)
    cells, _ = astar(grid, grid.cell_of(s.start), grid.cell_of(s.goal))
    if cells is None:
        return "no grid path at the feasibility margin"
    return _ends_clear(s)


def _ends_clear(s) -> str | None:
    """Start and goal CLEARANCE from every footprint over the episode (a 3-D mover: its path's shadow)."""
    ends = np.array([s.start, s.goal])
    for o in s.obstacles:
        if o.moving:
            origin = o.position if o.motion.planar else o.origin
            d = np.min(min_center_distance(o.motion, origin, ends, o.half_height)) - bounding_radius(
                o.shape, o.radius, o.half_size)
        else:
            d = float(np.min(o.distance(ends)))
        if d < CLEARANCE - 1e-9:
            return f"{o.name} is {d:.3f} m from start or goal"
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10_000, help="seeds 0..N-1 per family")
    ap.add_argument("--family", action="append", choices=list(REGISTRY), help="family (default: all)")
    args = ap.parse_args(argv)
    failed = 0
    print(f"feasibility margin {FEASIBILITY_MARGIN:g} m beyond the quad's radius; seeds 0-{args.seeds - 1}")
    t_all = time.perf_counter()
    for family in args.family or REGISTRY:
        t0 = time.perf_counter()
        bad = [(seed, why) for seed in range(args.seeds) if (why := world_ok(family, seed)) is not None]
        dt = time.perf_counter() - t0
        failed += len(bad)
        print(f"{family:9s} {args.seeds - len(bad)}/{args.seeds} feasible  {dt:6.1f} s"
              + "".join(f"\n  {family}:{seed}: {why}" for seed, why in bad[:10]))
    print(f"total {time.perf_counter() - t_all:.1f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
