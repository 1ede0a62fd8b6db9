"""`apf3d`: the artificial potential field of `apf` in space.

The same potential (quadplan.planners.apf: Khatib's conic/quadratic attraction, (1/rho - 1/rho0)^2
repulsion, local minima reported as `stuck`), with the quad's position, the goal and every obstacle in
3-D: rho is the clearance between the quad's flat collision cylinder and each solid
(quadplan.kernels.space.clearance), and the floor and a solid ceiling repel too. The goal is the goal's
point in space, at the flight altitude when it has none of its own. In a 2-D world it flies in its plane
(the vertical component dropped): it is `apf` with solid clearances.

Where it is trapped: a potential field has a minimum in front of any wall whose opening is not on the
way to the goal (a window off the straight line, a gap to the side): it stops there, `stuck`, as `apf`
does in a U-trap. A low wall across the way traps it too: the repulsion of the wall's face points back
along the way it came, with only a small upward part near the top edge, and the attraction pulls
level, so the forces balance before the quad has climbed (tests/test_mppi.py flies one: `mppi` climbs
over, `apf3d` is stuck).
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import space
from quadplan.planners import packing, register
from quadplan.planners.apf import _EPS, _MIN_RHO, APF
from quadplan.planners.base import Observation


@register
class APF3D(APF):
    name = "apf3d"
    description = "artificial potential field in 3-D: attraction to the goal in space, repulsion from solids"
    dims = 3

    @staticmethod
    def _goal(obs: Observation) -> np.ndarray:
        return obs.goal3 if obs.dims == 3 else np.array([obs.goal[0], obs.goal[1], obs.position[2]])

    def goal_distance(self, obs: Observation) -> float:
        d = self._goal(obs) - obs.position
        return math.hypot(d[0], d[1]) if obs.goal_z is None else float(np.linalg.norm(d))

    def forces(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """(-grad U_att, -grad U_rep) at the quad's position, in m/s, in 3-D (in a 2-D world, z = 0)."""
        p = np.asarray(obs.position, dtype=float)
        to_goal = self._goal(obs) - p
        if obs.dims == 2 or obs.goal_z is None:   # reached horizontally: no pull up or down
            to_goal[2] = 0.0
        d = float(np.linalg.norm(to_goal))
        attract = self.zeta * to_goal if d <= self.d_star else self.zeta * self.d_star * to_goal / d
        top = obs.arena_height if obs.ceiling else math.inf
        r = np.array(space.apf_repulsion(float(p[0]), float(p[1]), float(p[2]), packing.rows3d(obs.obstacles),
                                         float(obs.quad_radius), float(obs.quad_half_height), self.rho0, self.eta,
                                         _EPS, _MIN_RHO, 2.0, 0.0, top))
        if obs.dims == 2:
            attract, r = attract[:2], r[:2]
        return attract, r
