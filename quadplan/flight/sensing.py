"""What the planner senses under a condition (SPEC §6): the true observation turned into the planner's view.

`Sensor` is the one place where a condition's `sensing.*` and `noise.*` keys act. The episode loop
(quadplan/flight/sim.py) reads the true `Observation` from MuJoCo at reset and at every planner tick and hands
it to `Sensor.reset_view` / `Sensor.tick_view`; the planner (and the observer) get what comes back.
Under a condition that changes nothing the planner observes (`Condition.senses_everything`, e.g.
`oracle`) the episode has no sensor at all, so the oracle path pays nothing per tick.

One capture, in this order, at the tick it is taken (the world as it is then):

1. Visibility, decided on the true state; an obstacle must pass every test that is on:
   - `sensing.range` R: the signed distance from the quad's centre to the obstacle's footprint (the
     obstacles of a 2-D world are vertical prisms taller than the flight altitude,
     quadplan.worlds.geometry) is at most R.
   - `sensing.fov` F deg: some part of the obstacle's bounding circle lies within F/2 of the direction
     of flight (the true horizontal velocity's direction; the yaw below 0.05 m/s, hovering). An
     obstacle whose bounding circle holds the quad is always in view.
   - `sensing.occlusion`: a ray from the quad's centre reaches it. MuJoCo casts them (`mj_ray`,
     the quad's own body excluded, every geom group, static geoms included) toward a few points of
     the footprint at flight altitude (its centre; a cylinder's two points at 0.8 r across the line of
     sight; a box's four corners pulled 10 % toward its centre), and the obstacle is seen when some
     ray's first hit is its geom. Moving obstacles occlude too. The rays are cast in the kinematics
     MuJoCo computed at the start of the last physics step (2 ms old), so that sensing never touches
     the physics' state. Rays go only to obstacles that passed range and fov, one at a time, the centre
     first and the other points only until one reaches it (a call of mj_ray costs under 1 us here,
     mj_multiRay about 5 us however few its rays).
   - `sensing.vfov` V deg: some point of the obstacle has an elevation, seen from the quad's centre,
     within V/2 of the horizontal plane through it (|atan2(dz, horizontal distance)| <= V/2): one that
     spans the quad's height always; a prism above or below it by a gap g when atan2(g, the horizontal
     distance of its farthest footprint point) <= V/2; a ball when its centre's elevation less its
     angular radius asin(r / distance) is. 180 (the default) tests nothing.
   In a 3-D world (`scenario.dims == 3`) the obstacles are solids anywhere in the air, and two tests
   are in space: `sensing.range` is the signed distance from the quad's centre to the solid (a beam
   3 m overhead is 3 m away), and the occlusion rays are 3-D, aimed at the obstacle's own height: at
   its footprint's points at the quad's height clamped into the middle RAY_HEIGHT band of the
   obstacle's extent (its bottom and top 10 % left out), then at that band's top and bottom; a ball at
   its centre, then at 0.8 r across the line of sight sideways and in the vertical plane of sight.
2. Dropout: each visible obstacle is dropped with probability `noise.dropout`, independently per tick.
3. Noise: independent Gaussian noise of std `noise.position` on each observed obstacle's x and y
   (static obstacles too: a sensor does not know what moves) and `noise.velocity` on its velocity
   (in a 3-D world also on its vertical centre z and its vz),
   `noise.ego_position` on each of the quad's three coordinates and `noise.ego_velocity` on each
   velocity component. Shapes, sizes, names and the `moving` flag are exact; so are time, goal and yaw.

Latency: captures (every observed field, z and vz included) go into a ring buffer at the planner rate
and the planner is handed the one taken exactly round(`noise.latency` × planner_rate) ticks earlier (the
oldest one while fewer have been taken: the first ticks all see the first capture). The reset
observation (t = 0, before take-off) is a capture of its own, never delayed.

Perception (`sensing.source = depth | lidar`, SPEC §8): the capture's obstacles, points and occupancy come
from `quadplan.perception.pipeline.Perception` (the quad's own sensor, a voxel map and tracked movers)
instead of steps 1-3; the object-list keys (sensing.range/occlusion/fov/vfov, noise.position/velocity/
dropout) do not apply there and the condition refuses them. The ego noise and the latency act as above, on
top. `last_visible` then says which true obstacles some ray of the newest scan returned from.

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

from quadplan.common.frozen import evolve
from quadplan.flight.conditions import Condition
from quadplan.kernels import sense
from quadplan.planners import packing
from quadplan.planners.base import Observation, ObstacleState

SENSOR_STREAMS = {"noise": 0, "dropout": 1, "perception": 2}
"""Index of each stream among `SeedSequence(seed).spawn(len(SENSOR_STREAMS))`."""
HOVER_SPEED = 0.05      # m/s: below it the direction of flight is the yaw
CYLINDER_SPREAD = 0.8   # the side points of a cylinder, as a fraction of its radius
BOX_SPREAD = 0.9        # a box's corner points, as a fraction of the way from its centre
RAY_HEIGHT = 0.9        # 2-D: an obstacle lower than the flight altitude is aimed at this fraction of its height;
                        # 3-D: rays aim within this fraction of its extent, centred


def latency_ticks(latency: float, planner_rate: float) -> int:
    """How many ticks old the delivered observation is."""
    return int(round(latency * planner_rate))


class Sensor:
    """The planner's view of one episode's world under a condition (see the module docstring).

    `world` is the episode's `quadplan.worlds.world.World`; `obstacle_geoms` the geom id of each obstacle in
    the order of the true observation's `obstacles` (static first, then the movers)."""

    def __init__(self, condition: Condition, world, obstacle_geoms: list[int], planner_rate: float, seed: int):
        c = condition
        self.condition = c
        self.range = float(c["sensing.range"])
        self.half_fov = math.radians(float(c["sensing.fov"])) / 2.0
        self.occlusion = bool(c["sensing.occlusion"])
        self.half_vfov = math.radians(float(c["sensing.vfov"])) / 2.0
        self.dims = int(world.scenario.dims)    # 3: range, rays and noise in space (module docstring)
        self.sd_pos, self.sd_vel = float(c["noise.position"]), float(c["noise.velocity"])
        self.sd_ego_pos, self.sd_ego_vel = float(c["noise.ego_position"]), float(c["noise.ego_velocity"])
        self.dropout = float(c["noise.dropout"])
        self.latency = latency_ticks(float(c["noise.latency"]), planner_rate)
        self._limits_view = (math.isfinite(self.range) or self.half_fov < math.pi or self.occlusion
                             or self.half_vfov < math.pi / 2)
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
        self._origin, self._vec, self._hit = np.zeros(3), np.zeros(3), np.zeros(1, dtype=np.int32)
        self._static: tuple[np.ndarray, np.ndarray] | None = None
        self._normals = _Rows(lambda shape: self._rng_noise.standard_normal(shape) * self._scales(shape[1]))
        self._keep = _Rows(lambda shape: (self._rng_drop.random(shape) >= self.dropout).tolist())
        self._perception = None
        if c.source != "oracle":    # imported here: the object-list path never loads the perception package
            from quadplan.perception.pipeline import Perception

            self._perception = Perception(c, world, planner_rate, seed, snapshot=self.latency > 0)
            self._geom_ids = np.array(self._geoms, dtype=np.intp)
            self._returned = np.zeros(world.model.ngeom, dtype=bool)     # per geom: some return of the scan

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
        if self._perception is not None:
            return self._perceive(truth)
        obstacles = truth.obstacles
        n = len(obstacles)
        if self.dropout > 0.0 and n:
            keep = self._keep.row(n)
            visible = [v and k for v, k in zip(self.visible(truth), keep, strict=True)] if self._limits_view else keep
        else:
            visible = self.visible(truth) if self._limits_view else [True] * n
        self.last_visible = visible
        if not self._noisy:
            seen = tuple(o for o, v in zip(obstacles, visible, strict=True) if v)
            self.last_capture = obs = _observation(truth, truth.position, truth.velocity, seen)
            return obs
        # A row of 6 + 4 n scaled normals: ego position (3), ego velocity (3), then the obstacles'
        # positions (2 n) and velocities (2 n); in a 3-D world then their z (n) and vz (n).
        z = self._normals.row(6 + (6 if self.dims == 3 else 4) * n)
        self.last_capture = obs = self._noisy_view(truth, visible, z)
        return obs

    def _perceive(self, truth: Observation) -> Observation:
        """Perception's capture, with the ego noise on top (a row of 6 normals: position, velocity)."""
        obs = self._perception.capture(truth)
        scan = self._perception.last_scan
        # which obstacles' geoms the scan returned from: a mask over the geoms (np.isin sorted both, 50 us)
        returned = self._returned
        returned[:] = False
        returned[scan.geoms[scan.hit]] = True
        self.last_visible = returned[self._geom_ids].tolist()
        if self.sd_ego_pos > 0 or self.sd_ego_vel > 0:
            z = self._normals.row(6)
            obs = _observation(obs, _float64(truth.position) + z[:3], _float64(truth.velocity) + z[3:], obs.obstacles)
        self.last_capture = obs
        return obs

    def _noisy_view(self, truth: Observation, visible: list[bool], z: np.ndarray) -> Observation:
        """The truth plus the noise z (kernels.sense.noisy_states), as fresh arrays whose rows are handed out in
        copies of the observation and of its visible obstacles."""
        obstacles = truth.obstacles
        n = len(obstacles)
        if self._static is None:
            self._keep_static(obstacles)
        sp, sv = self._static
        positions, velocities = packing.states(obstacles[len(sp):])
        ego, pos, vel = np.empty((2, 3)), np.empty((n, 2)), np.empty((n, 2))
        sense.noisy_states(z, _float64(truth.position), _float64(truth.velocity), sp, sv, positions, velocities, ego,
                           pos, vel)
        if self.dims == 3:      # the vertical centre and velocity, from the row's last 2 n values
            up = z[6 + 4 * n:].reshape(2, n) + np.array([[o.z for o in obstacles], [o.vz for o in obstacles]])
            seen = tuple([_with(o, p, v, float(h), float(vh))
                          for o, p, v, h, vh, k in zip(obstacles, pos, vel, up[0], up[1], visible, strict=True) if k])
        else:
            seen = tuple([_with(o, p, v) for o, p, v, k in zip(obstacles, pos, vel, visible, strict=True) if k])
        return _observation(truth, ego[0], ego[1], seen)

    def _scales(self, width: int) -> np.ndarray:
        per = 6 if self.dims == 3 else 4
        n = (width - 6) // per
        return np.array([self.sd_ego_pos] * 3 + [self.sd_ego_vel] * 3 + [self.sd_pos] * (2 * n)
                        + [self.sd_vel] * (2 * n) + ([self.sd_pos] * n + [self.sd_vel] * n if per == 6 else []))

    def _keep_static(self, obstacles) -> None:
        k = sum(1 for o in obstacles if not o.moving)
        self._static = (np.array([o.position for o in obstacles[:k]], dtype=float).reshape(k, 2),
                        np.array([o.velocity for o in obstacles[:k]], dtype=float).reshape(k, 2))

    def visible(self, truth: Observation) -> list[bool]:
        """Range, fields of view and line of sight, on the true state (module docstring, step 1)."""
        p = truth.position
        qx, qy, qz = float(p[0]), float(p[1]), float(p[2])
        solid = self.dims == 3
        vertical = self.half_vfov < math.pi / 2
        out = []
        heading = None
        if self.half_fov < math.pi:
            vx, vy = float(truth.velocity[0]), float(truth.velocity[1])
            heading = math.atan2(vy, vx) if vx * vx + vy * vy >= HOVER_SPEED ** 2 else truth.yaw
        for o in truth.obstacles:
            ox, oy = float(o.position[0]), float(o.position[1])
            ok = True
            if self.range < math.inf:
                d = _solid_distance(o, ox, oy, qx, qy, qz) if solid else _surface_distance(o, ox, oy, qx, qy)
                ok = d <= self.range
            if ok and heading is not None:
                dx, dy = ox - qx, oy - qy
                dist = math.sqrt(dx * dx + dy * dy)
                rb = o.bounding_radius
                if dist > rb:
                    off = abs((math.atan2(dy, dx) - heading + math.pi) % (2.0 * math.pi) - math.pi)
                    ok = off <= self.half_fov + math.asin(rb / dist)
            if ok and vertical:
                ok = _elevation(o, ox, oy, qx, qy, qz) <= self.half_vfov
            out.append(ok)
        if self.occlusion:
            candidates = [i for i, ok in enumerate(out) if ok]
            if candidates:
                seen = self._line_of_sight(truth, candidates)
                for i in candidates:
                    out[i] = i in seen
        return out

    def _line_of_sight(self, truth: Observation, candidates: list[int]) -> set[int]:
        """The candidates some ray from the quad's centre reaches first (MuJoCo's mj_ray, one ray at a
        time: the centre first, the other points only while none has reached the obstacle)."""
        m, d, body = self._model, self._data, self._quad_body
        origin, vec, hit = self._origin, self._vec, self._hit
        origin[:] = d.xpos[body]                  # the quad's centre in the last step's kinematics
        ox, oy, oz = origin.tolist()
        obstacles, geoms = truth.obstacles, self._geoms
        seen: set[int] = set()
        if self.dims == 3:
            for i in candidates:
                o = obstacles[i]
                for px, py, pz in _aims(o, float(o.position[0]), float(o.position[1]), ox, oy, oz):
                    vec[0], vec[1], vec[2] = px - ox, py - oy, pz - oz
                    mujoco.mj_ray(m, d, origin, vec, None, True, body, hit)
                    if hit[0] == geoms[i]:
                        seen.add(i)
                        break
            return seen
        for i in candidates:
            o = obstacles[i]
            h = RAY_HEIGHT * o.height
            vec[2] = (oz if oz < h else h) - oz
            cx, cy = float(o.position[0]), float(o.position[1])
            for px, py in _points(o, cx, cy, ox, oy):
                vec[0], vec[1] = px - ox, py - oy
                mujoco.mj_ray(m, d, origin, vec, None, True, body, hit)
                if hit[0] == geoms[i]:
                    seen.add(i)
                    break
        return seen


def _surface_distance(o: ObstacleState, ox: float, oy: float, qx: float, qy: float) -> float:
    """Signed distance from (qx, qy) to the obstacle's footprint (quadplan.worlds.geometry, in scalars)."""
    dx, dy = qx - ox, qy - oy
    if o.shape == "cylinder":
        return math.sqrt(dx * dx + dy * dy) - o.radius
    c, s = math.cos(o.yaw), math.sin(o.yaw)
    lx = abs(c * dx + s * dy) - o.half_size[0]
    ly = abs(-s * dx + c * dy) - o.half_size[1]
    mx, my = max(lx, 0.0), max(ly, 0.0)
    return math.sqrt(mx * mx + my * my) + min(max(lx, ly), 0.0)


def _solid_distance(o: ObstacleState, ox: float, oy: float, qx: float, qy: float, qz: float) -> float:
    """Signed distance from (qx, qy, qz) to the obstacle's solid (quadplan.worlds.geometry.solid_distance,
    in scalars)."""
    dz = qz - o.z
    if o.shape == "sphere":
        dx, dy = qx - ox, qy - oy
        return math.sqrt(dx * dx + dy * dy + dz * dz) - o.radius
    across, up = _surface_distance(o, ox, oy, qx, qy), abs(dz) - o.height / 2.0
    return math.hypot(across, up) if across > 0.0 and up > 0.0 else max(across, up)


def _elevation(o: ObstacleState, ox: float, oy: float, qx: float, qy: float, qz: float) -> float:
    """The smallest |elevation| (rad) of a point of the obstacle seen from (qx, qy, qz): 0 when it spans the
    quad's height. A prism's is that of its farthest footprint point at its nearest height; a ball's is its
    centre's elevation less its angular radius."""
    dx, dy = ox - qx, oy - qy
    flat = math.sqrt(dx * dx + dy * dy)
    if o.shape == "sphere":
        dz = abs(o.z - qz)
        dist = math.hypot(flat, dz)
        return 0.0 if dist <= o.radius else max(math.atan2(dz, flat) - math.asin(o.radius / dist), 0.0)
    gap = max(o.bottom - qz, qz - o.top, 0.0)
    if gap == 0.0:
        return 0.0
    if o.shape == "cylinder":
        far = flat + o.radius
    else:
        far = max(math.hypot(px - qx, py - qy) for px, py in _corners(o, ox, oy, 1.0))
    return math.atan2(gap, far)


class _Rows:
    """Per-capture rows of random values drawn BLOCK rows at a time: the same values as one draw of a
    row per capture (a Generator fills an array in order), for a tenth of the calls. A block of another
    width starts afresh. `draw((rows, width))` makes a block; its rows are handed out in order."""

    BLOCK = 64

    def __init__(self, draw):
        self._draw, self._rows, self._width = draw, iter(()), None

    def row(self, width: int):
        if width == self._width and (r := next(self._rows, None)) is not None:
            return r
        self._width, self._rows = width, iter(self._draw((self.BLOCK, width)))
        return next(self._rows)


def _points(o: ObstacleState, cx: float, cy: float, qx: float, qy: float):
    """The footprint's points that rays aim at, the centre first (module docstring)."""
    yield cx, cy
    if o.shape == "cylinder":
        dx, dy = cx - qx, cy - qy
        k = CYLINDER_SPREAD * o.radius / (math.sqrt(dx * dx + dy * dy) or 1.0)
        yield cx - dy * k, cy + dx * k
        yield cx + dy * k, cy - dx * k
        return
    yield from _corners(o, cx, cy, BOX_SPREAD)


def _corners(o: ObstacleState, cx: float, cy: float, spread: float):
    """A box's four corners, pulled to `spread` of the way from its centre."""
    c, s = math.cos(o.yaw), math.sin(o.yaw)
    hx, hy = spread * o.half_size[0], spread * o.half_size[1]
    for a, b in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)):
        yield cx + c * a - s * b, cy + s * a + c * b


def _aims(o: ObstacleState, cx: float, cy: float, qx: float, qy: float, qz: float):
    """The points of a 3-D world's obstacle that rays aim at (module docstring), the likeliest first."""
    if o.shape == "sphere":     # the centre, then 0.8 r across the line of sight: sideways, then up and down
        yield cx, cy, o.z
        dx, dy, dz = cx - qx, cy - qy, o.z - qz
        flat = math.sqrt(dx * dx + dy * dy)
        side = (-dy / flat, dx / flat, 0.0) if flat > 0.0 else (1.0, 0.0, 0.0)
        dist = math.sqrt(flat * flat + dz * dz) or 1.0
        # The unit vector in the vertical plane of sight, square to it (horizontal, ahead, when seen from below).
        lift = (-dx * dz / (flat * dist), -dy * dz / (flat * dist), flat / dist) if flat > 0.0 else (0.0, 1.0, 0.0)
        k = CYLINDER_SPREAD * o.radius
        for u in (side, lift):
            yield cx + k * u[0], cy + k * u[1], o.z + k * u[2]
            yield cx - k * u[0], cy - k * u[1], o.z - k * u[2]
        return
    lo, hi = o.bottom + (1.0 - RAY_HEIGHT) * o.height, o.bottom + RAY_HEIGHT * o.height
    levels = dict.fromkeys((min(max(qz, lo), hi), hi, lo))     # the quad's own height within reach first
    for pz in levels:
        for px, py in _points(o, cx, cy, qx, qy):
            yield px, py, pz


def _float64(a) -> np.ndarray:
    """A float64 array of a (itself when it is one)."""
    return a if type(a) is np.ndarray and a.dtype.char == "d" else np.asarray(a, dtype=float)


def _observation(truth: Observation, position, velocity, obstacles) -> Observation:
    """A copy of the true observation with another ego state and obstacles."""
    return evolve(truth, position=position, velocity=velocity, obstacles=obstacles)


def _with(o: ObstacleState, position: np.ndarray, velocity: np.ndarray, z: float | None = None,
          vz: float | None = None) -> ObstacleState:
    """A copy of an obstacle's state at another position and velocity (and, given, z and vz)."""
    if z is None:
        return evolve(o, position=position, velocity=velocity)
    return evolve(o, position=position, velocity=velocity, z=z, vz=vz)
