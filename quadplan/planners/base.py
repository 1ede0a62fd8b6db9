"""The one planner interface every planner implements, and what it sees.

A planner never reads the scenario file: the episode loop hands it an `Observation` read from the
MuJoCo model and data at every planner tick, and it answers with a `Setpoint`: in the horizontal plane
(the altitude is held by the controller) or, in 3-D, with a height or a climb rate.

`Planner.dims` says which: a 2-D planner (`dims = 2`, every planner of the paper and its baselines)
flying a 3-D world is shown `planar_view(obs)`: only the obstacles that intersect its altitude band
(the flight altitude ± the quad's vertical half-extent + BAND_MARGIN), each as the footprint it has
there, so a beam above the band does not exist for it and a ball is the disc it cuts in the band.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from quadplan.planners.params import Param
from quadplan.worlds.geometry import bounding_radius, footprint_distance

if TYPE_CHECKING:
    from quadplan.perception.occupancy import Occupancy

SPEED = Param("speed", float, 1.0, "cruise speed, m/s", minimum=0.0, exclusive_minimum=True, maximum=5.0)
BAND_MARGIN = 0.1   # m: a 2-D planner's altitude band reaches this far beyond the quad's vertical extent


@dataclass(frozen=True)
class ObstacleState:
    """One obstacle as observed now: its footprint in the plane, and its vertical extent."""

    name: str
    shape: str                      # "cylinder" | "box" | "sphere"
    position: np.ndarray            # (2,) m, centre (x, y) now
    velocity: np.ndarray            # (2,) m/s
    radius: float = 0.0             # cylinder or sphere radius, m (0 for boxes)
    half_size: tuple[float, float] = (0.0, 0.0)  # box half side lengths, m (0 for cylinders)
    yaw: float = 0.0                # box yaw, rad
    height: float = 3.0             # m, full vertical extent (a sphere: 2 radius)
    moving: bool = False
    z: float | None = None          # m, the body's vertical centre now (None given: standing on the floor)
    vz: float = 0.0                 # m/s, vertical velocity

    def __post_init__(self):
        if self.z is None:
            object.__setattr__(self, "z", self.height / 2.0)

    @property
    def bottom(self) -> float:
        return self.z - self.height / 2.0

    @property
    def top(self) -> float:
        return self.z + self.height / 2.0

    def distance(self, points, position=None) -> np.ndarray:
        """Signed distance from points (..., 2) to the footprint surface (at `position` if given)."""
        centre = self.position if position is None else position
        return footprint_distance(points, self.shape, centre, self.radius, self.half_size, self.yaw)

    @property
    def bounding_radius(self) -> float:
        return bounding_radius(self.shape, self.radius, self.half_size)


@dataclass(frozen=True)
class Observation:
    """Ego state and world as read from the simulation at one planner tick.

    Under a perception condition (`sensing.source = depth | lidar`, SPEC §8) `obstacles` is what
    perception produced (the map's static part as boxes, the tracked movers as moving cylinders or
    spheres), `points` the last scan's returns and `occupancy` a read-only view of the voxel map;
    under `oracle` both stay None."""

    time: float                     # s of sim time
    position: np.ndarray            # (3,) m
    velocity: np.ndarray            # (3,) m/s
    yaw: float                      # rad
    goal: np.ndarray                # (2,) m
    goal_tolerance: float           # m
    arena: tuple[float, float]      # (size_x, size_y), m
    altitude: float                 # m, where a 2-D setpoint holds the quad
    quad_radius: float              # m, horizontal radius of the quad's collision shape
    obstacles: tuple[ObstacleState, ...] = ()
    goal_z: float | None = None     # m: a goal reached in 3-D has an altitude
    arena_height: float | None = None   # m: a 3-D arena's height (None: no top)
    ceiling: bool = False           # the arena's top is solid
    quad_half_height: float = 0.04  # m, vertical semi-axis of the quad's collision shape
    dims: int = 2                   # the world's: 3 for a world of SPEC §7 (a 2-D world is flown in its plane)
    points: np.ndarray | None = None        # (N, 3) m, world frame: the last scan's returns (perception only)
    occupancy: Occupancy | None = None      # read-only log-odds voxel map (origin, resolution, array)

    @property
    def goal3(self) -> np.ndarray:
        """The goal in space (at the flight altitude when it has none of its own)."""
        return np.array([self.goal[0], self.goal[1], self.altitude if self.goal_z is None else self.goal_z])

    @property
    def xy(self) -> np.ndarray:
        return self.position[:2]

    @property
    def static_obstacles(self) -> tuple[ObstacleState, ...]:
        return tuple(o for o in self.obstacles if not o.moving)

    @property
    def moving_obstacles(self) -> tuple[ObstacleState, ...]:
        return tuple(o for o in self.obstacles if o.moving)


@dataclass(frozen=True, init=False)
class Setpoint:
    """A command: fly to `position`, or fly at `velocity`, or follow a trajectory (`Setpoint.trajectory`:
    the position now with its velocity and acceleration as feed-forward). Two entries are horizontal
    (the altitude is held); three are 3-D: a position with its height, a velocity with its climb rate
    (the controller limits the climb to its v_max_z, 1 m/s by default)."""

    position: tuple[float, ...] | None = None
    velocity: tuple[float, ...] | None = None
    acceleration: tuple[float, ...] | None = None

    def __init__(self, position: tuple[float, ...] | None = None, velocity: tuple[float, ...] | None = None,
                 acceleration: tuple[float, ...] | None = None):
        # Made every tick by every planner: the fields go into the instance's dict at once (a frozen
        # dataclass's own __init__ sets each through object.__setattr__), then the checks.
        d = self.__dict__
        d["position"], d["velocity"], d["acceleration"] = p, v, a = position, velocity, acceleration
        if p is None or v is None:          # the common case: checked in few steps
            if p is None and v is None:
                raise ValueError("a Setpoint has a position, a velocity or both (a trajectory)")
            if a is not None:
                raise ValueError("an acceleration belongs to a trajectory setpoint (position and velocity)")
            if len(p if v is None else v) not in (2, 3):
                raise ValueError(f"a Setpoint has 2 or 3 components, got {len(p if v is None else v)}")
            return
        given = [x for x in (p, v, a) if x is not None]
        if any(len(x) not in (2, 3) for x in given):
            raise ValueError(f"a Setpoint has 2 or 3 components, got {[len(x) for x in given]}")
        if len({len(x) for x in given}) > 1:
            raise ValueError("a trajectory setpoint's position, velocity and acceleration have one dimension")

    @property
    def is_trajectory(self) -> bool:
        return self.position is not None and self.velocity is not None

    @classmethod
    def trajectory(cls, position, velocity, acceleration=None) -> Setpoint:
        """Track `position` with `velocity` (and `acceleration`) as feed-forward: a point of a smooth
        trajectory, e.g. a minimum-snap polynomial evaluated at the tick."""
        return cls(position=tuple(position), velocity=tuple(velocity),
                   acceleration=None if acceleration is None else tuple(acceleration))

    @classmethod
    def heading(cls, theta: float, speed: float, climb: float = 0.0) -> Setpoint:
        """Fly along heading `theta` (rad, 0 = +x, counter-clockwise) at `speed` m/s; with `climb`
        (m/s, + up) climb meanwhile (0: hold the altitude)."""
        v = (speed * math.cos(theta), speed * math.sin(theta))
        return cls(velocity=v if climb == 0.0 else (*v, climb))


def planar_view(obs: Observation, margin: float = BAND_MARGIN) -> Observation:
    """What a 2-D planner sees of a 3-D world: the obstacles that intersect its altitude band
    [altitude - h, altitude + h], h = the quad's vertical half-extent + `margin`, each as its footprint
    in the band (a ball as the disc of its widest section within the band, as a cylinder); the goal
    and everything else as they are."""
    lo, hi = obs.altitude - obs.quad_half_height - margin, obs.altitude + obs.quad_half_height + margin
    seen = []
    for o in obs.obstacles:
        if o.top < lo or o.bottom > hi:
            continue
        if o.shape == "sphere":
            gap = max(lo - o.z, o.z - hi, 0.0)      # from the centre to the band, vertically
            o = replace(o, shape="cylinder", radius=math.sqrt(max(o.radius * o.radius - gap * gap, 0.0)))
        seen.append(o)
    return replace(obs, obstacles=tuple(seen))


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
    dims: ClassVar[int] = 2
    """2: plans in the horizontal plane at the flight altitude (shown `planar_view` in a 3-D world);
    3: plans in space (shown every obstacle, answers with 3-D setpoints)."""
    params: ClassVar[tuple[Param, ...]] = (SPEED,)
    """The constructor's keyword parameters, declared once (see `quadplan.planners.params`); a subclass
    with other parameters declares them all (usually `Parent.params + (...)`)."""

    def __init__(self, speed: float = 1.0):
        if not speed > 0:
            raise ValueError("speed must be > 0")
        self.speed = float(speed)

    def reset(self, obs: Observation) -> None:  # noqa: B027 - optional hook
        """Called once per episode before take-off with the first observation."""

    def seed(self, seed: int) -> None:  # noqa: B027 - optional hook
        """Called once per episode before `reset` with the episode's seed: a planner that samples draws
        from its own Generator seeded with it, so the same episode gives the same record."""

    @abstractmethod
    def plan(self, obs: Observation) -> Setpoint:
        """One planner tick."""

    def debug(self) -> dict:
        return {}
