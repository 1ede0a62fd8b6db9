"""`astar`: A* on the 8-connected occupancy grid, replanned as the moving obstacles move.

Reference: P. E. Hart, N. J. Nilsson, B. Raphael, "A Formal Basis for the Heuristic Determination of
Minimum Cost Paths", IEEE Trans. Systems Science and Cybernetics 4(2), 1968.

Octile moves and heuristic (the heuristic is exact on an empty grid, hence consistent), no corner
cutting, a binary-heap open list with lazy deletion (a node may sit in the heap several times; stale
entries are skipped when popped), ties on f broken towards the larger g, then towards the earlier
push. The grid, replan rate and follower are those of `quadplan.planners.grid`.

The search is the kernel `quadplan.kernels.grid.grid_search` (an indexed heap on flat cell indices
that pops each vertex where the lazy-deletion heap would).
"""

from __future__ import annotations

import threading

import numpy as np

from quadplan.kernels import grid as kernels
from quadplan.planners import register
from quadplan.planners.grid import Cell, GridPlanner, OccupancyGrid


class SearchSpace(threading.local):
    """The work arrays of `kernels.grid_search` for the last grid shape searched, kept between
    searches (each search touches only the vertices it reaches: no allocating or clearing the whole
    grid per search), one per thread."""

    shape: tuple[int, int] | None = None

    def search(self, grid: OccupancyGrid, start: Cell, goal: Cell, theta: bool) -> tuple[np.ndarray, float]:
        """(cells (n, 2), cost in cells) of A* or, with `theta`, Theta*; no cells when unreachable."""
        if grid.shape != self.shape:
            self.shape, self.arrays, self.searches = grid.shape, kernels.search_space(*grid.shape), 0
        self.searches += 1
        return kernels.grid_search(grid.blocked, start[0], start[1], goal[0], goal[1], theta, *self.arrays,
                                   self.searches)


SPACE = SearchSpace()


def search_result(grid: OccupancyGrid, cells, cost: float) -> tuple[list[Cell] | None, float]:
    """A search kernel's (cells (n, 2), cost in cells) as (list of cells or None, cost in metres)."""
    if len(cells) == 0:
        return None, cost
    return cell_list(cells), cost * grid.resolution


def cell_list(cells: np.ndarray) -> list[Cell]:
    """(n, 2) cells as a list of (i, j)."""
    return list(map(tuple, cells.tolist()))


def astar(grid: OccupancyGrid, start: Cell, goal: Cell) -> tuple[list[Cell] | None, float]:
    """Shortest 8-connected path from start to goal on `grid`: (cells, cost in metres), or
    (None, inf) when the goal is unreachable or either end is blocked."""
    return search_result(grid, *SPACE.search(grid, start, goal, False))


@register
class AStar(GridPlanner):
    name = "astar"
    description = "A* on an 8-connected inflated occupancy grid, replanned every 0.5 s or when blocked"

    def search(self, grid: OccupancyGrid, start: Cell, goal: Cell) -> np.ndarray:
        return SPACE.search(grid, start, goal, False)[0]
