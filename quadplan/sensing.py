"""What the planner senses under a condition (SPEC §6): the true observation turned into the planner's view.

`Sensor` is the one place where a condition's `sensing.*` and `noise.*` keys act. The episode loop
(quadplan/sim.py) reads the true `Observation` from MuJoCo at reset and at every planner tick and hands
it to `Sensor.reset_view` / `Sensor.tick_view`; the planner (and the observer) get what comes back.
Under a condition that changes nothing the planner observes (`Condition.senses_everything`, e.g.
`oracle`) the episode has no sensor at all, so the oracle path pays nothing per tick.

One capture, in this order, at the tick it is taken (the world as it is then):

1. Visibility, decided on the true state; an obstacle must pass every test that is on:
   - `sensing.range` R: the signed distance from the quad's centre to the obstacle's footprint (the
     obstacles are vertical prisms taller than the flight altitude, quadplan.geometry) is at most R.
   - `sensing.fov` F deg: some part of the obstacle's bounding circle lies within F/2 of the direction
     of flight (the true horizontal velocity's direction; the yaw below 0.05 m/s, hovering). An
     obstacle whose bounding circle holds the quad is always in view.
   - `sensing.occlusion`: a ray from the quad's centre reaches it. MuJoCo casts them (`mj_multiRay`,
     the quad's own body excluded, every geom group, static geoms included) toward a few points of
     the footprint at flight altitude (its centre; a cylinder's two points at 0.8 r across the line of
     sight; a box's four corners pulled 10 % toward its centre), and the obstacle is seen when some
     ray's first hit is its geom. Moving obstacles occlude too. The rays are cast in the kinematics
     MuJoCo computed at the start of the last physics step (2 ms old), so that sensing never touches
     the physics' state. Rays go only to obstacles that passed range and fov: the first round aims at
     every candidate's centre, a second round at the other points of those not yet seen.
2. Dropout: each visible obstacle is dropped with probability `noise.dropout`, independently per tick.
3. Noise: independent Gaussian noise of std `noise.position` on each observed obstacle's x and y
   (static obstacles too: a sensor does not know what moves) and `noise.velocity` on its velocity,
   `noise.ego_position` on each of the quad's three coordinates and `noise.ego_velocity` on each
   velocity component. Shapes, sizes, names and the `moving` flag are exact; so are time, goal and yaw.

Latency: captures go into a ring buffer at the planner rate and the planner is handed the one taken
exactly round(`noise.latency` × planner_rate) ticks earlier (the oldest one while fewer have been taken:
the first ticks all see the first capture). The reset observation (t = 0, before take-off) is a capture
of its own, never delayed.

Random streams: every draw comes from the episode seed, through children of
`numpy.random.SeedSequence(seed)` that nothing else uses (`SENSOR_STREAMS`): the gust keeps the episode's
`default_rng(seed)` to itself, so adding sensor noise changes no physics. Each capture draws a fixed
number of values (noise for every obstacle, visible or not; a dropout draw for every obstacle), so
turning one key on never reshuffles another key's draws.
"""

from __future__ import annotations

import math
from collections import deque

import mujoco
import numpy as np

from quadplan.conditions import Condition
from quadplan.planners.base import Observation, ObstacleState

SENSOR_STREAMS = {"noise": 0, "dropout": 1}
"""Index of each stream among `SeedSequence(seed).spawn(len(SENSOR_STREAMS))`."""
HOVER_SPEED = 0.05      # m/s: below it the direction of flight is the yaw
CYLINDER_SPREAD = 0.8   # the side points of a cylinder, as a fraction of its radius
BOX_SPREAD = 0.9        # a box's corner points, as a fraction of the way from its centre
RAY_HEIGHT = 0.9        # an obstacle lower than the flight altitude is aimed at this fraction of its height


def latency_ticks(latency: float, planner_rate: float) -> int:
    """How many ticks old the delivered observation is."""
    return int(round(latency * planner_rate))


class Sensor:
    """The planner's view of one episode's world under a condition (see the module docstring).

    `world` is the episode's `quadplan.world.World`; `obstacle_geoms` the geom id of each obstacle in
    the order of the true observation's `obstacles` (static first, then the movers)."""

    def __init__(self, condition: Condition, world, obstacle_geoms: list[int], planner_rate: float, seed: int):
        c = condition
        self.condition = c
        self.range = float(c["sensing.range"])
        self.half_fov = math.radians(float(c["sensing.fov"])) / 2.0
        self.occlusion = bool(c["sensing.occlusion"])
        self.sd_pos, self.sd_vel = float(c["noise.position"]), float(c["noise.velocity"])
        self.sd_ego_pos, self.sd_ego_vel = float(c["noise.ego_position"]), float(c["noise.ego_velocity"])
        self.dropout = float(c["noise.dropout"])
        self.latency = latency_ticks(float(c["noise.latency"]), planner_rate)
        self._limits_view = math.isfinite(self.range) or self.half_fov < math.pi or self.occlusion
        self._noisy = any(v > 0 for v in (self.sd_pos, self.sd_vel, self.sd_ego_pos, self.sd_ego_vel))
        streams = np.random.SeedSequence(seed).spawn(len(SENSOR_STREAMS))
        self._rng_noise = np.random.default_rng(streams[SENSOR_STREAMS["noise"]])
        self._rng_drop = np.random.default_rng(streams[SENSOR_STREAMS["dropout"]])
        self._buffer: deque[Observation] = deque(maxlen=self.latency + 1)
        self.last_capture: Observation | None = None      # the newest capture (before the latency)
        self.last_visible: list[bool] | None = None       # which true obstacles passed visibility
        self._model, self._data = world.model, world.data
        self._quad_body = int(world.quad_body)
        self._geoms = [int(g) for g in obstacle_geoms]
        self._rays = _RayBuffers(4 * len(self._geoms) + 1)

    # ---------------------------------------------------------------- the episode's calls
    def reset_view(self, truth: Observation) -> Observation:
        """The reset observation (t = 0): captured, never delayed; the tick buffer starts empty."""
        self._buffer.clear()
        return self.capture(truth)

    def tick_view(self, truth: Observation) -> Observation:
        """A planner tick: capture now, hand out the capture of `latency` ticks ago (or the oldest)."""
        self._buffer.append(self.capture(truth))
        return self._buffer[0]

    # ---------------------------------------------------------------- one capture
    def capture(self, truth: Observation) -> Observation:
        obstacles = truth.obstacles
        n = len(obstacles)
        visible = self.visible(truth) if self._limits_view else [True] * n
        if self.dropout > 0.0 and n:
            keep = (self._rng_drop.random(n) >= self.dropout).tolist()
            visible = [v and k for v, k in zip(visible, keep, strict=True)]
        self.last_visible = visible
        position, velocity = truth.position, truth.velocity
        if self._noisy:
            z = self._rng_noise.standard_normal(6 + 4 * n)
            position = position + self.sd_ego_pos * z[0:3]
            velocity = velocity + self.sd_ego_vel * z[3:6]
            dp = (self.sd_pos * z[6:6 + 2 * n]).reshape(n, 2)
            dv = (self.sd_vel * z[6 + 2 * n:]).reshape(n, 2)
            seen = tuple(_with(o, o.position + dp[i], o.velocity + dv[i])
                         for i, o in enumerate(obstacles) if visible[i])
        else:
            seen = tuple(o for o, v in zip(obstacles, visible, strict=True) if v)
        self.last_capture = obs = Observation(
            time=truth.time, position=position, velocity=velocity, yaw=truth.yaw, goal=truth.goal,
            goal_tolerance=truth.goal_tolerance, arena=truth.arena, altitude=truth.altitude,
            quad_radius=truth.quad_radius, obstacles=seen)
        return obs

    def visible(self, truth: Observation) -> list[bool]:
        """Range, field of view and line of sight, on the true state (module docstring, step 1)."""
        qx, qy = float(truth.position[0]), float(truth.position[1])
        out = []
        heading = None
        if self.half_fov < math.pi:
            vx, vy = float(truth.velocity[0]), float(truth.velocity[1])
            heading = math.atan2(vy, vx) if vx * vx + vy * vy >= HOVER_SPEED ** 2 else truth.yaw
        for o in truth.obstacles:
            ox, oy = float(o.position[0]), float(o.position[1])
            ok = True
            if self.range < math.inf:
                ok = _surface_distance(o, ox, oy, qx, qy) <= self.range
            if ok and heading is not None:
                dx, dy = ox - qx, oy - qy
                dist = math.sqrt(dx * dx + dy * dy)
                rb = o.bounding_radius
                if dist > rb:
                    off = abs((math.atan2(dy, dx) - heading + math.pi) % (2.0 * math.pi) - math.pi)
                    ok = off <= self.half_fov + math.asin(rb / dist)
            out.append(ok)
        if self.occlusion:
            candidates = [i for i, ok in enumerate(out) if ok]
            if candidates:
                seen = self._line_of_sight(truth, candidates)
                for i in candidates:
                    out[i] = i in seen
        return out

    def _line_of_sight(self, truth: Observation, candidates: list[int]) -> set[int]:
        """The candidates some ray from the quad's centre reaches first (MuJoCo's mj_multiRay)."""
        d = self._data
        origin = d.xpos[self._quad_body]          # the quad's centre in the last step's kinematics
        ox, oy, oz = float(origin[0]), float(origin[1]), float(origin[2])
        obstacles = truth.obstacles
        seen: set[int] = set()
        self._cast([(i, [_centre(obstacles[i])]) for i in candidates], ox, oy, oz, seen, obstacles)
        rest = [(i, _side_points(obstacles[i], ox, oy)) for i in candidates if i not in seen]
        if rest:
            self._cast(rest, ox, oy, oz, seen, obstacles)
        return seen

    def _cast(self, targets, ox, oy, oz, seen: set[int], obstacles) -> None:
        owners, vec = [], []
        for i, points in targets:
            h = obstacles[i].height
            tz = oz if oz < RAY_HEIGHT * h else RAY_HEIGHT * h
            for px, py in points:
                owners.append(i)
                vec += (px - ox, py - oy, tz - oz)
        nray = len(owners)
        rays = self._rays.ensure(nray)
        rays.vec[:3 * nray] = vec
        mujoco.mj_multiRay(self._model, self._data, rays.origin_of(ox, oy, oz), rays.vec[:3 * nray], None, True,
                           self._quad_body, rays.geomid[:nray], rays.dist[:nray], None, nray, mujoco.mjMAXVAL)
        hits = rays.geomid[:nray].tolist()
        geoms = self._geoms
        for k, i in enumerate(owners):
            if hits[k] == geoms[i]:
                seen.add(i)


class _RayBuffers:
    """Arrays mj_multiRay writes into, grown on demand."""

    def __init__(self, n: int):
        self.origin = np.zeros(3)
        self._alloc(max(n, 1))

    def _alloc(self, n: int) -> None:
        self.n = n
        self.vec = np.zeros(3 * n)
        self.geomid = np.zeros(n, dtype=np.int32)
        self.dist = np.zeros(n)

    def ensure(self, n: int) -> _RayBuffers:
        if n > self.n:
            self._alloc(n)
        return self

    def origin_of(self, x: float, y: float, z: float) -> np.ndarray:
        self.origin[0], self.origin[1], self.origin[2] = x, y, z
        return self.origin


def _surface_distance(o: ObstacleState, ox: float, oy: float, qx: float, qy: float) -> float:
    """Signed distance from (qx, qy) to the obstacle's footprint (quadplan.geometry, in scalars)."""
    dx, dy = qx - ox, qy - oy
    if o.shape == "cylinder":
        return math.sqrt(dx * dx + dy * dy) - o.radius
    c, s = math.cos(o.yaw), math.sin(o.yaw)
    lx = abs(c * dx + s * dy) - o.half_size[0]
    ly = abs(-s * dx + c * dy) - o.half_size[1]
    mx, my = max(lx, 0.0), max(ly, 0.0)
    return math.sqrt(mx * mx + my * my) + min(max(lx, ly), 0.0)


def _centre(o: ObstacleState) -> tuple[float, float]:
    return float(o.position[0]), float(o.position[1])


def _side_points(o: ObstacleState, qx: float, qy: float) -> list[tuple[float, float]]:
    """The footprint's points other than its centre that rays aim at."""
    cx, cy = _centre(o)
    if o.shape == "cylinder":
        dx, dy = cx - qx, cy - qy
        norm = math.sqrt(dx * dx + dy * dy) or 1.0
        px, py = -dy / norm * CYLINDER_SPREAD * o.radius, dx / norm * CYLINDER_SPREAD * o.radius
        return [(cx + px, cy + py), (cx - px, cy - py)]
    c, s = math.cos(o.yaw), math.sin(o.yaw)
    hx, hy = BOX_SPREAD * o.half_size[0], BOX_SPREAD * o.half_size[1]
    return [(cx + c * a - s * b, cy + s * a + c * b) for a, b in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]


def _with(o: ObstacleState, position: np.ndarray, velocity: np.ndarray) -> ObstacleState:
    """A copy of an obstacle's state at another position and velocity (frozen dataclass, no __init__)."""
    new = object.__new__(ObstacleState)
    d = new.__dict__
    d.update(o.__dict__)
    d["position"], d["velocity"] = position, velocity
    return new
