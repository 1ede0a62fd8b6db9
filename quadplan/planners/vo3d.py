"""`vo3d`: the velocity obstacles of `vo` in space, on a global 3-D any-angle path over the static voxel map.

Reference: P. Fiorini, Z. Shiller, "Motion Planning in Dynamic Environments Using Velocity Obstacles",
International Journal of Robotics Research 17(7), 1998.

As `vo` (quadplan.planners.vo), with velocities, obstacles and the path in 3-D:

1. The preferred velocity comes from `PathFollower3D` on a global Lazy Theta* path
   (`grid3d.AnyAngleSearch`, guided as `thetastar3d`'s) over the
   static voxel map (`grid3d.StaticMap`: voxels of
   `resolution`, solids inflated by the quad's radius and half-height plus `map_margin`), planned at the
   first tick and again every `replan_period` s, when the quad is more than `replan_distance` off it, or
   when a static obstacle is first seen (limited sensing: it joins the map where it was seen).
2. Candidates: the preferred velocity, hovering, straight climbs and descents, and `n_speeds` horizontal
   speeds up to cruise x `n_headings` headings x `n_climbs` climb rates from -1 to 1 m/s (the controller's
   v_max_z).
3. A candidate's clearance is the least, over the time samples of its straight flight, of the flat quad's
   clearance to each solid (`space.clearance`: cylinders, boxes, balls) moving on at its observed
   velocity and acceleration (the change of its observed velocity since the last tick; one above
   `accel_limit` is a jump, not an acceleration, and taken as none: so a thrown ball is predicted to fall),
   within `horizon` s less
   `margin` for movers, within `static_horizon` s less `static_margin` for static solids, and to the floor
   and the arena's top; samples at most 5 cm of relative travel apart, lowered by half that spacing (a
   conservative bound: quadplan.kernels.vo3d). Our obstacles do not react: the quad takes the full
   responsibility for avoiding them.
4. The admissible candidate (clearance > 0) of least |v - v_pref| + `smoothing` |v - v_prev| wins (the
   previous command commits the quad to one side of an obstacle); with none admissible, the one of
   largest clearance (braking, when hovering is the least bad).

In a 2-D world (`obs.dims == 2`) it flies in its plane: the map is one layer at the flight altitude, the
candidates are horizontal and the setpoint is 2-D.
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import space, vo3d
from quadplan.planners import packing, register
from quadplan.planners.base import SPEED, Observation, Planner, PlannerStuck, Setpoint
from quadplan.planners.follower import PathFollower3D
from quadplan.planners.grid import DEFAULT_MARGIN
from quadplan.planners.grid3d import AnyAngleSearch, StaticMap, goal_point, nearest_free, position_of
from quadplan.planners.params import Param
from quadplan.planners.vo import VelocityObstacle

_VO = {p.name: p for p in VelocityObstacle.params}      # the parameters it shares with `vo`

VZ_MAX = 1.0       # m/s: the controller's climb limit (Gains.v_max_z)


def _unit_candidates(n_headings: int, n_speeds: int, climbs: np.ndarray) -> np.ndarray:
    """Hover, the straight climbs, then speeds x headings x climbs; horizontal in units of cruise, vertical of
    VZ_MAX."""
    angles = np.arange(n_headings) * (2 * math.pi / n_headings)
    fractions = np.arange(1, n_speeds + 1) / n_speeds
    still = [(0.0, 0.0, 0.0)] + [(0.0, 0.0, c) for c in climbs if c != 0.0]
    moving = [(f * math.cos(a), f * math.sin(a), c) for f in fractions for a in angles for c in climbs]
    return np.array(still + moving, dtype=float)


@register
class VelocityObstacle3D(Planner):
    name = "vo3d"
    description = "velocity obstacles in 3-D (Fiorini & Shiller 1998) on a global 3-D Theta* path over the voxel map"
    dims = 3
    params = (
        SPEED,
        *(_VO[name] for name in ("horizon", "margin")),
        Param("n_headings", int, 16, "candidate headings", 4, 720),
        Param("n_speeds", int, 3, "candidate horizontal speeds per heading", 1, 50),
        Param("n_climbs", int, 5, "candidate climb rates from -1 to 1 m/s (1: level only)", 1, 21),
        *(_VO[name] for name in ("static_horizon", "static_margin")),
        Param("resolution", float, 0.1, "voxel size of the global path's map, m", 0.02, 1.0),
        Param("map_margin", float, DEFAULT_MARGIN, "inflation of that map beyond the quad's size, m", 0.0, 5.0),
        Param("replan_period", float, 1.0, "s of sim time between global replans", 0.0, 600.0,
              exclusive_minimum=True),
        *(_VO[name] for name in ("lookahead", "replan_distance", "smoothing")),
        Param("accel_limit", float, 15.0, "largest observed acceleration of a mover taken as one, m/s^2 "
              "(0: constant velocity)", 0.0, 1000.0),
    )

    def __init__(self, speed: float = 1.0, horizon: float = 2.0, margin: float = 0.15, n_headings: int = 16,
                 n_speeds: int = 3, n_climbs: int = 5, static_horizon: float = 0.5, static_margin: float = 0.05,
                 resolution: float = 0.1, map_margin: float = DEFAULT_MARGIN, lookahead: float = 0.6,
                 replan_period: float = 1.0, replan_distance: float = 1.0, smoothing: float = 0.5,
                 accel_limit: float = 15.0):
        super().__init__(speed)
        if not (horizon > 0 and margin >= 0 and n_headings >= 4 and n_speeds >= 1 and n_climbs >= 1
                and static_horizon >= 0 and static_margin >= 0 and replan_period > 0 and replan_distance > 0
                and smoothing >= 0 and accel_limit >= 0):
            raise ValueError("bad vo3d parameters")
        self.horizon, self.margin = float(horizon), float(margin)
        self.static_horizon, self.static_margin = float(static_horizon), float(static_margin)
        self.resolution, self.map_margin = float(resolution), float(map_margin)
        self.replan_period, self.replan_distance = float(replan_period), float(replan_distance)
        self.smoothing, self.accel_limit = float(smoothing), float(accel_limit)
        self.follower = PathFollower3D(lookahead=lookahead, climb_max=VZ_MAX)
        climbs = np.linspace(-1.0, 1.0, n_climbs) if n_climbs > 1 else np.zeros(1)
        self._units = {3: _unit_candidates(n_headings, n_speeds, climbs),
                       2: _unit_candidates(n_headings, n_speeds, np.zeros(1))}
        self.reset(None)

    def reset(self, obs: Observation | None) -> None:
        self._map: StaticMap | None = None
        self._search = AnyAngleSearch()
        self._last_plan = -math.inf
        self._previous: np.ndarray | None = None
        self._seen: dict[str, np.ndarray] = {}     # mover name -> (time, vx, vy, vz) at the last tick
        self._debug: dict = {}
        self.follower.set_path(None)
        if obs is not None:      # the grid's size is checked (and refused in one line) before take-off
            self._map = StaticMap(obs, self.resolution, self.map_margin, True, self.name)

    def _plan_global(self, obs: Observation, p: np.ndarray) -> None:
        grid = self._map.grid
        start = nearest_free(grid.blocked, grid.index_of(p))
        voxels = np.empty((0, 3), dtype=np.int64)
        if start is not None and self._map.goal_voxel is not None:
            voxels, _ = self._search(grid.blocked, np.array(start), np.array(self._map.goal_voxel),
                                     lambda: self._map.reverse_from(start))
        if not len(voxels):
            raise PlannerStuck("vo3d: no path to the goal on the static map")
        self.follower.set_path(np.vstack([p, grid.centre(voxels), goal_point(obs)]))
        self._last_plan = obs.time

    def _preferred(self, obs: Observation, p: np.ndarray) -> np.ndarray:
        """The follower's velocity toward its carrot, the global path replanned first when due (docstring)."""
        if self._map is None:
            self._map = StaticMap(obs, self.resolution, self.map_margin, True, self.name)
        grew = self._map.update(obs)
        path = self.follower.path
        if (grew or path is None or obs.time - self._last_plan >= self.replan_period
                or float(np.linalg.norm(p - self.follower.point_at(self.follower.progress))) > self.replan_distance):
            self._plan_global(obs, p)
        return np.array(self.follower.setpoint(p, self.speed).velocity, dtype=float)

    def _terms(self, obs: Observation, p: np.ndarray) -> np.ndarray:
        """The obstacles some candidate could come within its margin of within its horizon, as vo3d's terms:
        movers over `horizon`, static solids over `static_horizon` (bounding balls against the reach;
        quadplan.kernels.vo3d.near_terms)."""
        rows = packing.rows3d(obs.obstacles)
        if not len(rows):
            return np.empty((0, vo3d.TERM_WIDTH))
        moving = np.array([o.moving for o in obs.obstacles], dtype=bool)
        accel = self._accelerations(obs, rows, moving)
        out = np.empty((len(rows), vo3d.TERM_WIDTH))
        n = vo3d.near_terms(rows, moving, accel, float(p[0]), float(p[1]), float(p[2]), float(obs.quad_radius),
                            float(obs.quad_half_height), math.hypot(self.speed, VZ_MAX if obs.dims == 3 else 0.0),
                            self.horizon, self.static_horizon, self.margin, self.static_margin, out)
        return out[:n]

    def _accelerations(self, obs: Observation, rows: np.ndarray, moving: np.ndarray) -> np.ndarray:
        """(n, 3): each mover's change of observed velocity since the last tick over the time between, none
        for static obstacles, a mover first seen, or one above `accel_limit` (a jump: a throw, a landing)."""
        accel = np.zeros((len(rows), 3))
        seen = {}
        for k, o in enumerate(obs.obstacles):
            if not moving[k]:
                continue
            now = np.array([obs.time, *rows[k, space.VX:space.VZ + 1]])
            last = self._seen.get(o.name)
            if last is not None and now[0] > last[0]:
                a = (now[1:] - last[1:]) / (now[0] - last[0])
                if float(np.linalg.norm(a)) <= self.accel_limit:
                    accel[k] = a
            seen[o.name] = now
        self._seen = seen
        return accel

    def plan(self, obs: Observation) -> Setpoint:
        planar = obs.dims == 2
        p = position_of(obs)
        preferred = self._preferred(obs, p)
        if planar:
            preferred[2] = 0.0
        units = self._units[2 if planar else 3]
        candidates = np.empty((len(units) + 1, 3))
        candidates[0] = preferred
        candidates[1:, :2] = units[:, :2] * self.speed
        candidates[1:, 2] = units[:, 2] * VZ_MAX
        top = obs.arena_height if obs.arena_height is not None else math.inf
        clearances = np.empty(len(candidates))
        q = (0.0, 0.0, 0.0) if self._previous is None else tuple(float(v) for v in self._previous)
        scene = (float(p[0]), float(p[1]), float(p[2]), candidates, self._terms(obs, p), float(obs.quad_radius),
                 float(obs.quad_half_height), 0.0, float(top), self.static_horizon, self.static_margin)
        k = vo3d.select(*scene, clearances, float(preferred[0]), float(preferred[1]), float(preferred[2]),
                        self._previous is not None, *q, self.smoothing)
        chosen = candidates[k].copy()
        self._previous = chosen
        self._debug = {"path": self.follower.path.copy(), "velocity": chosen, "preferred": preferred,
                       "clearance": float(clearances[k]), "candidates": candidates}
        self._scene = scene
        if planar:
            return Setpoint(velocity=(float(chosen[0]), float(chosen[1])))
        return Setpoint(velocity=(float(chosen[0]), float(chosen[1]), float(chosen[2])))

    def debug(self) -> dict:
        """The tick's values; every candidate's clearance is computed here, for an observer (the choice
        needs only those up to the first admissible candidate in order of preference)."""
        out = dict(self._debug)
        if "candidates" in out:
            clearances = np.empty(len(out["candidates"]))
            vo3d.candidate_clearances(*self._scene, clearances)
            out.update(clearances=clearances, admissible=int((clearances > 0.0).sum()))
        return out
