"""`mppi`: model-predictive path integral control on a double integrator, in 2-D and 3-D worlds.

Reference: G. Williams, A. Aldrich, E. Theodorou, "Model Predictive Path Integral Control using Covariance
Variable Importance Sampling", arXiv:1509.01149, 2015 (the information-theoretic update below).

Every tick: `samples` acceleration sequences of `horizon` steps of `dt` s are drawn about the nominal
sequence (Gaussian, std `noise` m/s^2), rolled out on a double integrator with the airframe's limits
(horizontal acceleration `accel` m/s^2, vertical 2 m/s^2, horizontal speed `speed`, climb rate 1 m/s, the
controller's v_max_z) and scored (quadplan.kernels.space.mppi_rollouts):

    sum over the steps of (cost-to-go + effort_weight |a|^2) dt + proximity and collision penalties,
    plus the cost-to-go at the end,

with every obstacle predicted at its observed velocity (moving obstacles, thrown ones included, are
seen where they will be) and the quad's flat collision cylinder against each solid. The nominal becomes
the samples' average weighted by exp(-(S - min S) / temperature); its first acceleration is flown as a
velocity setpoint (3-D in a 3-D world; 2-D in a 2-D one, where the rollouts stay in the plane), and the
sequence is shifted by one tick for the next.

The cost-to-go is the static map's exact one from a global search (quadplan.planners.grid3d.StaticMap:
the 26-connected voxel grid at `map_resolution`, inflated by the quad's size + `map_margin`, its reverse
A* from the goal run to its end when the map is built or grows: the roll-outs look up thousands of
voxels a tick, each then one read), so a wall with one opening, a trap or a
window does not hold it in a local minimum of the distance; `map_resolution=0` takes the straight line
instead. Noise is drawn from a Generator seeded with the episode's seed (`Planner.seed`): same episode,
same record.
"""

from __future__ import annotations

import numpy as np

from quadplan.kernels import space
from quadplan.kernels import voxel_search as vs
from quadplan.planners import packing, register
from quadplan.planners.base import SPEED, Observation, Planner, Setpoint
from quadplan.planners.grid3d import StaticMap
from quadplan.planners.params import Param

VZ_MAX = 1.0          # m/s: the controller's climb limit (Gains.v_max_z)
AZ_MAX = 2.0          # m/s^2: vertical acceleration the rollouts may ask for


@register
class MPPI(Planner):
    name = "mppi"
    description = "model-predictive path integral control (Williams et al. 2015) on a double integrator, 2-D or 3-D"
    dims = 3
    params = (
        SPEED,
        Param("samples", int, 256, "control sequences sampled per tick", 1, 4096),
        Param("horizon", int, 30, "steps per sequence", 1, 200),
        Param("dt", float, 0.1, "s per step", 0.01, 1.0),
        Param("temperature", float, 0.5, "of the exponential weights (lower: greedier)", 1e-6, 1e3),
        Param("noise", float, 1.5, "std of the sampled accelerations, m/s^2", 0.0, 20.0),
        Param("accel", float, 3.0, "horizontal acceleration limit of the model, m/s^2", 0.1, 5.0),
        Param("proximity", float, 0.3, "clearance below which nearness is penalised (not an inflation), m", 0.01,
              5.0),
        Param("effort_weight", float, 0.05, "weight of |a|^2 in the running cost", 0.0, 100.0),
        Param("proximity_weight", float, 20.0, "penalty at zero clearance (quadratic from `proximity`)", 0.0, 1e4),
        Param("map_resolution", float, 0.2, "voxel size of the cost-to-go's map, m (0: the straight line)", 0.0, 1.0),
        Param("map_margin", float, 0.05, "inflation of that map beyond the quad's size, m", 0.0, 2.0),
    )

    def __init__(self, speed: float = 1.0, samples: int = 256, horizon: int = 30, dt: float = 0.1,
                 temperature: float = 0.5, noise: float = 1.5, accel: float = 3.0, proximity: float = 0.3,
                 effort_weight: float = 0.05, proximity_weight: float = 20.0, map_resolution: float = 0.2,
                 map_margin: float = 0.05):
        super().__init__(speed)
        self.samples, self.horizon, self.dt = int(samples), int(horizon), float(dt)
        self.temperature, self.noise, self.accel = float(temperature), float(noise), float(accel)
        self.proximity, self.effort_weight, self.proximity_weight = float(proximity), float(effort_weight), float(
            proximity_weight)
        self.map_resolution, self.map_margin = float(map_resolution), float(map_margin)
        self._rng = np.random.default_rng(0)
        self._nominal = np.zeros((self.horizon, 3))
        self._debug: dict = {}

    def seed(self, seed: int) -> None:
        self._rng = np.random.default_rng([int(seed), 0x4D505049])   # its own stream of the episode seed

    def reset(self, obs: Observation) -> None:
        self._nominal = np.zeros((self.horizon, 3))
        self._costs = np.empty(self.samples)
        self._noise = np.empty((self.samples, self.horizon, 3))
        self._controls = np.empty((self.samples, self.horizon, 3))
        self._weights = np.array([1.0, 1.0, self.effort_weight, self.proximity_weight, 1e4])
        self._map = None
        if obs is not None and self.map_resolution > 0:
            self._map = StaticMap(obs, self.map_resolution, self.map_margin, True, self.name, complete=True)

    def _bounds(self, obs: Observation) -> np.ndarray:
        top = obs.arena_height if obs.arena_height is not None else max(obs.altitude, float(obs.goal3[2])) + 3.0
        return np.array([0.0, obs.arena[0], 0.0, obs.arena[1], obs.quad_half_height + 0.1,
                         top - obs.quad_half_height - 0.05])

    def _in_reach(self, obs: Observation, state: np.ndarray) -> np.ndarray:
        """The obstacle rows that some roll-out could come within `proximity` of: the others cannot change
        a cost (bounding discs and vertical extents against how far the quad and each obstacle can go)."""
        rows = packing.rows3d(obs.obstacles)
        if not len(rows):
            return rows
        span = self.horizon * self.dt
        bound = np.where(rows[:, space.KIND] == space.PRISM_BOX, np.hypot(rows[:, space.HX], rows[:, space.HY]),
                         rows[:, space.RADIUS])
        reach = (self.speed + np.hypot(rows[:, space.VX], rows[:, space.VY])) * span + bound + obs.quad_radius \
            + self.proximity
        near = np.hypot(rows[:, space.PX] - state[0], rows[:, space.PY] - state[1]) <= reach
        rise = (VZ_MAX + np.abs(rows[:, space.VZ])) * span + rows[:, space.HH] + obs.quad_half_height + self.proximity
        near &= np.abs(rows[:, space.PZ] - state[2]) <= rise
        return rows[near]

    def plan(self, obs: Observation) -> Setpoint:
        planar = obs.dims == 2
        state = np.concatenate([obs.position, obs.velocity]).astype(float)
        goal = obs.goal3 if obs.goal_z is not None or planar else np.array([*obs.goal, obs.position[2]])
        if planar:
            state[2], state[5] = obs.altitude, 0.0
            goal = np.array([obs.goal[0], obs.goal[1], obs.altitude])
        noise = self._rng.standard_normal(out=self._noise)      # into a kept buffer: the same draws, no new pages
        noise *= self.noise
        if self._map is not None:
            self._map.update(obs)
            origin, resolution, reverse = self._map.grid.origin, self._map.grid.resolution, self._map.reverse
        else:
            origin, resolution, reverse = np.zeros(3), 1.0, vs.no_reverse()
        space.mppi_rollouts(state, self._nominal, noise, self._in_reach(obs, state), self.dt, self.accel, AZ_MAX,
                            self.speed, VZ_MAX, obs.quad_radius, obs.quad_half_height, self.proximity,
                            self._bounds(obs), origin, resolution, reverse, goal, self._weights, planar,
                            self._costs, self._controls)
        w = np.exp(-(self._costs - self._costs.min()) / self.temperature)
        nominal = (w @ self._controls.reshape(self.samples, -1)).reshape(self.horizon, 3) / w.sum()
        v = state[3:] + nominal[0] * self.dt
        self._debug = {"path": space.integrate(state, nominal, self.dt, self.speed, VZ_MAX),
                       "best_cost": float(self._costs.min())}
        self._nominal = np.concatenate([nominal[1:], nominal[-1:]])          # shifted for the next tick
        n = float(np.hypot(v[0], v[1]))
        if n > self.speed:
            v[:2] *= self.speed / n
        if planar:
            return Setpoint(velocity=(float(v[0]), float(v[1])))
        return Setpoint(velocity=(float(v[0]), float(v[1]), float(min(max(v[2], -VZ_MAX), VZ_MAX))))

    def debug(self) -> dict:
        return dict(self._debug)
