"""The scenario data model: obstacles and worlds (SPEC §1), as frozen dataclasses.

The bottom of the scenario layer: `quadplan.worlds.motion` (the `Motion` spec and its functions of time) <-
this module <- `quadplan.worlds.families` (generated worlds) <- `quadplan.worlds.scenario` (files, validation,
built-ins and the references of SPEC §2, resolved there and only there). Nothing here imports upwards.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadplan.worlds.geometry import footprint_distance
from quadplan.worlds.motion import Motion, motion_position, motion_velocity

DEFAULT_HEIGHT = 3.0

__all__ = ["DEFAULT_HEIGHT", "Motion", "Obstacle", "Scenario"]


@dataclass(frozen=True)
class Obstacle:
    """A cylinder or box standing on the floor; in the flight plane, its footprint."""

    name: str
    shape: str                                  # "cylinder" | "box"
    position: tuple[float, float]               # footprint centre at t = 0, m
    radius: float = 0.0                         # cylinder, m
    size: tuple[float, float] = (0.0, 0.0)      # box: full side lengths along its own x and y, m
    yaw: float = 0.0                            # box, rad
    height: float = DEFAULT_HEIGHT              # m
    motion: Motion | None = None

    @property
    def moving(self) -> bool:
        return self.motion is not None

    @property
    def half_size(self) -> tuple[float, float]:
        return (self.size[0] / 2.0, self.size[1] / 2.0)

    def position_at(self, t) -> np.ndarray:
        """Footprint centre at time(s) t: shape (2,) for a float, t.shape + (2,) for an array."""
        if self.motion is None:
            return np.broadcast_to(np.asarray(self.position, dtype=float), np.shape(t) + (2,)).copy()
        return motion_position(self.motion, self.position, t)

    def velocity_at(self, t) -> np.ndarray:
        """Velocity of the footprint centre (m/s), same shapes as `position_at`."""
        if self.motion is None:
            return np.zeros(np.shape(t) + (2,))
        return motion_velocity(self.motion, self.position, t)

    def distance(self, points, t: float = 0.0) -> np.ndarray:
        """Signed distance from points (..., 2) to the footprint at time t (negative inside)."""
        return footprint_distance(points, self.shape, self.position_at(t), self.radius, self.half_size,
                                  self.yaw)


@dataclass(frozen=True)
class Scenario:
    """One world: arena, start, goal and obstacles. Equality ignores `source` (where it came from)."""

    name: str
    description: str
    time_limit: float                           # s of sim time
    altitude: float                             # m
    arena: tuple[float, float]                  # (size_x, size_y), m
    start: tuple[float, float]
    start_heading: float                        # rad
    goal: tuple[float, float]
    goal_tolerance: float                       # m
    obstacles: tuple[Obstacle, ...]
    source: str = field(default="", compare=False)  # "paper-static", "crossing:17" or a path

    @property
    def static_obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(o for o in self.obstacles if not o.moving)

    @property
    def moving_obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(o for o in self.obstacles if o.moving)
