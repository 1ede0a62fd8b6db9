"""The scenario data model: obstacles and worlds (SPEC §1), as frozen dataclasses.

The bottom of the scenario layer: `quadplan.worlds.motion` (the `Motion` spec and its functions of time) <-
this module <- `quadplan.worlds.families` (generated worlds) <- `quadplan.worlds.scenario` (files, validation,
built-ins and the references of SPEC §2, resolved there and only there). Nothing here imports upwards.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadplan.worlds.geometry import footprint_distance, solid_distance
from quadplan.worlds.motion import Motion, motion_position, motion_velocity

DEFAULT_HEIGHT = 3.0

__all__ = ["DEFAULT_HEIGHT", "Motion", "Obstacle", "Scenario"]


@dataclass(frozen=True)
class Obstacle:
    """A cylinder, box or sphere: standing on the floor (`z` None) or centred at `z` (3-D worlds); in the
    flight plane of a 2-D world, its footprint."""

    name: str
    shape: str                                  # "cylinder" | "box" | "sphere"
    position: tuple[float, float]               # centre (x, y) at t = 0, m
    radius: float = 0.0                         # cylinder, sphere, m
    size: tuple[float, float] = (0.0, 0.0)      # box: full side lengths along its own x and y, m
    yaw: float = 0.0                            # box, rad
    height: float = DEFAULT_HEIGHT              # m, full vertical extent (a sphere: 2 radius)
    motion: Motion | None = None
    z: float | None = None                      # m, the body's vertical centre at t = 0; None: on the floor

    @property
    def moving(self) -> bool:
        return self.motion is not None

    @property
    def half_size(self) -> tuple[float, float]:
        return (self.size[0] / 2.0, self.size[1] / 2.0)

    @property
    def half_height(self) -> float:
        return self.height / 2.0

    @property
    def center_z(self) -> float:
        """The body's vertical centre at t = 0 (half its height for one standing on the floor)."""
        return self.half_height if self.z is None else self.z

    @property
    def origin(self) -> tuple[float, float, float]:
        """The body's centre (x, y, z) at t = 0."""
        return (self.position[0], self.position[1], self.center_z)

    def position_at(self, t) -> np.ndarray:
        """Centre (x, y) at time(s) t: shape (2,) for a float, t.shape + (2,) for an array."""
        if self.motion is None:
            return np.broadcast_to(np.asarray(self.position, dtype=float), np.shape(t) + (2,)).copy()
        if self.motion.planar:
            return motion_position(self.motion, self.position, t)
        return self.position3_at(t)[..., :2]

    def velocity_at(self, t) -> np.ndarray:
        """Horizontal velocity of the centre (m/s), same shapes as `position_at`."""
        if self.motion is None:
            return np.zeros(np.shape(t) + (2,))
        if self.motion.planar:
            return motion_velocity(self.motion, self.position, t)
        return self.velocity3_at(t)[..., :2]

    def position3_at(self, t) -> np.ndarray:
        """Centre (x, y, z) at time(s) t: shape (3,) for a float, t.shape + (3,) for an array."""
        if self.motion is None:
            return np.broadcast_to(np.asarray(self.origin, dtype=float), np.shape(t) + (3,)).copy()
        if self.motion.planar:   # (x, y) exactly as in 2-D, the height unchanged
            xy = motion_position(self.motion, self.position, t)
            return np.concatenate([xy, np.full(xy.shape[:-1] + (1,), self.center_z)], axis=-1)
        return motion_position(self.motion, self.origin, t, self.half_height)

    def velocity3_at(self, t) -> np.ndarray:
        """Velocity (vx, vy, vz) of the centre, same shapes as `position3_at`."""
        if self.motion is None:
            return np.zeros(np.shape(t) + (3,))
        if self.motion.planar:
            v = motion_velocity(self.motion, self.position, t)
            return np.concatenate([v, np.zeros(v.shape[:-1] + (1,))], axis=-1)
        return motion_velocity(self.motion, self.origin, t, self.half_height)

    def distance(self, points, t: float = 0.0) -> np.ndarray:
        """Signed distance from points (..., 2) to the footprint at time t (negative inside)."""
        return footprint_distance(points, self.shape, self.position_at(t), self.radius, self.half_size,
                                  self.yaw)

    def distance3(self, points, t: float = 0.0) -> np.ndarray:
        """Signed distance from points (..., 3) to the solid at time t (negative inside)."""
        return solid_distance(points, self.shape, self.position3_at(t), self.radius, self.half_size, self.yaw,
                              self.half_height)


@dataclass(frozen=True)
class Scenario:
    """One world: arena, start, goal and obstacles. Equality ignores `source` (where it came from).

    A 3-D world (`dims == 3`: its file used a key of SPEC §7) may give the arena a height (and make the
    ceiling solid), the start and goal an altitude (`start_z`: the take-off climbs there; `goal_z`: the
    goal is reached in 3-D) and its obstacles any place in the air. A 2-D world leaves them None."""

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
    dims: int = 2                               # 3: a world of SPEC §7
    arena_height: float | None = None           # m; None: no top (the arena is open above)
    ceiling: bool = False                       # the arena's top is a collision surface
    start_z: float | None = None                # m: the take-off climbs to it (else to `altitude`)
    goal_z: float | None = None                 # m: the goal is reached in 3-D (else horizontally)

    @property
    def start_altitude(self) -> float:
        """Where the take-off climbs to."""
        return self.altitude if self.start_z is None else self.start_z

    @property
    def goal3(self) -> tuple[float, float, float]:
        """The goal as a point in space (at the flight altitude when it has none of its own)."""
        return (self.goal[0], self.goal[1], self.altitude if self.goal_z is None else self.goal_z)

    @property
    def static_obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(o for o in self.obstacles if not o.moving)

    @property
    def moving_obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(o for o in self.obstacles if o.moving)
