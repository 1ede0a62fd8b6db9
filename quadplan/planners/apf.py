"""`apf`: the classic artificial potential field, local minima and all.

Reference: O. Khatib, "Real-Time Obstacle Avoidance for Manipulators and Mobile Robots",
International Journal of Robotics Research 5(1), 1986.

Potential U = U_att + sum over obstacles of U_rep; the commanded velocity is -grad U, capped at
cruise speed (its direction is the heading).

- Attraction (conic far, quadratic near, continuous gradient at d = d*):
  U_att = zeta d^2 / 2 for d <= d*, zeta d* d - zeta d*^2 / 2 beyond, with d the distance to the goal
  and zeta = speed / d*, so the far-field pull is exactly cruise speed and the quadratic bowl slows the
  quad down within d* of the goal.
- Repulsion from every obstacle, static and moving (its footprint where it is observed now):
  U_rep = eta (1/rho - 1/rho0)^2 / 2 for rho <= rho0, 0 beyond, with rho the clearance between the
  quad's collision cylinder and the obstacle's surface (signed footprint distance - quad radius,
  floored at 1 cm so a penetration still pushes out) and rho0 the influence distance. grad rho is
  the footprint's outward normal, taken by central differences of the footprint distance (the sum is a
  kernel, quadplan.kernels.local.apf_repulsion).

APF is the textbook example of a planner caught in local minima (a U-shaped trap facing the goal).
That is reported, not patched: `plan` raises `PlannerStuck` when the net progress towards the goal
over the last `stuck_window` seconds of sim time is under `stuck_progress` metres (default 0.5 m in
10 s), or when |grad U| falls below `min_gradient` (m/s) outside the goal tolerance.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from quadplan.kernels import local
from quadplan.planners import packing, register
from quadplan.planners.base import SPEED, Observation, Planner, PlannerStuck, Setpoint
from quadplan.planners.params import Param

_EPS = 1e-4        # m, finite-difference step for the obstacle normal
_MIN_RHO = 0.01    # m, clearance floor in the repulsive term


@register
class APF(Planner):
    name = "apf"
    description = "artificial potential field (Khatib 1986): conic/quadratic attraction, surface repulsion"
    params = (
        SPEED,
        Param("d_star", float, 1.0, "goal distance where attraction turns from quadratic to conic, m", 0.0, 100.0,
              exclusive_minimum=True),
        Param("eta", float, 0.05, "repulsion gain", 0.0, 1e3),
        Param("rho0", float, 1.0, "repulsion influence distance, m", 0.0, 20.0, exclusive_minimum=True),
        Param("stuck_window", float, 10.0, "s over which progress is measured", 0.0, 600.0, exclusive_minimum=True),
        Param("stuck_progress", float, 0.5, "m of progress towards the goal needed per window", 0.0, 100.0),
        Param("min_gradient", float, 0.01, "|grad U| below which it is stuck, m/s", 0.0, 10.0),
    )

    def __init__(self, speed: float = 1.0, d_star: float = 1.0, eta: float = 0.05, rho0: float = 1.0,
                 stuck_window: float = 10.0, stuck_progress: float = 0.5, min_gradient: float = 0.01):
        super().__init__(speed)
        if not (d_star > 0 and eta >= 0 and rho0 > 0 and stuck_window > 0 and min_gradient >= 0):
            raise ValueError("need d_star > 0, eta >= 0, rho0 > 0, stuck_window > 0, min_gradient >= 0")
        self.d_star = float(d_star)
        self.zeta = self.speed / self.d_star
        self.eta = float(eta)
        self.rho0 = float(rho0)
        self.stuck_window = float(stuck_window)
        self.stuck_progress = float(stuck_progress)
        self.min_gradient = float(min_gradient)
        self.reset(None)

    def reset(self, obs: Observation | None) -> None:
        self._history: collections.deque[tuple[float, float]] = collections.deque()
        self._debug: dict = {}
        self._static: tuple = ((), np.zeros((0, 10)))     # the static obstacles and their rows (_rows)

    def forces(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """(-grad U_att, -grad U_rep) at the quad's position, in m/s."""
        # In Python floats: the same operations, in the same order, as numpy's on the (2,) arrays.
        x, y = float(obs.position[0]), float(obs.position[1])
        tx, ty = float(obs.goal[0]) - x, float(obs.goal[1]) - y
        d = math.hypot(tx, ty)
        if d <= self.d_star:
            attract = (self.zeta * tx, self.zeta * ty)
        else:
            pull = self.zeta * self.d_star
            attract = (pull * tx / d, pull * ty / d)
        # Every obstacle goes to the kernel: one beyond rho0 adds no term there, so the sum is the same.
        r = local.apf_repulsion(x, y, self._rows(obs.obstacles), float(obs.quad_radius), self.rho0, self.eta, _EPS,
                                _MIN_RHO, 2.0)
        return np.array(attract), np.array(r, dtype=float)

    def _rows(self, obstacles) -> np.ndarray:
        """The obstacles as kernels.local's rows (position, a velocity the repulsion does not read, footprint).
        The leading static obstacles' rows are kept while they come as the same objects (every tick under
        `oracle`), so a tick packs only the movers, whose arrays the simulation made (packing.states)."""
        kept, block = self._static
        k = len(kept)
        if not (k <= len(obstacles) and (k == len(obstacles) or obstacles[k].moving)
                and all(a is b for a, b in zip(kept, obstacles[:k], strict=True))):
            k = 0
            while k < len(obstacles) and not obstacles[k].moving:
                k += 1
            kept = obstacles[:k]
            block = np.array([(*packing.floats(o.position), 0.0, 0.0, *packing.footprint(o)[1]) for o in kept],
                             dtype=float).reshape(-1, 10)
            self._static = (kept, block)
        if k == len(obstacles):
            return block
        rest = obstacles[k:]
        rows = np.zeros((len(obstacles), 10))
        rows[:k] = block
        rows[k:, local.PX:local.PY + 1] = packing.states(rest)[0]
        rows[k:, local.BOX:] = packing.shapes(rest)
        return rows

    def goal_distance(self, obs: Observation) -> float:
        return math.hypot(float(obs.goal[0]) - float(obs.position[0]), float(obs.goal[1]) - float(obs.position[1]))

    def plan(self, obs: Observation) -> Setpoint:
        attract, repulse = self.forces(obs)
        force = attract + repulse
        magnitude = math.hypot(*force.tolist())
        dist = self.goal_distance(obs)
        self._debug = {"attractive": attract, "repulsive": repulse, "force": force}

        if dist > obs.goal_tolerance and magnitude < self.min_gradient:
            raise PlannerStuck(f"{self.name}: potential gradient vanished ({magnitude:.3g} m/s) "
                               f"{dist:.2f} m from the goal (local minimum)")
        self._history.append((obs.time, dist))
        # Keep exactly one sample at least a window old: the reference for the progress test.
        while len(self._history) > 1 and self._history[1][0] <= obs.time - self.stuck_window:
            self._history.popleft()
        t0, d0 = self._history[0]
        if obs.time - t0 >= self.stuck_window and d0 - dist < self.stuck_progress:
            raise PlannerStuck(f"{self.name}: {d0 - dist:.2f} m progress towards the goal in the last "
                               f"{obs.time - t0:.1f} s (local minimum)")

        if magnitude == 0:
            return Setpoint(velocity=(0.0,) * len(force))
        v = force * (min(magnitude, self.speed) / magnitude)
        return Setpoint(velocity=tuple(v.tolist()))

    def debug(self) -> dict:
        return dict(self._debug)
