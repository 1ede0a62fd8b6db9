"""Obstacles as the kernels take them (quadplan.kernels.local): rows of floats, made in one place.

A row is (px, py, vx, vy, box, radius, hx, hy, cos, sin): position, velocity, and the footprint with box
1.0 for a yawed rectangle (half sizes hx, hy) and 0.0 for a disc, the cos and sin of the yaw numpy's, as
quadplan.geometry.rect_distance has them.
"""

from __future__ import annotations

import numpy as np

_FOOTPRINTS: dict[tuple, tuple] = {}   # (shape, radius, half_size, yaw) -> footprint


def footprint(o) -> tuple:
    """(bounding radius, (box, radius, hx, hy, cos, sin)) of an obstacle's footprint. Cached: obstacles never
    turn or resize."""
    try:
        key = (o.shape, o.radius, o.half_size, o.yaw)
        entry = _FOOTPRINTS.get(key)
    except TypeError:       # an unhashable half_size
        key = (o.shape, o.radius, tuple(o.half_size), o.yaw)
        entry = _FOOTPRINTS.get(key)
    if entry is None:
        if o.shape == "cylinder":
            shape = (0.0, float(o.radius), 0.0, 0.0, 0.0, 0.0)
        elif o.shape == "box":
            hx, hy = o.half_size
            shape = (1.0, 0.0, float(hx), float(hy), float(np.cos(o.yaw)), float(np.sin(o.yaw)))
        else:
            raise ValueError(f"unknown shape {o.shape!r}")
        if len(_FOOTPRINTS) > 4096:
            _FOOTPRINTS.clear()
        entry = _FOOTPRINTS[key] = (o.bounding_radius, shape)
    return entry


def floats(a) -> tuple[float, float]:
    """An obstacle's (2,) position or velocity as Python floats (the same values)."""
    if type(a) is np.ndarray:
        x, y = a.tolist()
        return float(x), float(y)
    return float(a[0]), float(a[1])


def row(o) -> tuple:
    """The obstacle's row: position, velocity, footprint."""
    return (*floats(o.position), *floats(o.velocity), *footprint(o)[1])


def rows(obstacles, width: int = 10) -> np.ndarray:
    """(n, width) float64: the obstacles' rows (columns beyond the tenth zero)."""
    out = np.zeros((len(obstacles), width))
    for i, o in enumerate(obstacles):
        out[i, :10] = row(o)
    return out
