"""A 3-D world from the side, for the report's side views: the vertical plane through the start and the
goal, distances along that line, and where each obstacle cuts the plane (a chord of a cylinder or box
over its vertical extent, a circle of a sphere).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class Route(NamedTuple):
    """The start-goal line in the horizontal plane: its origin (the start), unit direction and length."""

    origin: np.ndarray
    direction: np.ndarray
    length: float

    def along(self, xy) -> np.ndarray:
        """Distance along the line of the points' horizontal projections (..., 2 or 3), m."""
        return (np.asarray(xy, dtype=float)[..., :2] - self.origin) @ self.direction

    def across(self, xy) -> np.ndarray:
        """Signed horizontal distance of points from the line (left positive), m."""
        d = np.asarray(xy, dtype=float)[..., :2] - self.origin
        return self.direction[0] * d[..., 1] - self.direction[1] * d[..., 0]


def route(scenario) -> Route:
    """The scenario's start-goal line (along x when start and goal coincide horizontally)."""
    origin = np.asarray(scenario.start, dtype=float)
    delta = np.asarray(scenario.goal, dtype=float) - origin
    length = float(np.hypot(*delta))
    direction = delta / length if length > 1e-9 else np.array([1.0, 0.0])
    return Route(origin, direction, length)


class Cut(NamedTuple):
    """An obstacle's section in the route's vertical plane: `rect` (s0, s1, z0, z1) or `circle` (s, z, r)."""

    kind: str
    values: tuple


def cut(o, line: Route, t: float = 0.0) -> Cut | None:
    """Where obstacle `o` (at time `t`) cuts the vertical plane through `line`; None where it does not."""
    c = o.position3_at(t)
    s_c, d = float(line.along(c)), float(line.across(c))
    if o.shape == "sphere":
        if abs(d) >= o.radius:
            return None
        return Cut("circle", (s_c, float(c[2]), math.sqrt(o.radius ** 2 - d * d)))
    bottom, top = float(c[2]) - o.half_height, float(c[2]) + o.half_height
    if o.shape == "cylinder":
        if abs(d) >= o.radius:
            return None
        half = math.sqrt(o.radius ** 2 - d * d)
        return Cut("rect", (s_c - half, s_c + half, bottom, top))
    # A box: the line in the box's own frame, clipped slab by slab.
    cy, sy = math.cos(-o.yaw), math.sin(-o.yaw)
    rot = np.array([[cy, -sy], [sy, cy]])
    q = rot @ (line.origin - c[:2])
    w = rot @ line.direction
    lo, hi = -math.inf, math.inf
    for qi, wi, h in zip(q, w, o.half_size, strict=True):
        if abs(wi) < 1e-12:
            if abs(qi) >= h:
                return None
            continue
        a, b = sorted(((-h - qi) / wi, (h - qi) / wi))
        lo, hi = max(lo, a), min(hi, b)
    if lo >= hi:
        return None
    return Cut("rect", (lo, hi, bottom, top))
