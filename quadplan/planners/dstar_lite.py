"""`dstar-lite`: incremental replanning with D* Lite as footprints enter and leave grid cells.

Reference: S. Koenig, M. Likhachev, "D* Lite", AAAI 2002 — the optimized version (its Figure 4; also
"Fast Replanning for Navigation in Unknown Terrain", IEEE Trans. Robotics 21(3), 2005).

The search runs backwards from the goal, so when the robot moves only the heuristic's origin moves
and the queue keys are kept valid lower bounds by the offset k_m. Between replans the grid planner
hands over the new occupancy; every cell whose state changed (blocked -> free as well as free ->
blocked: a moving obstacle frees the cells it leaves) changes the costs of the edges into and out of
it and of the diagonal edges that cut its corners. For each vertex u with changed out-edges the
optimized rules apply: a cheaper edge can only lower rhs(u) (take the min), a dearer edge forces a
full recomputation of rhs(u) only if rhs(u) was achieved through it.

All values are kept in cells with the grid's dyadic sqrt(2), so sums are exact: the lexicographic
key comparisons see the ties that exist (keys tie along every shortest path with an exact heuristic)
instead of breaking them by rounding, which would stop the search early with wrong g-values.

Ties. With an exact octile heuristic every cell of the parallelogram between start and goal has the
same k1 in open space, and the paper's k2 = min(g, rhs) expands all of them before the start (the
smaller g first): on a 100 x 100 grid hundreds of cells where A*, ties broken towards the larger g,
expands the path. Here ties on k1 go first to the underconsistent vertices (g < rhs, in cell order),
then to the others towards the larger g, so a search runs along the tie plateau to the start as A*'s
does. Still correct: an overconsistent vertex expanded with a wrong rhs has a k1 strictly above that of
some inconsistent vertex on its shortest path (as in A*, ties play no part); one whose rhs rests on a
stale, too small g leads along locally consistent vertices to an underconsistent one with k1 no larger,
which is ordered first; the same two arguments for the start keep the stopping rule sound. Checked
against fresh A* and an independent Dijkstra on random grids, changes and moves (tests/test_dstar_lite.py).

Graph: the 8-connected grid of `quadplan.planners.grid` (no corner cutting), octile costs and
heuristic, an indexed binary heap on flat cell indices ordered by (k1, k2, cell) for the priority
queue U (a vertex sits in it once, with its current key). The start may be any free cell (the robot
need not follow the planned path exactly), so ComputeShortestPath runs after every start move.

`DStarLite` holds the state in numpy arrays (g, rhs and the queue over flat cell indices, its own
copy of the occupancy); the kernels in `quadplan.kernels.grid` do the work. It is fed the new
occupancy and finds the cells that changed by comparing it with its copy: exactly those cells and
their neighbours are repaired, less the neighbours that are unreached and surrounded by unreached
cells (their rhs stays inf whatever their edges cost; `near` counts the finite g around each cell).
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import grid as kernels
from quadplan.planners import register
from quadplan.planners.astar import cell_list
from quadplan.planners.grid import Cell, GridPlanner, OccupancyGrid

INF = math.inf


class DStarLite:
    """D* Lite on an occupancy grid. Construct, then `update(grid, start)` whenever the occupancy
    changes or the robot moves; `path()` and `cost` give the current shortest path."""

    def __init__(self, grid: OccupancyGrid, start: Cell, goal: Cell):
        self.resolution = grid.resolution
        self.cells = grid.blocked.copy()
        self.shape = grid.shape
        self.goal, self.start, self.km, self._stamp = self._cell(goal), self._cell(start), 0.0, 0
        (self.g, self.rhs, self.near, self.mark, self.keys, self.verts, self.pos,
         self._n) = kernels.dstar_init(self.cells, self._flat(self.start), self._flat(self.goal))

    def _cell(self, cell) -> Cell:
        i, j = int(cell[0]), int(cell[1])
        if not (0 <= i < self.shape[0] and 0 <= j < self.shape[1]):
            raise ValueError(f"cell {cell} outside the grid {self.shape}")
        return i, j

    def _flat(self, cell: Cell) -> int:
        return cell[0] * self.shape[1] + cell[1]

    def update(self, grid: OccupancyGrid, start: Cell) -> int:
        """Move the start to `start`, take over the occupancy of `grid`, replan incrementally.

        Returns the number of cells whose occupancy changed."""
        if grid.shape != self.shape:
            raise ValueError("grid shape changed")
        last, self.start = self.start, self._cell(start)
        self._stamp += 1
        self._n, changed, self.km = kernels.dstar_update(
            self.cells, grid.blocked, self.g, self.rhs, self.near, self.keys, self.verts, self.pos, self._n, self.mark,
            self._stamp, self._flat(last), self._flat(self.start), self._flat(self.goal), self.km)
        return int(changed)

    @property
    def queue_size(self) -> int:
        """Vertices in the priority queue U."""
        return int(self._n)

    @property
    def cost(self) -> float:
        """Cost of the shortest path from the start, in metres (inf if unreachable)."""
        if self.start == self.goal:
            return INF if self.cells[self.goal] else 0.0
        return float(self.rhs[self._flat(self.start)]) * self.resolution

    def path(self) -> list[Cell] | None:
        """Greedy descent on c + g from the start to the goal, or None if unreachable."""
        cells = self.path_cells()
        return cell_list(cells) if len(cells) else None

    def path_cells(self) -> np.ndarray:
        """`path` as (n, 2) cells; none if unreachable."""
        if self.cost == INF:
            return np.empty((0, 2), dtype=np.int64)
        return kernels.dstar_path(self.cells, self.g, self._flat(self.start), self._flat(self.goal))


@register
class DStarLitePlanner(GridPlanner):
    name = "dstar-lite"
    description = "D* Lite (optimized) incremental replanning as moving footprints enter and leave cells"

    def reset(self, obs) -> None:
        super().reset(obs)
        self._dstar: DStarLite | None = None

    def search(self, grid: OccupancyGrid, start: Cell, goal: Cell) -> np.ndarray:
        if self._dstar is None or self._dstar.goal != goal:
            self._dstar = DStarLite(grid, start, goal)
        else:
            self._dstar.update(grid, start)
        return self._dstar.path_cells()

    def debug(self) -> dict:
        out = super().debug()
        if self._dstar is not None:
            out["queue"] = self._dstar.queue_size
        return out
