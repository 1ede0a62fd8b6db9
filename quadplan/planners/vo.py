"""`vo`: velocity obstacles for the moving obstacles, on top of a global Theta* path on the static map.

Reference: P. Fiorini, Z. Shiller, "Motion Planning in Dynamic Environments Using Velocity
Obstacles", International Journal of Robotics Research 17(7), 1998.

The velocity obstacle of a moving obstacle B is the set of the quad's velocities v that bring it into
B's footprint grown by the quad's radius plus `margin` within the time horizon `horizon`, assuming B
keeps its observed velocity v_B: v is in VO_B iff min over t in [0, horizon] of
dist_B(p + v t, p_B + v_B t) < quad_radius + margin. Our obstacles do not react, so the quad takes the
full avoidance responsibility (no reciprocal ORCA-style split of the effort).

Each tick:
1. The preferred velocity follows a global Theta* path over the static obstacles only (`route.StaticRoute`),
   planned once per episode and again when an avoidance manoeuvre has taken the quad more than
   `replan_distance` off it, or when a static obstacle is seen for the first time (limited sensing): it
   joins the static map where it was first seen and stays, as in the grid planners.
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

Steps 3 and 4 are one kernel (quadplan.kernels.local.vo_select): for each candidate the obstacles are
taken by increasing lower bound on their clearance and dropped once none can lower the minimum, and the
minimum over time is found by walking the samples around the closest approach. Both give the float of
every sample and every obstacle evaluated:

  The relative position of candidate and obstacle is a straight line in t, and the signed distance to a
  disc or a (rotated) rectangle is a convex function of the point, so f(t) is convex in t. The computed
  distance D_i of sample i differs from f(t_i) by rounding only, a few units in the last place of the
  coordinates' magnitude. The walk starts at the sample nearest the closest approach to the obstacle's
  centre and goes right and then left, keeping the least D seen, until a sample exceeds it by more than
  1e-9 (1 + magnitude of the coordinates), many orders above the rounding. Such a sample l (left of the
  least sample b) has f(t_l) > f(t_b); by convexity every sample k beyond it has f(t_k) >= f(t_l), hence
  D_k > D_b: no sample outside the walk can be the minimum. Non-finite inputs take every sample.
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import local
from quadplan.planners import packing, register
from quadplan.planners.base import SPEED, Observation, Planner, Setpoint
from quadplan.planners.grid import DEFAULT_RESOLUTION
from quadplan.planners.params import Param
from quadplan.planners.route import StaticRoute

_SAMPLE = 0.05     # m, largest relative travel between two time samples

def _samples(relative: float, horizon: float) -> tuple[int, float]:
    """Time samples of `horizon_clearance`: their number and the relative travel between two."""
    n = max(2, math.ceil(relative * horizon / _SAMPLE) + 1)
    return n, relative * horizon / (n - 1)


def _term(motion: tuple, footprint: tuple, horizon: float, relative: float, sub1: float, sub2: float | None) -> tuple:
    """One obstacle as `local.vo_select` takes it (a row of local.TERM_WIDTH): its motion (px, py, vx, vy) and
    footprint, the horizon's time samples at `relative` speed, and what is subtracted from its clearance
    (sub1, then sub2 unless None)."""
    n, step = _samples(relative, horizon)
    return (*motion, *footprint, horizon, float(n), 0.5 * step, sub1, 0.0 if sub2 is None else sub2,
            1.0 if sub2 is None else 2.0)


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
        self.route = StaticRoute(self.margin, self.resolution, lookahead, self.replan_distance, "vo")
        angles = np.arange(n_headings) * (2 * math.pi / n_headings)
        fractions = np.arange(1, n_speeds + 1) / n_speeds
        # The fixed part of the candidate set: hover plus speeds x headings (unit: cruise speed).
        self._samples = np.vstack([[0.0, 0.0], (fractions[:, None, None] * np.stack(
            [np.cos(angles), np.sin(angles)], axis=-1)[None]).reshape(-1, 2)])
        self._scaled: tuple[float, np.ndarray] | None = None     # (speed, speed x _samples)
        self.reset(None)

    def reset(self, obs: Observation | None) -> None:
        self.route.reset()
        self._debug: dict = {}
        self._previous: np.ndarray | None = None
        self._statics: dict[int, tuple] = {}       # id -> _static_entry of the static obstacles seen

    def plan(self, obs: Observation) -> Setpoint:
        xy = np.asarray(obs.xy, dtype=float)
        preferred = self.route.velocity(obs, self.speed)
        if self._scaled is None or self._scaled[0] != self.speed:
            self._scaled = (self.speed, self.speed * self._samples)
        candidates = np.empty((len(self._samples) + 1, 2))     # np.vstack([preferred, speed x samples])
        candidates[0] = preferred
        candidates[1:] = self._scaled[1]

        # The obstacles that can matter within the horizons, as `_term`s: moving ones first, then static ones
        # (`_static_entry`).
        x, y = xy.tolist()
        inflation = obs.quad_radius + self.margin
        terms = []
        for o in obs.obstacles:
            if not o.moving:
                continue
            px, py = packing.floats(o.position)
            vx, vy = packing.floats(o.velocity)
            speed = math.hypot(vx, vy)
            bound, footprint = packing.footprint(o)
            reach = (self.speed + speed) * self.horizon + bound + inflation
            if math.hypot(px - x, py - y) <= reach:
                terms.append(_term((px, py, vx, vy), footprint, self.horizon, self.speed + speed, inflation, None))
        statics, quad_radius = self._statics, obs.quad_radius
        for o in obs.obstacles:
            if o.moving:
                continue
            entry = statics.get(id(o))      # looked up here: a call per obstacle and tick costs as much
            if entry is None or entry[0] is not o or entry[1] != quad_radius:
                entry = self._static_entry(o, quad_radius)
            if math.hypot(entry[2] - x, entry[3] - y) <= entry[4]:
                terms.append(entry[5])
        clearance = np.empty(len(candidates))
        previous = self._previous
        qx, qy = (0.0, 0.0) if previous is None else (float(previous[0]), float(previous[1]))
        k, n_admissible = local.vo_select(x, y, candidates, np.array(terms, dtype=float).reshape(-1, local.TERM_WIDTH),
                                          clearance, float(preferred[0]), float(preferred[1]), previous is not None,
                                          qx, qy, self.smoothing)
        chosen = candidates[k]
        self._previous = chosen.copy()
        self._debug = {"velocity": chosen.copy(), "preferred": preferred, "admissible": n_admissible,
                       "clearance": float(clearance[k]), "path": self.route.path.copy()}
        return Setpoint(velocity=(float(chosen[0]), float(chosen[1])))

    def _static_entry(self, o, quad_radius: float) -> tuple:
        """(o, quad_radius, x, y, reach, vo_select term) of a static obstacle, kept in `_statics` by its id: the
        simulation hands out the same objects every tick, so this is worked out once per obstacle and episode
        (`plan` looks the entry up)."""
        if len(self._statics) > 1024:
            self._statics.clear()
        px, py = packing.floats(o.position)
        vx, vy = packing.floats(o.velocity)
        bound, footprint = packing.footprint(o)
        reach = self.speed * self.static_horizon + bound + quad_radius + self.static_margin
        entry = self._statics[id(o)] = (
            o, quad_radius, px, py, reach,
            _term((px, py, vx, vy), footprint, self.static_horizon, self.speed + math.hypot(vx, vy),
                  float(quad_radius), self.static_margin))
        return entry

    def debug(self) -> dict:
        return dict(self._debug)
