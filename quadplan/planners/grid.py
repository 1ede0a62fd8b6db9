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

The kernels
-----------
The arithmetic (marking, line of sight, nearest free cell, path checks and the three searches) is
written once, over numpy arrays, in quadplan/kernels/grid.py: compiled by numba, or interpreted under
the python backend, with the same results (tests/test_kernels_grid.py). Two shortcuts keep the
same results: on a tick that does not replan the path's cells are asked of the static layer and the
moving footprints directly (`path_blocked_among`) and the grid is built only to replan; the open
lists are an indexed binary heap on flat cell indices whose key for a vertex is the smallest it was
pushed with, which is where a lazy-deletion heap pops it.
"""

from __future__ import annotations

import math
from abc import abstractmethod

import numpy as np

from quadplan.kernels import grid as kernels
from quadplan.planners import packing
from quadplan.planners.base import SPEED, Observation, ObstacleState, Planner, PlannerStuck, Setpoint
from quadplan.planners.follower import PathFollower
from quadplan.planners.params import Param

Cell = tuple[int, int]

# The diagonal step: sqrt(2) rounded to 30 fractional bits (error 5e-10). With it every sum of move
# costs and octile distances (in cells) is a multiple of 2^-30 below 2^22, so floating-point sums are
# exact and path costs that are equal are bit-for-bit equal: D* Lite's queue order relies on such
# ties (its keys tie along every shortest path when the heuristic is exact).
SQRT2 = kernels.SQRT2
# (di, dj, cost in cells): 4 orthogonal moves first, then the 4 diagonals.
MOVES = tuple(zip(kernels.MDI.tolist(), kernels.MDJ.tolist(), kernels.COST.tolist(), strict=True))

DEFAULT_RESOLUTION = 0.1
DEFAULT_MARGIN = 0.15



def octile(a: Cell, b: Cell) -> float:
    """Octile distance in cells: the exact 8-connected cost between two cells on an empty grid."""
    return kernels.octile(a[0], a[1], b[0], b[1])


def euclid(a: Cell, b: Cell) -> float:
    """Straight-line distance in cells."""
    return kernels.euclid(a[0], a[1], b[0], b[1])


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

    # -- construction ------------------------------------------------------------------------------

    @classmethod
    def from_obstacles(cls, arena, obstacles, inflation: float, resolution: float = DEFAULT_RESOLUTION,
                       sweep_horizon: float = 0.0) -> OccupancyGrid:
        grid = cls(arena, resolution)
        grid.mark_all(footprints(obstacles, inflation, sweep_horizon))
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
        return new

    def _axes(self) -> tuple[np.ndarray, np.ndarray]:
        r = self.resolution
        return (np.arange(self.shape[0]) + 0.5) * r, (np.arange(self.shape[1]) + 0.5) * r

    def mark(self, obstacle: ObstacleState, inflation: float, sweep_horizon: float = 0.0) -> None:
        """Block every cell whose centre is closer than `inflation` to the obstacle's footprint, at its
        observed position and, with `sweep_horizon` > 0, at positions along its velocity up to then
        (np.linspace(0, sweep_horizon, n + 1)[1:], n the number of half cells swept)."""
        self.mark_all(np.array([footprint_args(obstacle, inflation, sweep_horizon)], dtype=float))

    def mark_all(self, rows: np.ndarray) -> None:
        """`mark` for footprint rows (`footprints`)."""
        kernels.mark(self.blocked, self.resolution, rows)

    # -- queries -----------------------------------------------------------------------------------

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
        return kernels.line_of_sight(self.blocked, a[0], a[1], b[0], b[1], check_start)

    def nearest_free(self, cell: Cell) -> Cell | None:
        """The free cell whose centre is nearest to `cell`'s (itself if free), None if all are blocked;
        among equals the first in row-major order."""
        if self.is_free(cell):
            return cell
        i, j = kernels.nearest_free(self.blocked, cell[0], cell[1])
        return None if i < 0 else (int(i), int(j))

    def path_cost(self, cells) -> float:
        """Length in metres of the polyline through the centres of `cells`."""
        pts = self.centres(cells)
        return float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0


def footprint_args(obstacle: ObstacleState, inflation: float, sweep_horizon: float) -> tuple:
    """An obstacle as the marking kernels take it: a row of `kernels.grid.FOOTPRINT` floats."""
    reach, (box, radius, hx, hy, c, s) = packing.footprint(obstacle)   # cos and sin by numpy, as geometry takes them
    (px, py), (vx, vy) = packing.floats(obstacle.position), packing.floats(obstacle.velocity)
    if box:
        return (1.0, px, py, vx, vy, sweep_horizon, 0.0, hx, hy, c, s, reach + inflation, inflation)
    return (0.0, px, py, vx, vy, sweep_horizon, radius, 0.0, 0.0, 1.0, 0.0, radius + inflation, inflation)


def footprints(obstacles, inflation: float, sweep_horizon: float) -> np.ndarray:
    """The obstacles' footprint rows, (n, FOOTPRINT); only the moving ones are swept."""
    flat = []     # one flat list of floats: the quickest for numpy to take (every tick)
    for o in obstacles:
        flat += footprint_args(o, inflation, sweep_horizon if o.moving else 0.0)
    return np.array(flat, dtype=float).reshape(-1, kernels.FOOTPRINT)


def moving_footprints(movers, inflation: float, sweep_horizon: float) -> np.ndarray:
    """`footprints` of moving obstacles (every one swept), from their state arrays (`packing.states`, which
    the simulation hands out uncopied) and rows whose other columns are kept per set of shapes (the
    movers of an episode keep theirs): a few array operations a tick instead of a row per mover."""
    if not movers:
        return _NO_FOOTPRINTS
    shapes = packing.shapes(movers)         # one array per set of shapes (cached: the same object)
    key = (id(shapes), inflation, sweep_horizon)
    kept = _MOVING_ROWS.get(key)
    if kept is None or kept[0] is not shapes:
        if len(_MOVING_ROWS) > 1024:
            _MOVING_ROWS.clear()
        kept = _MOVING_ROWS[key] = (shapes, footprints(movers, inflation, sweep_horizon))
    positions, velocities = packing.states(movers)
    rows = kept[1].copy()
    rows[:, kernels.PX:kernels.PY + 1] = positions
    rows[:, kernels.VX:kernels.VY + 1] = velocities
    return rows


_NO_FOOTPRINTS = np.zeros((0, kernels.FOOTPRINT))
_MOVING_ROWS: dict[tuple, tuple] = {}       # (id of the shapes array, inflation, horizon) -> (it, its rows)


def world_path(grid: OccupancyGrid, start_xy, cells, goal_xy) -> np.ndarray:
    """The path the follower flies: from the robot through the cell centres to the goal, (N, 2)."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    out = np.empty((len(cells) + 2, 2))
    kernels.world_path(cells, grid.resolution, float(start_xy[0]), float(start_xy[1]), float(goal_xy[0]),
                       float(goal_xy[1]), out)
    return out


class GridPlanner(Planner):
    """Replanning shell: occupancy grid each tick, a search at the replan rate, the shared follower.

    Subclasses implement `search(grid, start, goal) -> cells from start to goal, or None`."""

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
        self._cells: np.ndarray | None = None    # the current path's cells, (n, 2)
        self._last_replan = -math.inf
        self._no_path_since: float | None = None
        self._replanned = False
        self._replans = 0
        self.follower.set_path(None)

    @abstractmethod
    def search(self, grid: OccupancyGrid, start: Cell, goal: Cell) -> np.ndarray | list[Cell] | None:
        """Cells from start to goal (both included) joined by line of sight, (n, 2) or a list of (i, j);
        None or none at all if unreachable."""

    def movers(self, obs: Observation) -> np.ndarray:
        """The moving obstacles' footprint rows, inflated and swept as this planner marks them."""
        return moving_footprints(obs.moving_obstacles, obs.quad_radius + self.margin, self.sweep_horizon)

    def current_grid(self, obs: Observation, movers: np.ndarray | None = None) -> OccupancyGrid:
        """The static layer (built once per episode) with the moving footprints (`movers(obs)`)
        marked on a copy."""
        inflation = obs.quad_radius + self.margin
        if self._static is None:
            self._static = OccupancyGrid.from_obstacles(obs.arena, obs.static_obstacles, inflation,
                                                        self.resolution)
            self._static_seen = {o.name for o in obs.static_obstacles}
            # The goal never moves: pick its search cell on the static map (again only if the map grows).
            self._goal_cell = self._static.nearest_free(self._static.cell_of(obs.goal))
        grid = self._static.copy()
        grid.mark_all(self.movers(obs) if movers is None else movers)
        return grid

    def _path_blocked_now(self, movers: np.ndarray) -> bool:
        """Whether the part of the current path ahead of the robot lost line of sight on this tick's
        grid, asked of the static layer and the moving footprints without building the grid."""
        # World path = [robot, c0, ..., cn, goal]: follower segment k runs from cell k-1 to cell k.
        first = max(self.follower.segment - 1, 0)
        return kernels.path_blocked_among(self._static.blocked, self.resolution, self._cells, first, movers)

    def _remember_static(self, obs: Observation) -> None:
        """Static obstacles seen for the first time join the static layer where they were first seen,
        and stay (under limited sensing cells never seen are free, as D* Lite expects). With every
        obstacle in view from the first tick (the oracle) the layer never changes after it is built."""
        seen = self._static_seen
        new = [o for o in obs.obstacles if not o.moving and o.name not in seen]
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
        movers = self.movers(obs)
        if self._cells is None or due or self._path_blocked_now(movers):
            grid = self.current_grid(obs, movers)
            self._replanned = True
            self._replans += 1
            self._last_replan = obs.time
            start = grid.nearest_free(grid.cell_of(obs.xy))
            cells = None
            if start is not None and self._goal_cell is not None:
                cells = self.search(grid, start, self._goal_cell)
            self._cells = None if cells is None or len(cells) == 0 else np.asarray(cells, dtype=np.int64).reshape(-1, 2)
            self.follower.set_path(None if self._cells is None else world_path(grid, obs.xy, self._cells, obs.goal))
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
