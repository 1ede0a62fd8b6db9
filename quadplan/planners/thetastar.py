"""`thetastar`: any-angle Theta* on the occupancy grid, replanned as the moving obstacles move.

Reference: A. Nash, K. Daniel, S. Koenig, A. Felner, "Theta*: Any-Angle Path Planning on Grids",
AAAI 2007 (basic Theta*).

A* whose parent pointers may skip cells: when the parent of the node being expanded sees a neighbour
(line of sight on the grid, see `OccupancyGrid.line_of_sight`), the neighbour is linked straight to
that parent with the Euclidean cost; otherwise it is linked to the node itself as in A*. The heuristic
is the Euclidean distance. Since every legal 8-connected move has line of sight, the shortcut is never
worse than the A* edge (triangle inequality) and Theta*'s path is never longer than A*'s. The grid,
replan rate and follower are those of `quadplan.planners.grid`.

This function is the reference; `quadplan._fastgrid.theta_star` (C) repeats it with the same
tie-breaking and is used when it was built (see `grid.compiled_grid`).
"""

from __future__ import annotations

import heapq
import itertools
import math

from quadplan.planners import register
from quadplan.planners.grid import Cell, GridPlanner, OccupancyGrid, compiled_grid, euclid


def theta_star(grid: OccupancyGrid, start: Cell, goal: Cell,
               compiled: bool | None = None) -> tuple[list[Cell] | None, float]:
    """Any-angle path from start to goal: (vertex cells joined by line of sight, length in metres),
    or (None, inf) when the goal is unreachable or either end is blocked. `compiled` as in
    `grid.compiled_grid` (None: the compiled twin when it was built)."""
    fast = compiled_grid(compiled, grid.shape)
    if fast is not None:
        cells, cost = fast.theta_star(grid.blocked, start, goal)
        return cells, cost * grid.resolution
    if not (grid.is_free(start) and grid.is_free(goal)):
        return None, math.inf
    g = {start: 0.0}            # in cells; metres only in the result
    parent = {start: start}
    closed = set()
    tie = itertools.count()
    open_heap = [(euclid(start, goal), next(tie), start)]
    while open_heap:
        _, _, s = heapq.heappop(open_heap)
        if s in closed:
            continue
        if s == goal:
            path = [s]
            while path[-1] != start:
                path.append(parent[path[-1]])
            return path[::-1], g[goal] * grid.resolution
        closed.add(s)
        ps = parent[s]
        for t, cost in grid.neighbours(s):
            if t in closed:
                continue
            # Path 2 (through the parent of s) when visible, else path 1 (plain A* edge).
            if ps != s and grid.line_of_sight(ps, t):
                src, gt = ps, g[ps] + euclid(ps, t)
            else:
                src, gt = s, g[s] + cost
            if gt < g.get(t, math.inf):
                g[t] = gt
                parent[t] = src
                heapq.heappush(open_heap, (gt + euclid(t, goal), next(tie), t))
    return None, math.inf


@register
class ThetaStar(GridPlanner):
    name = "thetastar"
    description = "any-angle Theta* on an inflated occupancy grid, replanned every 0.5 s or when blocked"

    def search(self, grid: OccupancyGrid, start: Cell, goal: Cell) -> list[Cell] | None:
        return theta_star(grid, start, goal)[0]
