"""Occupancy grid and the replanning shell shared by the grid planners (astar, thetastar, dstar-lite).

The grid
--------
The arena [0, size_x] x [0, size_y] is rasterised into square cells of `resolution` metres (default
0.1 m, the paper's K = 1 grid); cell (i, j) has its centre at ((i + 0.5) r, (j + 0.5) r). A cell is
*blocked* iff the signed footprint distance from its centre to some obstacle is below the inflation
radius `quad_radius + margin` (default margin 0.15 m), so a path through free cell centres keeps the
quad's collision cylinder clear of every obstacle by at least the margin minus half a cell diagonal.
Cells whose centre lies outside the arena (only when the arena is not a multiple of the resolution)
are blocked too.

Moving obstacles are marked with their footprint at the observed position, and optionally swept along
their observed velocity over `sweep_horizon` seconds (sampled every half cell), so a planner does not
route a path straight across the front of an oncoming obstacle.

Moves are 8-connected with octile costs (1 and sqrt(2) cells inside the searches, which report
metres); a diagonal move needs both orthogonal neighbours free, so no path ever squeezes between two
blocked cells touching at a corner. The line of
sight test walks every cell the segment between two cell centres touches (a supercover walk); where
the segment passes exactly through a cell corner both cells beside it must be free, the same rule as
for diagonal moves, so every legal 8-connected move has line of sight.

Start and goal: when the robot's cell (a moving obstacle came close, or the quad drifted into the
margin) or the goal's cell is blocked, the search uses the nearest free cell centre instead; the path
handed to the follower still begins at the robot and ends at the goal itself.

The shell
---------
`GridPlanner` rebuilds the grid at every tick (static layer cached, moving footprints re-marked and
swept over `sweep_horizon` = 1.0 s by default), replans every `replan_period` seconds of sim time
(default 0.5 s) or at once when the remaining path lost line of sight on the new grid, and turns the
path into heading setpoints with the shared `PathFollower` (look-ahead 0.6 m).
With no path to the goal it brakes (zero velocity) and keeps trying at every tick; after
`stuck_timeout` seconds (default 10 s) without a path it raises `PlannerStuck`.

The compiled fast path
----------------------
The Python code here and in astar.py, thetastar.py and dstar_lite.py is the reference and the
documentation. quadplan/_fastgrid.c, when it was built, repeats the footprint marking, the line of
sight walk, the three searches and the path check operation for operation, with the same tie-breaking,
so that occupancy, paths and costs are identical (tests/test_fastgrid.py); `compiled_grid()` picks it
unless the environment variable QUADPLAN_PURE_PYTHON=1 forbids it. Two shortcuts keep the same
results: on a tick that does not replan the path's cells are asked of the static layer and the moving
footprints directly (`path_blocked_among`) and the grid is built only to replan; the open lists are an
indexed binary heap on flat cell indices whose key for a vertex is the smallest it was pushed with,
which is where Python's lazy-deletion heap pops it.
"""

from __future__ import annotations

import math
import os
from abc import abstractmethod

import numpy as np

from quadplan.planners.base import SPEED, Observation, ObstacleState, Planner, PlannerStuck, Setpoint
from quadplan.planners.follower import PathFollower
from quadplan.planners.params import Param

try:  # the compiled fast path, built from quadplan/_fastgrid.c when a C compiler was at hand
    from quadplan import _fastgrid
except ImportError:  # pragma: no cover - depends on the installation
    _fastgrid = None

Cell = tuple[int, int]

# The diagonal step: sqrt(2) rounded to 30 fractional bits (error 5e-10). With it every sum of move
# costs and octile distances (in cells) is a multiple of 2^-30 below 2^22, so floating-point sums are
# exact and path costs that are equal are bit-for-bit equal: D* Lite's queue order relies on such
# ties (its keys tie along every shortest path when the heuristic is exact).
SQRT2 = round(math.sqrt(2.0) * 2**30) / 2**30
# (di, dj, cost in cells): 4 orthogonal moves first, then the 4 diagonals.
MOVES = ((1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
         (1, 1, SQRT2), (1, -1, SQRT2), (-1, 1, SQRT2), (-1, -1, SQRT2))

DEFAULT_RESOLUTION = 0.1
DEFAULT_MARGIN = 0.15


# The compiled euclid (sqrt of an exact integer) equals math.hypot on integer differences up to here
# (checked exhaustively by tests/test_fastgrid.py); larger grids use the Python searches.
COMPILED_MAX_CELLS = 1200


def compiled_grid(compiled: bool | None = None, shape: tuple[int, int] | None = None):
    """The compiled module `quadplan._fastgrid`, or None for the pure-Python reference.

    compiled=None takes it when it was built (and `shape` is within COMPILED_MAX_CELLS) unless the
    environment variable QUADPLAN_PURE_PYTHON is set; True requires it, False refuses it."""
    if compiled is None:
        return None if (_fastgrid is None or os.environ.get("QUADPLAN_PURE_PYTHON")
                        or (shape is not None and max(shape) > COMPILED_MAX_CELLS)) else _fastgrid
    if not compiled:
        return None
    if _fastgrid is None:
        raise RuntimeError("quadplan._fastgrid was not built (no C compiler at install time?)")
    return _fastgrid


def octile(a: Cell, b: Cell) -> float:
    """Octile distance in cells: the exact 8-connected cost between two cells on an empty grid."""
    dx, dy = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dx, dy) + (SQRT2 - 1.0) * min(dx, dy)


def euclid(a: Cell, b: Cell) -> float:
    """Straight-line distance in cells."""
    return math.hypot(a[0] - b[0], a[1] - b[1])


class OccupancyGrid:
    """A boolean occupancy grid over the arena, indexed blocked[i, j] with i along x, j along y."""

    def __init__(self, arena: tuple[float, float], resolution: float = DEFAULT_RESOLUTION,
                 blocked: np.ndarray | None = None):
        if not resolution > 0:
            raise ValueError("resolution must be > 0")
        self.arena = (float(arena[0]), float(arena[1]))
        self.resolution = float(resolution)
        # A tolerance so that 10 m / 0.1 m gives 100 cells, not 101.
        self.shape = (max(1, math.ceil(self.arena[0] / resolution - 1e-9)),
                      max(1, math.ceil(self.arena[1] / resolution - 1e-9)))
        if blocked is None:
            cx, cy = self._axes()
            blocked = (cx[:, None] > self.arena[0]) | (cy[None, :] > self.arena[1])
        elif blocked.shape != self.shape:
            raise ValueError(f"blocked has shape {blocked.shape}, the grid is {self.shape}")
        self.blocked = np.array(blocked, dtype=bool)
        self._free_rows: list[list[bool]] | None = None

    # -- construction ------------------------------------------------------------------------------

    @classmethod
    def from_obstacles(cls, arena, obstacles, inflation: float, resolution: float = DEFAULT_RESOLUTION,
                       sweep_horizon: float = 0.0) -> OccupancyGrid:
        grid = cls(arena, resolution)
        for obstacle in obstacles:
            grid.mark(obstacle, inflation, sweep_horizon if obstacle.moving else 0.0)
        return grid

    @classmethod
    def from_observation(cls, obs: Observation, resolution: float = DEFAULT_RESOLUTION,
                         margin: float = DEFAULT_MARGIN, sweep_horizon: float = 0.0,
                         include_moving: bool = True) -> OccupancyGrid:
        obstacles = obs.obstacles if include_moving else obs.static_obstacles
        return cls.from_obstacles(obs.arena, obstacles, obs.quad_radius + margin, resolution, sweep_horizon)

    def copy(self) -> OccupancyGrid:
        new = OccupancyGrid.__new__(OccupancyGrid)   # every tick: skip the checks of __init__
        new.arena, new.resolution, new.shape = self.arena, self.resolution, self.shape
        new.blocked = self.blocked.copy()
        new._free_rows = None
        return new

    def _axes(self) -> tuple[np.ndarray, np.ndarray]:
        r = self.resolution
        return (np.arange(self.shape[0]) + 0.5) * r, (np.arange(self.shape[1]) + 0.5) * r

    def mark(self, obstacle: ObstacleState, inflation: float, sweep_horizon: float = 0.0,
             compiled: bool | None = None) -> None:
        """Block every cell whose centre is closer than `inflation` to the obstacle's footprint, at its
        observed position and, with `sweep_horizon` > 0, at positions along its velocity up to then."""
        self._free_rows = None
        fast = _fastgrid if (compiled and _fastgrid is not None) else compiled_grid(compiled)
        if fast is not None:
            fast.mark(self.blocked, self.resolution, *footprint_args(obstacle, inflation, sweep_horizon))
            return
        centres = [np.asarray(obstacle.position, dtype=float)]
        speed = float(np.hypot(*obstacle.velocity))
        if sweep_horizon > 0 and speed > 0:
            n = math.ceil(speed * sweep_horizon / (0.5 * self.resolution))
            for t in np.linspace(0.0, sweep_horizon, n + 1)[1:]:
                centres.append(centres[0] + t * np.asarray(obstacle.velocity, dtype=float))
        # Only cells within the bounding disc plus inflation can be blocked: look at that window only.
        reach = obstacle.bounding_radius + inflation
        cx, cy = self._axes()
        for c in centres:
            i0, i1 = np.searchsorted(cx, c[0] - reach), np.searchsorted(cx, c[0] + reach, side="right")
            j0, j1 = np.searchsorted(cy, c[1] - reach), np.searchsorted(cy, c[1] + reach, side="right")
            if i0 >= i1 or j0 >= j1:
                continue
            points = np.stack(np.meshgrid(cx[i0:i1], cy[j0:j1], indexing="ij"), axis=-1)
            self.blocked[i0:i1, j0:j1] |= obstacle.distance(points, position=c) < inflation

    # -- queries -----------------------------------------------------------------------------------

    @property
    def free_rows(self) -> list[list[bool]]:
        """free_rows[i][j]: the grid as nested lists (much faster than numpy for scalar look-ups)."""
        if self._free_rows is None:
            self._free_rows = (~self.blocked).tolist()
        return self._free_rows

    def in_bounds(self, cell: Cell) -> bool:
        return 0 <= cell[0] < self.shape[0] and 0 <= cell[1] < self.shape[1]

    def is_free(self, cell: Cell) -> bool:
        return self.in_bounds(cell) and not self.blocked[cell[0], cell[1]]

    def cell_of(self, xy) -> Cell:
        """The cell holding a point; points on or beyond the arena edge map to the nearest edge cell."""
        i = min(max(int(math.floor(xy[0] / self.resolution)), 0), self.shape[0] - 1)
        j = min(max(int(math.floor(xy[1] / self.resolution)), 0), self.shape[1] - 1)
        return i, j

    def centre(self, cell: Cell) -> np.ndarray:
        return (np.asarray(cell, dtype=float) + 0.5) * self.resolution

    def centres(self, cells) -> np.ndarray:
        """Centres of a sequence of cells, (N, 2)."""
        return (np.asarray(cells, dtype=float).reshape(-1, 2) + 0.5) * self.resolution

    def neighbours(self, cell: Cell) -> list[tuple[Cell, float]]:
        """Legal 8-connected moves out of `cell` with their costs in cells (no corner cutting);
        none out of a blocked cell. Moves are symmetric, so these are also the predecessors."""
        i, j = cell
        nx, ny = self.shape
        free = self.free_rows
        out = []
        if not free[i][j]:
            return out
        for di, dj, cost in MOVES:
            a, b = i + di, j + dj
            if 0 <= a < nx and 0 <= b < ny and free[a][b] and (
                    di == 0 or dj == 0 or (free[a][j] and free[i][b])):
                out.append(((a, b), cost))
        return out

    def move_cost(self, u: Cell, v: Cell) -> float:
        """Cost of the move u -> v between adjacent cells (inf if illegal), in cells."""
        di, dj = v[0] - u[0], v[1] - u[1]
        if max(abs(di), abs(dj)) != 1 or not (self.is_free(u) and self.is_free(v)):
            return math.inf
        if di and dj:
            if not (self.is_free((u[0] + di, u[1])) and self.is_free((u[0], u[1] + dj))):
                return math.inf
            return SQRT2
        return 1.0

    def line_of_sight(self, a: Cell, b: Cell, check_start: bool = True) -> bool:
        """True iff every cell the segment between the centres of a and b touches is free.

        Integer supercover walk: the segment crosses the next vertical cell boundary after
        (2k + 1) / (2 dx) of its length and the next horizontal one after (2m + 1) / (2 dy); `err`
        compares the two. On a tie the segment passes through a corner: both cells beside the corner
        must be free before stepping diagonally."""
        free = self.free_rows
        x, y = a
        x1, y1 = b
        if not (self.in_bounds(a) and self.in_bounds(b)):
            return False
        if check_start and not free[x][y]:
            return False
        dx, dy = abs(x1 - x), abs(y1 - y)
        sx, sy = (1 if x1 > x else -1), (1 if y1 > y else -1)
        err = dx - dy
        while (x, y) != (x1, y1):
            if err > 0:
                x += sx
                err -= 2 * dy
            elif err < 0:
                y += sy
                err += 2 * dx
            else:
                if not (free[x + sx][y] and free[x][y + sy]):
                    return False
                x += sx
                y += sy
                err += 2 * dx - 2 * dy
            if not free[x][y]:
                return False
        return True

    def nearest_free(self, cell: Cell) -> Cell | None:
        """The free cell whose centre is nearest to `cell`'s (itself if free), None if all are blocked."""
        if self.is_free(cell):
            return cell
        fast = compiled_grid()
        if fast is not None:
            return fast.nearest_free(self.blocked, cell)
        free = np.argwhere(~self.blocked)
        if len(free) == 0:
            return None
        k = int(np.argmin(((free - np.asarray(cell)) ** 2).sum(axis=1)))
        return int(free[k, 0]), int(free[k, 1])

    def path_cost(self, cells) -> float:
        """Length in metres of the polyline through the centres of `cells`."""
        pts = self.centres(cells)
        return float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0


def footprint_args(obstacle: ObstacleState, inflation: float, sweep_horizon: float) -> tuple:
    """An obstacle as the compiled marking takes it (`_fastgrid.mark` after the grid and resolution)."""
    if obstacle.shape == "cylinder":
        return (False, obstacle.position, obstacle.velocity, sweep_horizon, obstacle.radius, 0.0, 0.0, 1.0, 0.0,
                obstacle.radius + inflation, inflation)
    if obstacle.shape == "box":
        # cos and sin by numpy, as geometry.rect_distance takes them
        return (True, obstacle.position, obstacle.velocity, sweep_horizon, 0.0, obstacle.half_size[0],
                obstacle.half_size[1], np.cos(obstacle.yaw), np.sin(obstacle.yaw), obstacle.bounding_radius + inflation,
                inflation)
    raise ValueError(f"unknown shape {obstacle.shape!r}")


def world_path(grid: OccupancyGrid, start_xy, cells, goal_xy) -> np.ndarray:
    """The path the follower flies: from the robot through the cell centres to the goal, (N, 2)."""
    return np.vstack([np.asarray(start_xy, dtype=float)[:2], grid.centres(cells),
                      np.asarray(goal_xy, dtype=float)[:2]])


class GridPlanner(Planner):
    """Replanning shell: occupancy grid each tick, a search at the replan rate, the shared follower.

    Subclasses implement `search(grid, start, goal) -> list of cells from start to goal, or None`."""

    params = (
        SPEED,
        Param("resolution", float, DEFAULT_RESOLUTION, "cell size, m", 0.01, 1.0),
        Param("margin", float, DEFAULT_MARGIN, "inflation beyond the quad's radius, m", 0.0, 5.0),
        Param("replan_period", float, 0.5, "s of sim time between replans", 0.0, 60.0, exclusive_minimum=True),
        Param("sweep_horizon", float, 1.0, "s a mover's footprint is swept along its velocity", 0.0, 10.0),
        Param("lookahead", float, 0.6, "path follower look-ahead, m", 0.0, 10.0, exclusive_minimum=True),
        Param("stuck_timeout", float, 10.0, "s without a path before stuck", 0.0, 600.0, exclusive_minimum=True),
    )

    def __init__(self, speed: float = 1.0, resolution: float = DEFAULT_RESOLUTION,
                 margin: float = DEFAULT_MARGIN, replan_period: float = 0.5, sweep_horizon: float = 1.0,
                 lookahead: float = 0.6, stuck_timeout: float = 10.0):
        super().__init__(speed)
        if not resolution > 0 or margin < 0 or not replan_period > 0 or sweep_horizon < 0:
            raise ValueError("need resolution > 0, margin >= 0, replan_period > 0, sweep_horizon >= 0")
        self.resolution = float(resolution)
        self.margin = float(margin)
        self.replan_period = float(replan_period)
        self.sweep_horizon = float(sweep_horizon)
        self.stuck_timeout = float(stuck_timeout)
        self.follower = PathFollower(lookahead=lookahead)
        self.reset(None)

    def reset(self, obs: Observation | None) -> None:
        self._static: OccupancyGrid | None = None
        self._static_seen: set[str] = set()    # names of the static obstacles marked on the static layer
        self._goal_cell: Cell | None = None
        self._cells: list[Cell] | None = None
        self._last_replan = -math.inf
        self._no_path_since: float | None = None
        self._replanned = False
        self._replans = 0
        self.follower.set_path(None)

    @abstractmethod
    def search(self, grid: OccupancyGrid, start: Cell, goal: Cell) -> list[Cell] | None:
        """Cells from start to goal (both included) joined by line of sight, or None if unreachable."""

    def current_grid(self, obs: Observation) -> OccupancyGrid:
        """The static layer (built once per episode) with the moving footprints marked on a copy."""
        inflation = obs.quad_radius + self.margin
        if self._static is None:
            self._static = OccupancyGrid.from_obstacles(obs.arena, obs.static_obstacles, inflation,
                                                        self.resolution)
            self._static_seen = {o.name for o in obs.static_obstacles}
            # The goal never moves: pick its search cell on the static map (again only if the map grows).
            self._goal_cell = self._static.nearest_free(self._static.cell_of(obs.goal))
        grid = self._static.copy()
        compiled = compiled_grid() is not None   # looked up once per tick, not per obstacle
        for obstacle in obs.moving_obstacles:
            grid.mark(obstacle, inflation, self.sweep_horizon, compiled=compiled)
        return grid

    def _path_blocked(self, grid: OccupancyGrid) -> bool:
        """Whether the part of the current path ahead of the robot lost line of sight."""
        cells = self._cells
        # World path = [robot, c0, ..., cn, goal]: follower segment k runs from cell k-1 to cell k.
        first = max(self.follower.segment - 1, 0)
        fast = compiled_grid(shape=grid.shape)
        if fast is not None:
            return fast.path_blocked(grid.blocked, cells, first)
        for k in range(first, len(cells) - 1):
            # The robot may sit in a blocked cell (the margin): judge only what lies ahead of it.
            if not grid.line_of_sight(cells[k], cells[k + 1], check_start=(k > first)):
                return True
        return False

    def _path_blocked_now(self, obs: Observation) -> tuple[bool, OccupancyGrid | None]:
        """`_path_blocked` on this tick's grid, and the grid if it was built. Compiled, the path's cells
        are asked of the static layer and the footprints directly, without building the grid."""
        fast = compiled_grid(shape=self._static.shape)
        if fast is None:
            grid = self.current_grid(obs)
            return self._path_blocked(grid), grid
        inflation = obs.quad_radius + self.margin
        footprints = [footprint_args(o, inflation, self.sweep_horizon) for o in obs.moving_obstacles]
        first = max(self.follower.segment - 1, 0)
        return fast.path_blocked_among(self._static.blocked, self.resolution, self._cells, first, footprints), None

    def _remember_static(self, obs: Observation) -> None:
        """Static obstacles seen for the first time join the static layer where they were first seen,
        and stay (under limited sensing cells never seen are free, as D* Lite expects). With every
        obstacle in view from the first tick (the oracle) the layer never changes after it is built."""
        new = [o for o in obs.static_obstacles if o.name not in self._static_seen]
        if not new:
            return
        inflation = obs.quad_radius + self.margin
        for o in new:
            self._static.mark(o, inflation, 0.0)
            self._static_seen.add(o.name)
        self._goal_cell = self._static.nearest_free(self._static.cell_of(obs.goal))

    def plan(self, obs: Observation) -> Setpoint:
        self._replanned = False
        if self._static is not None:
            self._remember_static(obs)
        due = obs.time - self._last_replan >= self.replan_period
        grid, blocked = None, False
        if self._cells is not None and not due:
            blocked, grid = self._path_blocked_now(obs)
        if self._cells is None or due or blocked:
            if grid is None:
                grid = self.current_grid(obs)
            self._replanned = True
            self._replans += 1
            self._last_replan = obs.time
            start = grid.nearest_free(grid.cell_of(obs.xy))
            cells = None
            if start is not None and self._goal_cell is not None:
                cells = self.search(grid, start, self._goal_cell)
            self._cells = cells
            self.follower.set_path(None if cells is None else world_path(grid, obs.xy, cells, obs.goal))
        if self._cells is None:
            if self._no_path_since is None:
                self._no_path_since = obs.time
            if obs.time - self._no_path_since >= self.stuck_timeout:
                raise PlannerStuck(f"{self.name}: no path to the goal for {self.stuck_timeout:g} s")
            return Setpoint(velocity=(0.0, 0.0))
        self._no_path_since = None
        return self.follower.setpoint(obs.xy, self.speed)

    def debug(self) -> dict:
        path = self.follower.path
        return {"path": np.empty((0, 2)) if path is None else path.copy(),
                "replanned": self._replanned, "replans": self._replans}
