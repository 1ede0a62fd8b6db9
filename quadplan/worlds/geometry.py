"""Planar footprint geometry shared by validation, cell maps, occupancy grids and metrics.

Every obstacle stands on the floor and is taller than the flight altitude, so in the plane of flight
it is its footprint: a disc (cylinder) or a yawed rectangle (box). Distances are signed: negative
inside the footprint.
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
    """Signed distance from points (..., 2) to a cylinder's or box's footprint."""
    if shape == "cylinder":
        return disc_distance(points, center, radius)
    if shape == "box":
        return rect_distance(points, center, half_size, yaw)
    raise ValueError(f"unknown shape {shape!r}")


def bounding_radius(shape: str, radius: float = 0.0, half_size=(0.0, 0.0)) -> float:
    """Radius of the smallest disc about the centre that holds the footprint."""
    return radius if shape == "cylinder" else float(np.hypot(half_size[0], half_size[1]))
