"""A global route on the static map: the shortest any-angle path (`thetastar.theta_star`) around the static
obstacles seen so far, and the velocity that follows it (the shared `PathFollower`).

`vo` takes its preferred velocity from one; a learned policy can see one in its observation (the env's
`guide` option), so that what a network must learn is the local avoidance, not the way through a maze it
sees only eight obstacles of.

The path is planned at the first tick, again when the quad is more than `replan_distance` off it, and
when a static obstacle is seen for the first time (limited sensing): it joins the map where it was first
seen and stays, as in the grid planners.
"""

from __future__ import annotations

import numpy as np

from quadplan.planners.base import Observation, PlannerStuck
from quadplan.planners.follower import PathFollower
from quadplan.planners.grid import DEFAULT_RESOLUTION, OccupancyGrid, world_path
from quadplan.planners.thetastar import theta_star


class StaticRoute:
    """Theta* on the static obstacles inflated by the quad's radius plus `margin`, at `resolution`, followed
    with `lookahead`; `name` says whose route it is in the PlannerStuck raised when there is none."""

    def __init__(self, margin: float, resolution: float = DEFAULT_RESOLUTION, lookahead: float = 0.6,
                 replan_distance: float = 1.0, name: str = "route"):
        self.margin = float(margin)
        self.resolution = float(resolution)
        self.replan_distance = float(replan_distance)
        self.name = name
        self.follower = PathFollower(lookahead=lookahead)
        self.reset()

    def reset(self) -> None:
        self._static: OccupancyGrid | None = None
        self._static_seen: set[str] = set()         # names of the static obstacles in _static
        self.follower.set_path(None)

    @property
    def path(self) -> np.ndarray | None:
        """The route's waypoints, (n, 2), or None before the first `velocity`."""
        return self.follower.path

    def velocity(self, obs: Observation, speed: float) -> np.ndarray:
        """The velocity along the route at `speed` (slower near its end), replanned first if due."""
        xy = np.asarray(obs.xy, dtype=float)
        grew = self._static is not None and self._remember_static(obs)
        if grew or self.follower.path is None or self.follower.distance_to_path(xy) > self.replan_distance:
            self._plan(obs)
        return np.asarray(self.follower.setpoint(xy, speed).velocity)

    def _plan(self, obs: Observation) -> None:
        if self._static is None:
            self._static = OccupancyGrid.from_obstacles(obs.arena, obs.static_obstacles,
                                                        obs.quad_radius + self.margin, self.resolution)
            self._static_seen = {o.name for o in obs.static_obstacles}
        grid = self._static
        start = grid.nearest_free(grid.cell_of(obs.xy))
        goal = grid.nearest_free(grid.cell_of(obs.goal))
        cells = None if start is None or goal is None else theta_star(grid, start, goal)[0]
        if cells is None:
            raise PlannerStuck(f"{self.name}: no path to the goal on the static map")
        self.follower.set_path(world_path(grid, obs.xy, cells, obs.goal))

    def _remember_static(self, obs: Observation) -> bool:
        """Static obstacles seen for the first time join the map where they were seen (with every obstacle
        in view from the first tick, the oracle, the map never changes): True if any did."""
        seen = self._static_seen
        new = [o for o in obs.obstacles if not o.moving and o.name not in seen]
        for o in new:
            self._static.mark(o, obs.quad_radius + self.margin)
            self._static_seen.add(o.name)
        return bool(new)
