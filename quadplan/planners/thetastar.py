"""`thetastar`: any-angle Theta* on the occupancy grid, replanned as the moving obstacles move.

Reference: A. Nash, K. Daniel, S. Koenig, A. Felner, "Theta*: Any-Angle Path Planning on Grids",
AAAI 2007 (basic Theta*).

A* whose parent pointers may skip cells: when the parent of the node being expanded sees a neighbour
(line of sight on the grid, see `OccupancyGrid.line_of_sight`), the neighbour is linked straight to
that parent with the Euclidean cost; otherwise it is linked to the node itself as in A*. The heuristic
is the Euclidean distance. Since every legal 8-connected move has line of sight, the shortcut is never
worse than the A* edge (triangle inequality) and Theta*'s path is never longer than A*'s. The grid,
replan rate and follower are those of `quadplan.planners.grid`.

The search is the kernel `quadplan.kernels.grid.grid_search` with `theta` (open-list entries
(f, push counter)); a summed-area table of the blocked cells answers the line of sight at once where
the segment's bounding box holds no blocked cell.
"""

from __future__ import annotations

import numpy as np

from quadplan.planners import register
from quadplan.planners.astar import SPACE, search_result
from quadplan.planners.grid import Cell, GridPlanner, OccupancyGrid


def theta_star(grid: OccupancyGrid, start: Cell, goal: Cell) -> tuple[list[Cell] | None, float]:
    """Any-angle path from start to goal: (vertex cells joined by line of sight, length in metres),
    or (None, inf) when the goal is unreachable or either end is blocked."""
    return search_result(grid, *SPACE.search(grid, start, goal, True))


@register
class ThetaStar(GridPlanner):
    name = "thetastar"
    description = "any-angle Theta* on an inflated occupancy grid, replanned every 0.5 s or when blocked"

    def search(self, grid: OccupancyGrid, start: Cell, goal: Cell) -> np.ndarray:
        return SPACE.search(grid, start, goal, True)[0]
