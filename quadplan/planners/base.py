"""The one planner interface every planner implements, and what it sees.

A planner never reads the scenario file: the episode loop hands it an `Observation` read from the
MuJoCo model and data at every planner tick, and it answers with a `Setpoint` in the horizontal plane
(the altitude is held by the controller).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from quadplan.planners.params import Param
from quadplan.worlds.geometry import bounding_radius, footprint_distance

SPEED = Param("speed", float, 1.0, "cruise speed, m/s", minimum=0.0, exclusive_minimum=True, maximum=5.0)


@dataclass(frozen=True)
class ObstacleState:
    """One obstacle as observed now."""

    name: str
    shape: str                      # "cylinder" | "box"
    position: np.ndarray            # (2,) m, footprint centre now
    velocity: np.ndarray            # (2,) m/s
    radius: float = 0.0             # cylinder radius, m (0 for boxes)
    half_size: tuple[float, float] = (0.0, 0.0)  # box half side lengths, m (0 for cylinders)
    yaw: float = 0.0                # box yaw, rad
    height: float = 3.0
    moving: bool = False

    def distance(self, points, position=None) -> np.ndarray:
        """Signed distance from points (..., 2) to the footprint surface (at `position` if given)."""
        centre = self.position if position is None else position
        return footprint_distance(points, self.shape, centre, self.radius, self.half_size, self.yaw)

    @property
    def bounding_radius(self) -> float:
        return bounding_radius(self.shape, self.radius, self.half_size)


@dataclass(frozen=True)
class Observation:
    """Ego state and world as read from the simulation at one planner tick."""

    time: float                     # s of sim time
    position: np.ndarray            # (3,) m
    velocity: np.ndarray            # (3,) m/s
    yaw: float                      # rad
    goal: np.ndarray                # (2,) m
    goal_tolerance: float           # m
    arena: tuple[float, float]      # (size_x, size_y), m
    altitude: float                 # m
    quad_radius: float              # m, horizontal radius of the quad's collision shape
    obstacles: tuple[ObstacleState, ...] = ()

    @property
    def xy(self) -> np.ndarray:
        return self.position[:2]

    @property
    def static_obstacles(self) -> tuple[ObstacleState, ...]:
        return tuple(o for o in self.obstacles if not o.moving)

    @property
    def moving_obstacles(self) -> tuple[ObstacleState, ...]:
        return tuple(o for o in self.obstacles if o.moving)


@dataclass(frozen=True)
class Setpoint:
    """A horizontal command: fly to `position`, or fly at `velocity` (exactly one is set)."""

    position: tuple[float, float] | None = None
    velocity: tuple[float, float] | None = None

    def __post_init__(self):
        if (self.position is None) == (self.velocity is None):
            raise ValueError("a Setpoint has exactly one of position and velocity")

    @classmethod
    def heading(cls, theta: float, speed: float) -> Setpoint:
        """Fly along heading `theta` (rad, 0 = +x, counter-clockwise) at `speed` m/s."""
        return cls(velocity=(speed * math.cos(theta), speed * math.sin(theta)))


class PlannerStuck(Exception):
    """Raised by a planner that detects it cannot progress (local minimum, oscillation).

    The episode ends with status `stuck` and this message; it is never hidden by the planner."""


class Planner(ABC):
    """Base class. Subclasses set `name` and `description` and implement `plan`.

    A planner made from a spec by `make_planner` also has `label` (the normalised spec) and
    `spec_params` (its non-default parameters).

    Life cycle per episode: `reset(obs)` once before take-off (after the climb the first `plan`
    follows), then `plan(obs)` at the planner rate. `debug()` returns what the recorder may show
    (neighbour values, chosen heading, current path, ...), never used for control.
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    params: ClassVar[tuple[Param, ...]] = (SPEED,)
    """The constructor's keyword parameters, declared once (see `quadplan.planners.params`); a subclass
    with other parameters declares them all (usually `Parent.params + (...)`)."""

    def __init__(self, speed: float = 1.0):
        if not speed > 0:
            raise ValueError("speed must be > 0")
        self.speed = float(speed)

    def reset(self, obs: Observation) -> None:  # noqa: B027 - optional hook
        """Called once per episode before take-off with the first observation."""

    @abstractmethod
    def plan(self, obs: Observation) -> Setpoint:
        """One planner tick."""

    def debug(self) -> dict:
        return {}
