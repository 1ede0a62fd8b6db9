"""`vo`: velocity obstacles for the moving obstacles, on top of a global Theta* path on the static map.

Reference: P. Fiorini, Z. Shiller, "Motion Planning in Dynamic Environments Using Velocity
Obstacles", International Journal of Robotics Research 17(7), 1998.

The velocity obstacle of a moving obstacle B is the set of the quad's velocities v that bring it into
B's footprint grown by the quad's radius plus `margin` within the time horizon `horizon`, assuming B
keeps its observed velocity v_B: v is in VO_B iff min over t in [0, horizon] of
dist_B(p + v t, p_B + v_B t) < quad_radius + margin. Our obstacles do not react, so the quad takes the
full avoidance responsibility (no reciprocal ORCA-style split of the effort).

Each tick:
1. The preferred velocity comes from the shared `PathFollower` on a global Theta* path
   (`thetastar.theta_star`) over the static obstacles only, planned once per episode and again when
   an avoidance manoeuvre has taken the quad more than `replan_distance` off it.
2. Candidates: the preferred velocity, hovering (0), and `n_speeds` speeds up to cruise times
   `n_headings` headings.
3. A candidate is admissible iff it is outside every moving obstacle's VO and its straight flight for
   `static_horizon` seconds keeps the quad `static_margin` clear of every static obstacle (the global
   path handles the static map; this check keeps a dodge from running into it).
   Both minima over time are taken on samples at most 5 cm of relative travel apart and lowered by
   half that spacing: the footprint distance is 1-Lipschitz, so the test is conservative.
4. The admissible candidate with the least cost |v - v_pref| + `smoothing` |v - v_prev| wins: the
   term in the previous command commits the quad to one side of an obstacle; without it the winner
   flips between the two edges of a head-on obstacle's cone from tick to tick while the airframe,
   which cannot change velocity instantly, flies into the middle. With none admissible, the
   least-penetrating candidate (largest worst clearance over both tests) is flown; hovering is among
   the candidates, so braking is chosen when it is the least bad.
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.planners import register
from quadplan.planners.base import SPEED, Observation, Planner, PlannerStuck, Setpoint
from quadplan.planners.follower import PathFollower
from quadplan.planners.grid import DEFAULT_RESOLUTION, OccupancyGrid, world_path
from quadplan.planners.params import Param
from quadplan.planners.thetastar import theta_star

_SAMPLE = 0.05     # m, largest relative travel between two time samples


def horizon_clearance(xy, velocities: np.ndarray, obstacle, horizon: float, own_speed: float) -> np.ndarray:
    """Lower bound on min over t in [0, horizon] of the footprint distance from xy + v t to the
    obstacle moving at its observed velocity, for each candidate v in `velocities` (M, 2)."""
    v_obs = np.asarray(obstacle.velocity, dtype=float)
    relative = own_speed + math.hypot(*v_obs)
    n = max(2, math.ceil(relative * horizon / _SAMPLE) + 1)
    t = np.linspace(0.0, horizon, n)
    points = np.asarray(xy, dtype=float) + velocities[:, None, :] * t[None, :, None]        # (M, T, 2)
    centres = np.asarray(obstacle.position, dtype=float) + v_obs * t[:, None]               # (T, 2)
    step = relative * horizon / (n - 1)
    return obstacle.distance(points, position=centres).min(axis=1) - 0.5 * step


@register
class VelocityObstacle(Planner):
    name = "vo"
    description = "velocity obstacles (Fiorini & Shiller 1998) on a global Theta* path over the static map"
    params = (
        SPEED,
        Param("horizon", float, 2.0, "s of the velocity-obstacle time horizon", 0.0, 30.0, exclusive_minimum=True),
        Param("margin", float, 0.15, "extra clearance to moving obstacles, m", 0.0, 5.0),
        Param("n_headings", int, 32, "candidate headings", 4, 720),
        Param("n_speeds", int, 4, "candidate speeds per heading", 1, 50),
        Param("static_horizon", float, 0.5, "s of look-ahead against static obstacles", 0.0, 30.0),
        Param("static_margin", float, 0.05, "extra clearance to static obstacles, m", 0.0, 5.0),
        Param("resolution", float, DEFAULT_RESOLUTION, "cell size of the global Theta* grid, m", 0.01, 1.0),
        Param("lookahead", float, 0.6, "path follower look-ahead, m", 0.0, 10.0, exclusive_minimum=True),
        Param("replan_distance", float, 1.0, "m off the global path before it is replanned", 0.0, 100.0,
              exclusive_minimum=True),
        Param("smoothing", float, 0.5, "weight of the previous velocity in the choice", 0.0, 100.0),
    )

    def __init__(self, speed: float = 1.0, horizon: float = 2.0, margin: float = 0.15,
                 n_headings: int = 32, n_speeds: int = 4, static_horizon: float = 0.5,
                 static_margin: float = 0.05, resolution: float = DEFAULT_RESOLUTION,
                 lookahead: float = 0.6, replan_distance: float = 1.0, smoothing: float = 0.5):
        super().__init__(speed)
        if not (horizon > 0 and margin >= 0 and n_headings >= 4 and n_speeds >= 1 and static_horizon >= 0
                and static_margin >= 0 and replan_distance > 0 and smoothing >= 0):
            raise ValueError("bad vo parameters")
        self.horizon = float(horizon)
        self.margin = float(margin)
        self.static_horizon = float(static_horizon)
        self.static_margin = float(static_margin)
        self.resolution = float(resolution)
        self.replan_distance = float(replan_distance)
        self.smoothing = float(smoothing)
        self.follower = PathFollower(lookahead=lookahead)
        angles = np.arange(n_headings) * (2 * math.pi / n_headings)
        fractions = np.arange(1, n_speeds + 1) / n_speeds
        # The fixed part of the candidate set: hover plus speeds x headings (unit: cruise speed).
        self._samples = np.vstack([[0.0, 0.0], (fractions[:, None, None] * np.stack(
            [np.cos(angles), np.sin(angles)], axis=-1)[None]).reshape(-1, 2)])
        self.reset(None)

    def reset(self, obs: Observation | None) -> None:
        self._static: OccupancyGrid | None = None
        self.follower.set_path(None)
        self._debug: dict = {}
        self._previous: np.ndarray | None = None

    def _plan_global(self, obs: Observation) -> None:
        if self._static is None:
            self._static = OccupancyGrid.from_obstacles(obs.arena, obs.static_obstacles,
                                                        obs.quad_radius + self.margin, self.resolution)
        grid = self._static
        start = grid.nearest_free(grid.cell_of(obs.xy))
        goal = grid.nearest_free(grid.cell_of(obs.goal))
        cells = None if start is None or goal is None else theta_star(grid, start, goal)[0]
        if cells is None:
            raise PlannerStuck("vo: no path to the goal on the static map")
        self.follower.set_path(world_path(grid, obs.xy, cells, obs.goal))

    def plan(self, obs: Observation) -> Setpoint:
        xy = np.asarray(obs.xy, dtype=float)
        if self.follower.path is None or self.follower.distance_to_path(xy) > self.replan_distance:
            self._plan_global(obs)
        preferred = np.asarray(self.follower.setpoint(xy, self.speed).velocity)
        candidates = np.vstack([preferred, self.speed * self._samples])

        clearance = np.full(len(candidates), np.inf)
        inflation = obs.quad_radius + self.margin
        for o in obs.moving_obstacles:
            reach = (self.speed + math.hypot(*o.velocity)) * self.horizon + o.bounding_radius + inflation
            if math.hypot(*(np.asarray(o.position) - xy)) <= reach:
                c = horizon_clearance(xy, candidates, o, self.horizon, self.speed) - inflation
                clearance = np.minimum(clearance, c)
        for o in obs.static_obstacles:
            reach = self.speed * self.static_horizon + o.bounding_radius + obs.quad_radius + self.static_margin
            if math.hypot(*(np.asarray(o.position) - xy)) <= reach:
                c = horizon_clearance(xy, candidates, o, self.static_horizon, self.speed)
                clearance = np.minimum(clearance, c - obs.quad_radius - self.static_margin)

        admissible = clearance > 0
        if admissible.any():
            cost = np.hypot(*(candidates - preferred).T)
            if self._previous is not None:
                cost = cost + self.smoothing * np.hypot(*(candidates - self._previous).T)
            miss = np.where(admissible, cost, np.inf)
            k = int(np.argmin(miss))
        else:
            k = int(np.argmax(clearance))   # least penetrating; hover is a candidate (brake)
        chosen = candidates[k]
        self._previous = chosen.copy()
        self._debug = {"velocity": chosen.copy(), "preferred": preferred, "admissible": int(admissible.sum()),
                       "clearance": float(clearance[k]), "path": self.follower.path.copy()}
        return Setpoint(velocity=(float(chosen[0]), float(chosen[1])))

    def debug(self) -> dict:
        return dict(self._debug)
