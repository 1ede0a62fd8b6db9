"""Obstacle motion as a pure function of simulated time (SPEC §1, `[obstacles.motion]`).

A moving obstacle's footprint centre is a deterministic function of time, so the world can drive it as
a mocap body, planners and metrics can ask where it is (or will be), and nothing needs to be stepped.

- `waypoints`: from the obstacle's `position` through `points` in order at constant `speed`.
  `once` halts at the last point; `loop` flies back from the last point to `position` and repeats;
  `pingpong` reverses at each end.
- `circle`: about `center` with radius |position - center|, linear speed |speed|, counter-clockwise
  for speed > 0, starting at the angle of `position`.
- Before `start_time` the obstacle rests at `position`.

Velocities are the exact time derivative (0 while resting or halted); at a corner, a turn-around or
`start_time` itself they are the right derivative (the motion about to happen). Every function takes a
float or an array of times of any shape and returns shape `t.shape + (2,)`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Motion:
    """How a moving obstacle's centre moves; see quadplan.worlds.motion for the exact rules."""

    kind: str                                   # "waypoints" | "circle"
    speed: float                                # m/s; circle: signed, + = counter-clockwise
    points: tuple[tuple[float, float], ...] = ()  # waypoints, visited in order from the obstacle's position
    mode: str = "once"                          # "once" | "loop" | "pingpong" (waypoints)
    center: tuple[float, float] | None = None   # circle
    start_time: float = 0.0                     # s: rests at its position until then


@functools.lru_cache(maxsize=1024)
def _polyline(motion: Motion, origin: tuple[float, float]):
    """Vertices, unit directions and cumulative lengths of the waypoint path, zero-length legs dropped.

    For `loop` the closing leg back to the origin is part of the path."""
    pts = [origin, *motion.points]
    if motion.mode == "loop":
        pts.append(origin)
    vertices = [np.asarray(pts[0], dtype=float)]
    for p in pts[1:]:
        p = np.asarray(p, dtype=float)
        if np.hypot(*(p - vertices[-1])) > 0.0:
            vertices.append(p)
    v = np.array(vertices)
    legs = np.diff(v, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    units = legs / lengths[:, None] if len(lengths) else np.zeros((0, 2))
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    for a in (v, units, cum):
        a.setflags(write=False)
    return v, units, cum


def waypoint_path(motion: Motion, origin) -> np.ndarray:
    """The polyline (M, 2) the centre of a `waypoints` obstacle follows, closing leg included for `loop`."""
    return _polyline(motion, _key(origin))[0]


def _key(origin) -> tuple[float, float]:
    return (float(origin[0]), float(origin[1]))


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
        pos = np.broadcast_to(v[0], tau.shape + (2,)).copy()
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


def motion_position(motion: Motion, origin, t) -> np.ndarray:
    """Centre of the footprint at time(s) `t` for an obstacle whose centre at t = 0 is `origin`."""
    if motion.kind == "circle":
        c, r, phi, _ = _circle_angle(motion, origin, t)
        return c + r * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    return _waypoint_state(motion, origin, t)[0]


def motion_velocity(motion: Motion, origin, t) -> np.ndarray:
    """Time derivative of `motion_position` (m/s)."""
    if motion.kind == "circle":
        _, _, phi, started = _circle_angle(motion, origin, t)
        tangent = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
        return (motion.speed * started)[..., None] * tangent
    return motion.speed * _waypoint_state(motion, origin, t)[1]


def min_center_distance(motion: Motion, origin, point):
    """Smallest distance from `point` (2,) or points (P, 2) to the obstacle's centre over all t >= 0.

    Exact over an unbounded horizon (every point of the path is visited eventually), hence a safe
    lower bound over any finite episode. A float for one point, an array (P,) for several."""
    p = np.asarray(point, dtype=float)
    q = p.reshape(-1, 2)
    if motion.kind == "circle":
        c = np.asarray(motion.center, dtype=float)
        r = math.hypot(origin[0] - c[0], origin[1] - c[1])
        d = np.abs(np.hypot(q[:, 0] - c[0], q[:, 1] - c[1]) - r)
    else:
        v = waypoint_path(motion, origin)
        if len(v) == 1:
            d = np.hypot(q[:, 0] - v[0, 0], q[:, 1] - v[0, 1])
        else:
            a, ab = v[:-1], np.diff(v, axis=0)
            w = q[:, None, :] - a                                    # (P, legs, 2)
            u = np.minimum(np.maximum(np.einsum("pij,ij->pi", w, ab) / np.einsum("ij,ij->i", ab, ab), 0.0),
                           1.0)
            off = w - u[..., None] * ab
            d = np.hypot(off[..., 0], off[..., 1]).min(axis=1)
    return float(d[0]) if p.ndim == 1 else d
