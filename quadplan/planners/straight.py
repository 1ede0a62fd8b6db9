"""`straight`: fly the straight line to the goal at cruise speed, with no avoidance.

The floor every planner must beat, and the simplest user of the planner interface."""

from __future__ import annotations

import math

from quadplan.planners import register
from quadplan.planners.base import Observation, Planner, Setpoint


@register
class Straight(Planner):
    name = "straight"
    description = "straight line to the goal at cruise speed, no avoidance (the floor)"

    def plan(self, obs: Observation) -> Setpoint:
        dx, dy = obs.goal - obs.xy
        return Setpoint.heading(math.atan2(dy, dx), self.speed)
