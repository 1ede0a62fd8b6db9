"""`astar`: A* on the 8-connected occupancy grid, replanned as the moving obstacles move.

Reference: P. E. Hart, N. J. Nilsson, B. Raphael, "A Formal Basis for the Heuristic Determination of
Minimum Cost Paths", IEEE Trans. Systems Science and Cybernetics 4(2), 1968.

Octile moves and heuristic (the heuristic is exact on an empty grid, hence consistent), no corner
cutting, a binary-heap open list with lazy deletion (a node may sit in the heap several times; stale
entries are skipped when popped), ties on f broken towards the larger g, then towards the earlier
push. The grid, replan rate and follower are those of `quadplan.planners.grid`.

This function is the reference; `quadplan._fastgrid.astar` (C, an indexed heap on flat cell indices)
repeats it with the same tie-breaking and is used when it was built (see `grid.compiled_grid`).
"""

from __future__ import annotations

import heapq
import itertools

from quadplan.planners import register
from quadplan.planners.grid import Cell, GridPlanner, OccupancyGrid, compiled_grid, octile


def astar(grid: OccupancyGrid, start: Cell, goal: Cell,
          compiled: bool | None = None) -> tuple[list[Cell] | None, float]:
    """Shortest 8-connected path from start to goal on `grid`: (cells, cost in metres), or
    (None, inf) when the goal is unreachable or either end is blocked. `compiled` as in
    `grid.compiled_grid` (None: the compiled twin when it was built)."""
    fast = compiled_grid(compiled, grid.shape)
    if fast is not None:
        cells, cost = fast.astar(grid.blocked, start, goal)
        return cells, cost * grid.resolution
    if not (grid.is_free(start) and grid.is_free(goal)):
        return None, float("inf")
    g = {start: 0.0}            # in cells; metres only in the result
    parent = {start: start}
    closed = set()
    tie = itertools.count()  # keeps heap entries comparable without comparing cells
    open_heap = [(octile(start, goal), 0.0, next(tie), start)]
    while open_heap:
        _, neg_g, _, s = heapq.heappop(open_heap)
        if s in closed:
            continue            # a stale duplicate of a node already expanded with a smaller g
        if s == goal:
            path = [s]
            while path[-1] != start:
                path.append(parent[path[-1]])
            return path[::-1], g[goal] * grid.resolution
        closed.add(s)
        for t, cost in grid.neighbours(s):
            if t in closed:
                continue
            gt = g[s] + cost
            if gt < g.get(t, float("inf")):
                g[t] = gt
                parent[t] = s
                heapq.heappush(open_heap, (gt + octile(t, goal), -gt, next(tie), t))
    return None, float("inf")


@register
class AStar(GridPlanner):
    name = "astar"
    description = "A* on an 8-connected inflated occupancy grid, replanned every 0.5 s or when blocked"

    def search(self, grid: OccupancyGrid, start: Cell, goal: Cell) -> list[Cell] | None:
        return astar(grid, start, goal)[0]
