"""Obstacle motion as a pure function of simulated time (SPEC §1, `[obstacles.motion]`).

A moving obstacle's footprint centre is a deterministic function of time, so the world can drive it as
a mocap body, planners and metrics can ask where it is (or will be), and nothing needs to be stepped.

- `waypoints`: from the obstacle's `position` through `points` in order at constant `speed`.
  `once` halts at the last point; `loop` flies back from the last point to `position` and repeats;
  `pingpong` reverses at each end.
- `circle`: about `center` with radius |position - center|, linear speed |speed|, counter-clockwise
  for speed > 0, starting at the angle of `position`.
- `ballistic` (3-D worlds): thrown from `position` at `start_time` with `velocity` (vx, vy, vz) under
  `gravity` (m/s^2, downwards), at rest where its body touches the floor (its centre at `rest_z`, half
  its vertical extent): z(tau) = z0 + vz tau - g tau^2 / 2 until tau_land, then still.
- Before `start_time` the obstacle rests at `position`.

Waypoints are (x, y) or, in 3-D worlds, (x, y, z): a 3-D path is flown at `speed` along its 3-D legs. The
functions work in the dimension of `origin`: an (x, y) origin gives (x, y) answers (a planar motion),
an (x, y, z) origin (x, y, z) answers, a 2-entry waypoint keeping the origin's z. A planar path flown
in 3-D gives bit-identical x and y (hypot(a, 0) is |a|), so a 2-D world's movers are where they were.

Velocities are the exact time derivative (0 while resting or halted); at a corner, a turn-around or
`start_time` itself they are the right derivative (the motion about to happen). Every function takes a
float or an array of times of any shape and returns shape `t.shape + (len(origin),)`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81   # m/s^2, a ballistic motion's default


@dataclass(frozen=True)
class Motion:
    """How a moving obstacle's centre moves; see quadplan.worlds.motion for the exact rules."""

    kind: str                                   # "waypoints" | "circle" | "ballistic"
    speed: float = 0.0                          # m/s; circle: signed, + = counter-clockwise; ballistic: unused
    points: tuple[tuple[float, ...], ...] = ()  # waypoints (x, y) or (x, y, z), in order from the position
    mode: str = "once"                          # "once" | "loop" | "pingpong" (waypoints)
    center: tuple[float, float] | None = None   # circle
    start_time: float = 0.0                     # s: rests at its position until then
    velocity: tuple[float, float, float] | None = None   # ballistic: m/s at start_time
    gravity: float = GRAVITY                    # ballistic: m/s^2

    @property
    def planar(self) -> bool:
        """Whether the centre stays at its height: a circle, or waypoints given as (x, y) only."""
        return self.kind == "circle" or (self.kind == "waypoints" and all(len(p) == 2 for p in self.points))


@functools.lru_cache(maxsize=1024)
def _polyline(motion: Motion, origin: tuple[float, float]):
    """Vertices, unit directions and cumulative lengths of the waypoint path, zero-length legs dropped.

    For `loop` the closing leg back to the origin is part of the path."""
    pts = [origin, *(tuple(p[:len(origin)]) + tuple(origin[len(p):]) for p in motion.points)]
    if motion.mode == "loop":
        pts.append(origin)
    vertices = [np.asarray(pts[0], dtype=float)]
    for p in pts[1:]:
        p = np.asarray(p, dtype=float)
        if _norm(p - vertices[-1]) > 0.0:
            vertices.append(p)
    v = np.array(vertices)
    legs = np.diff(v, axis=0)
    lengths = _norm(legs.T)
    units = legs / lengths[:, None] if len(lengths) else np.zeros((0, len(origin)))
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    for a in (v, units, cum):
        a.setflags(write=False)
    return v, units, cum


def _norm(d) -> np.ndarray:
    """Euclidean length over the first axis (2 or 3 components); in 2-D exactly np.hypot's."""
    n = np.hypot(d[0], d[1])
    return np.hypot(n, d[2]) if len(d) == 3 else n


def waypoint_path(motion: Motion, origin) -> np.ndarray:
    """The polyline (M, len(origin)) the centre of a `waypoints` obstacle follows, closing leg included
    for `loop`."""
    return _polyline(motion, _key(origin))[0]


def _key(origin) -> tuple[float, ...]:
    return tuple(float(c) for c in origin)


def _elapsed(motion: Motion, t) -> tuple[np.ndarray, np.ndarray]:
    """Time since the motion started (0 before) and whether it has started."""
    t = np.asarray(t, dtype=float)
    return np.maximum(t - motion.start_time, 0.0), t >= motion.start_time


def _waypoint_state(motion: Motion, origin, t):
    """Position, unit direction of travel (zero when not moving) for a `waypoints` motion."""
    v, units, cum = _polyline(motion, _key(origin))
    tau, started = _elapsed(motion, t)
    total = cum[-1]
    if total == 0.0:  # validation forbids it; a resting obstacle is the only sensible reading
        pos = np.broadcast_to(v[0], tau.shape + (len(v[0]),)).copy()
        return pos, np.zeros_like(pos)
    s = motion.speed * tau
    sign = np.ones_like(s)
    moving = started.copy()
    if motion.mode == "once":
        moving &= s < total
        s = np.minimum(s, total)
    elif motion.mode == "loop":
        s = np.mod(s, total)
    else:  # pingpong: one period is there and back
        s = np.mod(s, 2.0 * total)
        back = s >= total
        s = np.where(back, 2.0 * total - s, s)
        sign = np.where(back, -1.0, 1.0)
    # Leg index; on the way back a vertex belongs to the leg before it (right derivative).
    k = np.where(sign > 0, np.searchsorted(cum, s, side="right"), np.searchsorted(cum, s, side="left")) - 1
    k = np.clip(k, 0, len(units) - 1)
    pos = v[k] + (s - cum[k])[..., None] * units[k]
    direction = units[k] * (sign * moving)[..., None]
    return pos, direction


def _circle_angle(motion: Motion, origin, t):
    c = np.asarray(motion.center, dtype=float)
    r = math.hypot(origin[0] - c[0], origin[1] - c[1])
    phase0 = math.atan2(origin[1] - c[1], origin[0] - c[0])
    tau, started = _elapsed(motion, t)
    return c, r, phase0 + (motion.speed / r) * tau, started


def landing_time(motion: Motion, origin, rest_z: float) -> float:
    """A ballistic motion's flight time from `start_time` until its centre is down at `rest_z`."""
    vz, g, drop = motion.velocity[2], motion.gravity, float(origin[2]) - rest_z
    return (vz + math.sqrt(max(vz * vz + 2.0 * g * drop, 0.0))) / g


def _ballistic_state(motion: Motion, origin, t, rest_z: float):
    """Position and velocity of a thrown obstacle (3-D origin)."""
    tau, _ = _elapsed(motion, t)
    tau = np.minimum(tau, landing_time(motion, origin, rest_z))
    v0 = np.asarray(motion.velocity, dtype=float)
    flying = (np.asarray(t, dtype=float) >= motion.start_time) & (tau < landing_time(motion, origin, rest_z))
    pos = np.asarray(origin, dtype=float) + tau[..., None] * v0
    pos[..., 2] -= 0.5 * motion.gravity * tau * tau
    vel = np.where(flying[..., None], v0, 0.0)
    vel[..., 2] -= np.where(flying, motion.gravity * tau, 0.0)
    if np.ndim(tau) == 0:
        return pos, vel
    pos[..., 2] = np.maximum(pos[..., 2], rest_z)   # the landing instant, exact
    return pos, vel


def _planar_circle(motion: Motion, origin, xy: np.ndarray) -> np.ndarray:
    """A circle's (x, y) answers with the origin's z appended for a 3-D origin."""
    if len(origin) == 2:
        return xy
    return np.concatenate([xy, np.full(xy.shape[:-1] + (1,), float(origin[2]))], axis=-1)


def motion_position(motion: Motion, origin, t, rest_z: float = 0.0) -> np.ndarray:
    """Centre at time(s) `t` for an obstacle whose centre at t = 0 is `origin` ((x, y) or (x, y, z));
    `rest_z`: where a ballistic obstacle's centre comes to rest (half its vertical extent)."""
    if motion.kind == "circle":
        c, r, phi, _ = _circle_angle(motion, origin, t)
        return _planar_circle(motion, origin, c + r * np.stack([np.cos(phi), np.sin(phi)], axis=-1))
    if motion.kind == "ballistic":
        pos = _ballistic_state(motion, origin, t, rest_z)[0]
        return pos if len(origin) == 3 else pos[..., :2]
    return _waypoint_state(motion, origin, t)[0]


def motion_velocity(motion: Motion, origin, t, rest_z: float = 0.0) -> np.ndarray:
    """Time derivative of `motion_position` (m/s)."""
    if motion.kind == "circle":
        _, _, phi, started = _circle_angle(motion, origin, t)
        tangent = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
        return _planar_circle(motion, (0.0,) * len(origin), (motion.speed * started)[..., None] * tangent)
    if motion.kind == "ballistic":
        vel = _ballistic_state(motion, origin, t, rest_z)[1]
        return vel if len(origin) == 3 else vel[..., :2]
    return motion.speed * _waypoint_state(motion, origin, t)[1]


def min_center_distance(motion: Motion, origin, point, rest_z: float = 0.0):
    """Smallest horizontal distance from `point` (2,) or points (P, 2) to the obstacle's centre over all
    t >= 0.

    Exact over an unbounded horizon (every point of the path is visited eventually), hence a safe
    lower bound over any finite episode. A float for one point, an array (P,) for several. A 3-D path
    counts by its horizontal shadow; a ballistic one (3-D `origin`, `rest_z` as for `motion_position`)
    by the segment from its origin to where it lands."""
    p = np.asarray(point, dtype=float)
    q = p.reshape(-1, 2)
    if motion.kind == "circle":
        c = np.asarray(motion.center, dtype=float)
        r = math.hypot(origin[0] - c[0], origin[1] - c[1])
        d = np.abs(np.hypot(q[:, 0] - c[0], q[:, 1] - c[1]) - r)
    else:
        if motion.kind == "ballistic":
            land = motion_position(motion, origin, motion.start_time + landing_time(motion, origin, rest_z), rest_z)
            v = np.array([origin[:2], land[:2]], dtype=float)
        else:
            v = waypoint_path(motion, origin)[:, :2]
        legs = np.diff(v, axis=0)
        keep = np.hypot(legs[:, 0], legs[:, 1]) > 0.0   # a 3-D path may stand still in its shadow
        if not keep.any():
            d = np.hypot(q[:, 0] - v[0, 0], q[:, 1] - v[0, 1])
        else:
            a, ab = v[:-1][keep], legs[keep]
            w = q[:, None, :] - a                                    # (P, legs, 2)
            u = np.minimum(np.maximum(np.einsum("pij,ij->pi", w, ab) / np.einsum("ij,ij->i", ab, ab), 0.0),
                           1.0)
            off = w - u[..., None] * ab
            d = np.hypot(off[..., 0], off[..., 1]).min(axis=1)
    return float(d[0]) if p.ndim == 1 else d
