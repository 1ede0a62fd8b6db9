"""The replanning shell of the 3-D grid planners (astar3d, thetastar3d): the voxel grid of the world,
a search at the replan rate, the 3-D path follower.

The grid (quadplan.planners.voxels.VoxelGrid, 0.1 m voxels by default) covers the arena's volume: up to
its height, or in an open world without one up to 1 m above the highest of the obstacles, the start and
the goal. A voxel is blocked when the quad centred there would come within the margin of a solid:
solids are inflated anisotropically (the quad is flat), horizontally by the quad's radius + `margin`,
vertically by its half-height + `margin`; the floor and a solid ceiling block the voxels within the
vertical inflation of them. In a 2-D world the grid is one layer at the flight altitude (the planner
then flies in the plane, as the 2-D ones do).

Static obstacles make a layer built once per episode (and grown when one is first seen), with the
static cost-to-go to the goal, the exact heuristic of A* there and an admissible one whatever movers add,
computed on demand (a reverse A* from the goal, resumed when a search needs a voxel it has not closed:
`voxel_search.cost_to_go`), so an episode pays for the voxels its searches touch, not for the volume.
Moving obstacles are marked at every replan at their observed position and along their velocity over
`sweep_horizon` s (at most every half voxel of their travel).
The planner replans every `replan_period` s of sim time or at once when the path ahead lost its line of
sight on the current grid, and flies the path (robot, voxel centres, goal) with `PathFollower3D`.
Without a path it brakes; after `stuck_timeout` s without one it is stuck.

Memory: the forward and reverse searches' arrays take about 100 bytes a voxel; a world whose grid
would exceed MAX_VOXELS (4 million: 400 MB at that rate, e.g. 40 x 20 x 5 m at 0.1 m) is refused with
one line at reset (use a coarser `resolution`). A process keeps one free reverse search's arrays (49 bytes a
voxel) for each of the last ReverseSpaces.KEEP grid sizes, so that the next episode's map reuses them.
"""

from __future__ import annotations

import math
import threading
import weakref
from abc import abstractmethod

import numpy as np

from quadplan.kernels import voxel_search as vs
from quadplan.kernels.voxel import unmark
from quadplan.planners.base import SPEED, Observation, Planner, PlannerStuck, Setpoint
from quadplan.planners.follower import PathFollower3D
from quadplan.planners.grid import DEFAULT_MARGIN
from quadplan.planners.params import Param
from quadplan.planners.voxels import VoxelGrid, swept_rows

MAX_VOXELS = 4_000_000
OPEN_TOP = 1.0          # m above the highest thing in an open world without a height


class SearchSpace(threading.local):
    """The work arrays of `voxel_search` for the last grid size, kept between searches, one per thread."""

    size = -1

    def arrays(self, size: int):
        if size != self.size:
            self.size, self.work, self.searches = size, vs.search_space(size), 0
        self.searches += 1
        return self.work, self.searches


SPACE = SearchSpace()


class ReverseSpaces:
    """Reverse searches' work arrays (`voxel_search.reverse_space`), handed back by a StaticMap when it restarts
    its search or is collected, and handed out again: fresh arrays of 400,000 voxels cost 10-20 ms of page
    faults (each episode's first search, and a perceived map's restart every RESTART_PERIOD), reused ones a
    reset. One free set is kept per grid size, for the KEEP sizes handed back last (49 bytes a voxel: 20 MB
    for forest's 400,000)."""

    KEEP = 3

    def __init__(self):
        self._free: dict[int, tuple] = {}      # size -> a free set, the last handed back last
        self._lock = threading.Lock()          # a map may be collected in another thread

    def take(self, size: int) -> tuple | None:
        with self._lock:
            return self._free.pop(size, None)

    def give(self, held: list) -> None:
        """Take back the sets in `held` (a StaticMap's), emptying it."""
        with self._lock:
            while held:
                space = held.pop()
                self._free.pop(space[0].shape[0], None)
                self._free[space[0].shape[0]] = space
                while len(self._free) > self.KEEP:
                    del self._free[next(iter(self._free))]


REVERSE_SPACES = ReverseSpaces()


class AnyAngleSearch:
    """Lazy Theta* on a voxel grid for one episode (thetastar3d, vo3d's global path): guided by the straight
    line while a search stays within BUDGET expansions per voxel of the distance between its ends (at least
    1,000), and after the first that does not by the static cost-to-go (`voxel_search.any_angle_h`), whose
    reverse search is then paid for once. Open worlds expand a few hundred voxels a search (forest, canopy,
    urban, dodge: at most 85 per voxel of distance); behind a wall the straight line's search fans out
    (windows: up to 565, 250 ms a search)."""

    BUDGET = 100

    def __init__(self):
        self.guided = False

    def __call__(self, blocked: np.ndarray, start, goal, reverse) -> tuple[np.ndarray, float]:
        """(voxels (n, 3), cost) from voxel `start` to `goal`; `reverse()`: the static cost-to-go's reverse
        search."""
        if not self.guided:
            work, search = SPACE.arrays(blocked.size)
            distance = float(np.linalg.norm(np.asarray(start, dtype=float) - np.asarray(goal, dtype=float)))
            voxels, cost = vs.voxel_search(blocked, start, goal, True, *vs.no_reverse(), *work, search,
                                           max(int(self.BUDGET * distance), 1000))
            if cost >= 0.0:
                return voxels, cost
            self.guided = True
        work, search = SPACE.arrays(blocked.size)
        return vs.voxel_search(blocked, start, goal, True, *reverse(), *work, search)


def world_volume(obs: Observation, resolution: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(size, origin) of the grid over the world's volume (module docstring)."""
    if obs.dims == 2:                   # one layer, centred on the flight altitude
        return (obs.arena[0], obs.arena[1], resolution), (0.0, 0.0, obs.altitude - resolution / 2.0)
    top = obs.arena_height
    if top is None:
        top = max([o.top for o in obs.obstacles] + [float(obs.position[2]), float(obs.goal3[2])]) + OPEN_TOP
    return (obs.arena[0], obs.arena[1], top), (0.0, 0.0, 0.0)


def goal_point(obs: Observation) -> np.ndarray:
    """Where a 3-D planner heads: the goal in space (at the flight altitude when reached horizontally)."""
    if obs.dims == 3 and obs.goal_z is not None:
        return obs.goal3
    return np.array([obs.goal[0], obs.goal[1], obs.altitude])


def position_of(obs: Observation) -> np.ndarray:
    """The quad's position as a 3-D planner takes it (in a 2-D world, at the flight altitude)."""
    return np.array(obs.position, dtype=float) if obs.dims == 3 else np.array([*obs.xy, obs.altitude])


class StaticMap:
    """A world's static voxel layer (built at the first observation, grown when a static obstacle is
    first seen), the goal's voxel on it and, with `reverse`, the reverse search of its exact cost-to-go
    (restarted when the layer grows, at most once per RESTART_PERIOD s of sim time: a perceived world's
    map grows at nearly every scan, and in between the old search's values stay lower bounds of the
    costs on the grown layer, whose blocked voxels every lookup sees at once); with `complete`, that
    search is run to its end at once, for a planner that looks up voxels all over the map."""

    RESTART_PERIOD = 1.0    # s

    def __init__(self, obs: Observation, resolution: float, margin: float, reverse: bool, who: str,
                 complete: bool = False):
        size, origin = world_volume(obs, resolution)
        n = math.prod(max(int(math.ceil(s / resolution - 1e-9)), 1) for s in size)
        if n > MAX_VOXELS:
            raise ValueError(f"{who}: the world's grid would hold {n:,} voxels at {resolution:g} m "
                             f"(at most {MAX_VOXELS:,}): use a coarser resolution")
        self.inflation = (obs.quad_radius + margin, obs.quad_half_height + margin)
        self.use_reverse, self.complete = reverse, complete
        if obs.dims == 2:          # one layer: no floor or ceiling to block
            self.grid = VoxelGrid(size, resolution, origin)
            self.grid.mark(obs.static_obstacles, *self.inflation)
        else:
            self.grid = VoxelGrid.from_obstacles(size, obs.static_obstacles, *self.inflation, resolution,
                                                 ceiling=obs.ceiling, origin=origin)
        self.seen = {o.name for o in obs.static_obstacles}
        self._held: list[tuple] = []     # the reverse search's arrays, handed back when done with (REVERSE_SPACES)
        weakref.finalize(self, REVERSE_SPACES.give, self._held)
        self._restart(obs)

    def _restart(self, obs: Observation) -> None:
        grid = self.grid
        self._restarted, self._grown = float(obs.time), False
        self.goal_voxel = nearest_free(grid.blocked, grid.index_of(goal_point(obs)))
        REVERSE_SPACES.give(self._held)
        self.reverse = vs.no_reverse()
        # The reverse search heads for where the next search starts: begun by `reverse_from` at that search
        # (at take-off the quad still rests on the floor, and a search aimed there spreads through every
        # layer up to the cruise altitude: 178,000 voxels closed against 9,000 on forest:0). Run to its end
        # it needs no aim.
        self._begun = not (self.use_reverse and self.goal_voxel is not None)
        if not self._begun and self.complete:
            self._begun = True
            self.reverse = vs.completed_reverse(grid.blocked, self.goal_voxel)

    def reverse_from(self, start) -> tuple:
        """The reverse search (`voxel_search.reverse_search`), begun towards voxel `start` if not yet begun."""
        if not self._begun:
            self._begun = True
            space = REVERSE_SPACES.take(self.grid.blocked.size)
            self.reverse = vs.reverse_search(self.grid.blocked, self.goal_voxel, start, space)
            self._held.append(self.reverse[3:])   # rg, rclosed, rkeys, rverts, rpos, rn
        return self.reverse

    def update(self, obs: Observation) -> bool:
        """Mark the static obstacles seen for the first time; whether there were any."""
        new = [o for o in obs.static_obstacles if o.name not in self.seen]
        if new:
            self.grid.mark(new, *self.inflation)
            self.seen |= {o.name for o in new}
            self._grown = True
        if self._grown and obs.time - self._restarted >= self.RESTART_PERIOD:
            self._restart(obs)
        return bool(new)


RESOLUTION = Param("resolution", float, 0.1, "voxel size, m", 0.02, 1.0)
MARGIN = Param("margin", float, DEFAULT_MARGIN, "inflation beyond the quad's radius and half-height, m", 0.0, 5.0)
SWEEP = Param("sweep_horizon", float, 1.0, "s a mover is swept along its velocity", 0.0, 10.0)
STUCK = Param("stuck_timeout", float, 10.0, "s without a path before stuck", 0.0, 600.0, exclusive_minimum=True)


class VoxelBase(Planner):
    """What every voxel planner has: the static map, movers marked each tick, the search. Subclasses
    implement `search(blocked, start, goal, reverse) -> (voxels (n, 3), cost)` (`reverse()` the static
    cost-to-go's reverse search, `voxel_search.reverse_search`, when `uses_reverse`) and `plan`."""

    dims = 3
    uses_reverse = False
    params = (
        SPEED, RESOLUTION, MARGIN,
        Param("replan_period", float, 0.5, "s of sim time between replans", 0.0, 60.0, exclusive_minimum=True),
        SWEEP, STUCK,
    )

    def __init__(self, speed: float = 1.0, resolution: float = 0.1, margin: float = DEFAULT_MARGIN,
                 replan_period: float = 0.5, sweep_horizon: float = 1.0, stuck_timeout: float = 10.0):
        super().__init__(speed)
        self.resolution, self.margin = float(resolution), float(margin)
        self.replan_period, self.sweep_horizon = float(replan_period), float(sweep_horizon)
        self.stuck_timeout = float(stuck_timeout)
        self.reset(None)

    def reset(self, obs: Observation | None) -> None:
        self._map: StaticMap | None = None
        self._work: np.ndarray | None = None
        self._work_of: tuple = (None, -1)           # the static layer and its version the buffer copies
        self._changed = np.empty(4096, dtype=np.int64)     # the voxels the movers' marks of the last tick set
        self._marked = 0                                   # how many
        self._last_replan = -math.inf
        self._no_path_since: float | None = None
        self._replanned, self._replans = False, 0
        if obs is not None:      # the grid's size is checked (and refused in one line) before take-off
            self._map = StaticMap(obs, self.resolution, self.margin, self.uses_reverse, self.name)

    @property
    def _static(self) -> VoxelGrid:
        return self._map.grid

    @property
    def _goal_voxel(self):
        return self._map.goal_voxel

    def _update_map(self, obs: Observation) -> bool:
        """The static map, built at the first plan (or reset) and grown as obstacles are first seen."""
        if self._map is None:
            self._map = StaticMap(obs, self.resolution, self.margin, self.uses_reverse, self.name)
            return True
        return self._map.update(obs)

    @abstractmethod
    def search(self, blocked: np.ndarray, start, goal, reverse) -> tuple[np.ndarray, float]:
        """Voxels (n, 3) from start to goal joined by line of sight, and the cost; none when unreachable.
        `reverse()`: the static cost-to-go's reverse search, begun towards `start` at the first call."""

    def _reverse_from(self, start):
        return lambda: self._map.reverse_from(start)

    # -- the grid -------------------------------------------------------------------------------------

    def _inflation(self, obs: Observation) -> tuple[float, float]:
        return obs.quad_radius + self.margin, obs.quad_half_height + self.margin

    _goal = staticmethod(goal_point)
    _position = staticmethod(position_of)

    def current_grid(self, obs: Observation) -> np.ndarray:
        """The static layer with the movers marked, swept along their velocity, on a buffer kept from tick
        to tick: the voxels the last tick's marks set are cleared again (a copy of the whole layer each tick
        cost as much as the marking), the buffer copied afresh when the static layer has changed since or the
        last marks set more voxels than were recorded. Valid until the next call."""
        grid = self._static
        if self._work_of != (grid, grid.version) or self._marked > len(self._changed):
            if self._marked > len(self._changed):
                self._changed = np.empty(2 * self._marked, dtype=np.int64)
            self._work = grid.blocked.copy()
            self._work_of = (grid, grid.version)
        else:
            unmark(self._work, self._changed, self._marked)
        rows = swept_rows(obs.moving_obstacles, self.sweep_horizon, self.resolution / 2)
        self._marked = grid.mark_rows(rows, *self._inflation(obs), into=self._work, changed=self._changed)
        return self._work

    # -- the tick -------------------------------------------------------------------------------------



class VoxelPlanner(VoxelBase):
    """The path planners' shell: the search's voxels flown by `PathFollower3D`, replanned every
    `replan_period` s or when the path ahead lost its line of sight."""

    params = VoxelBase.params[:5] + (
        Param("lookahead", float, 0.6, "path follower look-ahead, m", 0.0, 10.0, exclusive_minimum=True), STUCK)

    def __init__(self, speed: float = 1.0, resolution: float = 0.1, margin: float = DEFAULT_MARGIN,
                 replan_period: float = 0.5, sweep_horizon: float = 1.0, lookahead: float = 0.6,
                 stuck_timeout: float = 10.0):
        self.follower = PathFollower3D(lookahead=lookahead)
        super().__init__(speed, resolution, margin, replan_period, sweep_horizon, stuck_timeout)

    def reset(self, obs: Observation | None) -> None:
        super().reset(obs)
        self._voxels: np.ndarray | None = None
        self.follower.set_path(None)

    def _path_blocked(self, blocked: np.ndarray) -> bool:
        """Whether the path ahead (follower segment k runs from voxel k - 1 to voxel k) lost its line of sight."""
        return not vs.path_clear(blocked, self._voxels, max(self.follower.segment - 1, 0))

    def plan(self, obs: Observation) -> Setpoint:
        self._replanned = False
        self._update_map(obs)
        moving = bool(obs.moving_obstacles)
        blocked = self.current_grid(obs) if moving else self._static.blocked
        due = obs.time - self._last_replan >= self.replan_period
        p = self._position(obs)
        # Without movers nothing can block the path between replans (a newly seen static restarts it).
        if self._voxels is None or due or (moving and self._path_blocked(blocked)):
            self._replanned, self._replans, self._last_replan = True, self._replans + 1, obs.time
            start = nearest_free(blocked, self._static.index_of(p))
            voxels = np.empty((0, 3), dtype=np.int64)
            if start is not None and self._goal_voxel is not None:
                voxels, _ = self.search(blocked, np.array(start), np.array(self._goal_voxel),
                                        self._reverse_from(start))
            self._voxels = voxels if len(voxels) else None
            self.follower.set_path(None if self._voxels is None else
                                   np.vstack([p, self._static.centre(self._voxels), self._goal(obs)]))
        if self._voxels is None:
            self._no_path_since = obs.time if self._no_path_since is None else self._no_path_since
            if obs.time - self._no_path_since >= self.stuck_timeout:
                raise PlannerStuck(f"{self.name}: no path to the goal for {self.stuck_timeout:g} s")
            return Setpoint(velocity=(0.0, 0.0) if obs.dims == 2 else (0.0, 0.0, 0.0))
        self._no_path_since = None
        sp = self.follower.setpoint(p, self.speed)
        return Setpoint(velocity=sp.velocity[:2]) if obs.dims == 2 else sp

    def debug(self) -> dict:
        path = self.follower.path
        return {"path": np.empty((0, 3)) if path is None else path.copy(), "replanned": self._replanned,
                "replans": self._replans}


def nearest_free(blocked: np.ndarray, index) -> tuple[int, int, int] | None:
    """The free voxel nearest (by centre) to `index` (itself when free), None when none is; ties to the
    first in index order."""
    i, j, k = vs.nearest_free(blocked, int(index[0]), int(index[1]), int(index[2]))
    return None if i < 0 else (int(i), int(j), int(k))
