"""Obstacle geometry shared by validation, cell maps, occupancy grids and metrics.

In a 2-D world every obstacle stands on the floor and is taller than the flight altitude, so in the
plane of flight it is its footprint: a disc (cylinder, and a sphere's widest section) or a yawed
rectangle (box). In 3-D the solid is that footprint over its vertical extent (a sphere: a ball).
Distances are signed: negative inside.
"""

from __future__ import annotations

import numpy as np


def disc_distance(points: np.ndarray, center, radius: float) -> np.ndarray:
    """Signed distance from points (..., 2) to a disc's boundary."""
    d = np.asarray(points, dtype=float) - np.asarray(center, dtype=float)
    return np.hypot(d[..., 0], d[..., 1]) - radius


def rect_distance(points: np.ndarray, center, half_size, yaw: float) -> np.ndarray:
    """Signed distance from points (..., 2) to a rectangle with half side lengths `half_size`,
    rotated by `yaw` (rad) about its centre."""
    d = np.asarray(points, dtype=float) - np.asarray(center, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    # Into the rectangle's own frame.
    lx = np.abs(c * d[..., 0] + s * d[..., 1]) - half_size[0]
    ly = np.abs(-s * d[..., 0] + c * d[..., 1]) - half_size[1]
    outside = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
    inside = np.minimum(np.maximum(lx, ly), 0.0)
    return outside + inside


def footprint_distance(points: np.ndarray, shape: str, center, radius: float = 0.0,
                       half_size=(0.0, 0.0), yaw: float = 0.0) -> np.ndarray:
    """Signed distance from points (..., 2) to a cylinder's, sphere's or box's footprint."""
    if shape in ("cylinder", "sphere"):
        return disc_distance(points, center, radius)
    if shape == "box":
        return rect_distance(points, center, half_size, yaw)
    raise ValueError(f"unknown shape {shape!r}")


def bounding_radius(shape: str, radius: float = 0.0, half_size=(0.0, 0.0)) -> float:
    """Radius of the smallest disc about the centre that holds the footprint."""
    return radius if shape in ("cylinder", "sphere") else float(np.hypot(half_size[0], half_size[1]))


def solid_distance(points: np.ndarray, shape: str, center, radius: float = 0.0, half_size=(0.0, 0.0),
                   yaw: float = 0.0, half_height: float = 0.0) -> np.ndarray:
    """Signed distance from points (..., 3) to a solid: a ball (sphere, `radius` about the 3-D `center`),
    or a footprint (cylinder, box) extruded `half_height` above and below `center`'s z."""
    p = np.asarray(points, dtype=float)
    c = np.asarray(center, dtype=float)
    if shape == "sphere":
        d = p - c
        return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2) - radius
    across = footprint_distance(p[..., :2], shape, c[:2], radius, half_size, yaw)
    up = np.abs(p[..., 2] - c[2]) - half_height
    # Exact for a prism whose footprint distance is exact: outside in both senses the corner distance.
    outside = np.hypot(np.maximum(across, 0.0), np.maximum(up, 0.0))
    return outside + np.minimum(np.maximum(across, up), 0.0)
