"""The one path follower every path-producing planner uses: a carrot on the path (pure pursuit).

Reference: R. C. Coulter, "Implementation of the Pure Pursuit Path Tracking Algorithm",
CMU-RI-TR-92-01, 1992 — here for a holonomic vehicle, so the command is simply the heading towards
the carrot rather than a curvature.

The follower projects the robot onto the path (never moving backwards along it, and looking only
2 x lookahead ahead, so a path that doubles back is not short-cut), places the carrot `lookahead`
metres further along the path (default 0.6 m) and commands the heading towards it at cruise speed.
Within `slow_distance` of the path's end (default 1.0 m, measured along the path) the speed ramps down
linearly, to no less than `min_speed_fraction` of cruise (default 0.25) so the goal is still reached
in finite time.

The projection and the look-ahead point are kernels (quadplan.kernels.local: `follow`, `follow_point`).
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import local
from quadplan.planners.base import Setpoint
from quadplan.planners.packing import floats


class PathFollower:
    def __init__(self, lookahead: float = 0.6, slow_distance: float = 1.0, min_speed_fraction: float = 0.25):
        if not lookahead > 0 or slow_distance < 0 or not 0 < min_speed_fraction <= 1:
            raise ValueError("need lookahead > 0, slow_distance >= 0, 0 < min_speed_fraction <= 1")
        self.lookahead = float(lookahead)
        self.slow_distance = float(slow_distance)
        self.min_speed_fraction = float(min_speed_fraction)
        self.set_path(None)

    def set_path(self, path) -> None:
        """A new path, (N, 2) waypoints with N >= 1 (None: no path); progress starts at its beginning."""
        if path is None:
            self.path = None
            return
        path = np.ascontiguousarray(np.asarray(path, dtype=float).reshape(-1, 2))
        if len(path) == 0:
            raise ValueError("a path needs at least one waypoint")
        if len(path) == 1:
            path = np.vstack([path, path])
        self.path = path
        self._arc = np.empty(len(path))                       # arc length at each waypoint
        local.arc_lengths(path, self._arc)
        self._end = float(self._arc[-1])
        self.segment = 0                                      # index of the segment the robot is on
        self.progress = 0.0                                   # arc length of the robot's projection
        self.carrot = path[0].copy()

    @property
    def length(self) -> float:
        return 0.0 if self.path is None else self._end

    def point_at(self, s: float) -> np.ndarray:
        """The point at arc length s along the path (clipped to its ends)."""
        return np.array(local.follow_point(self.path, self._arc, float(s)))

    def distance_to_path(self, xy) -> float:
        """Distance from xy to the robot's current projection on the path."""
        px, py = local.follow_point(self.path, self._arc, self.progress)
        x, y = floats(xy)
        return float(np.hypot(x - px, y - py))

    def setpoint(self, xy, speed: float) -> Setpoint:
        """Heading towards the carrot at cruise `speed`, slowing down near the end of the path."""
        if self.path is None:
            raise ValueError("no path to follow")
        x, y = floats(xy)
        # The projection: the closest point at or ahead of the last one, looking only 2 x lookahead ahead
        # so that a path that later passes near the robot again (a detour round an obstacle) is not
        # short-cut through the obstacle; then the carrot lookahead further along.
        self.segment, self.progress, cx, cy = local.follow(self.path, self._arc, self.segment, self.progress,
                                                           self.lookahead, x, y)
        self.carrot = np.array((cx, cy))
        dx, dy = cx - x, cy - y
        remaining = self._end - self.progress
        if self.slow_distance > 0:
            speed *= min(1.0, max(self.min_speed_fraction, remaining / self.slow_distance))
        if math.hypot(dx, dy) < 1e-9:
            return Setpoint(velocity=(0.0, 0.0))
        return Setpoint.heading(math.atan2(dy, dx), speed)


class PathFollower3D:
    """The pure-pursuit follower in space: the same projection (never backwards, at most 2 x lookahead
    ahead), carrot and slow-down as `PathFollower`, on a 3-D polyline (kernels: `follow3d`,
    `follow_point3d`). The command is the 3-D velocity towards the carrot at cruise speed, scaled down as a
    whole when its climb would exceed `climb_max` (the controller's v_max_z), so the quad keeps to the path
    on a steep leg."""

    def __init__(self, lookahead: float = 0.6, slow_distance: float = 1.0, min_speed_fraction: float = 0.25,
                 climb_max: float = 1.0):
        self.lookahead, self.slow_distance = float(lookahead), float(slow_distance)
        self.min_speed_fraction, self.climb_max = float(min_speed_fraction), float(climb_max)
        self.set_path(None)

    def set_path(self, path) -> None:
        """(N, 3) waypoints (None: no path)."""
        if path is None:
            self.path = None
            return
        path = np.ascontiguousarray(np.asarray(path, dtype=float).reshape(-1, 3))
        if len(path) == 1:
            path = np.vstack([path, path])
        self.path = path
        self._legs = np.diff(path, axis=0)
        self._len = np.linalg.norm(self._legs, axis=1)
        self._arc = np.concatenate([[0.0], np.cumsum(self._len)])
        self.segment, self.progress = 0, 0.0

    def point_at(self, s: float) -> np.ndarray:
        return np.array(local.follow_point3d(self.path, self._legs, self._len, self._arc, float(s)))

    def setpoint(self, p, speed: float) -> Setpoint:
        if self.path is None:
            raise ValueError("no path to follow")
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        self.segment, self.progress, cx, cy, cz = local.follow3d(self.path, self._legs, self._len, self._arc,
                                                                 self.segment, self.progress, self.lookahead, x, y, z)
        remaining = self._arc[-1] - self.progress
        if self.slow_distance > 0:
            speed *= min(1.0, max(self.min_speed_fraction, remaining / self.slow_distance))
        dx, dy, dz = cx - x, cy - y, cz - z
        n = math.sqrt(dx * dx + dy * dy + dz * dz)
        if n < 1e-9:
            return Setpoint(velocity=(0.0, 0.0, 0.0))
        vx, vy, vz = dx / n * speed, dy / n * speed, dz / n * speed
        if abs(vz) > self.climb_max:
            scale = self.climb_max / abs(vz)
            vx, vy, vz = vx * scale, vy * scale, vz * scale
        return Setpoint(velocity=(float(vx), float(vy), float(vz)))
