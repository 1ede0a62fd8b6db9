"""Obstacles as the kernels take them (quadplan.kernels): floats, made in one place.

An obstacle's footprint is (box, radius, hx, hy, cos, sin): box 1.0 for a yawed rectangle (half sizes hx,
hy) and 0.0 for a disc, the cos and sin of the yaw numpy's, as quadplan.worlds.geometry.rect_distance has them. VO
and APF build rows of position, velocity and footprint (kernels.local's columns) from `floats` and
`footprint`; the cell map, which packs every obstacle in view every tick, takes `states` and `shapes`
apart: the positions and velocities as the simulation made them where it can, and the footprints, which
never change, from a cache.
"""

from __future__ import annotations

import numpy as np

_FOOTPRINTS: dict[tuple, tuple] = {}   # (shape, radius, half_size, yaw) -> footprint
_SHAPES: dict[tuple, np.ndarray] = {}  # the keys of some obstacles -> their footprints (n, 6)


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


def states(obstacles) -> tuple[np.ndarray, np.ndarray]:
    """(n, 2) float64 arrays of the obstacles' positions and velocities. quadplan.flight.sim.observe (the movers) and
    the sensor (every obstacle, when all are in view) hand out these as the rows, in order, of one fresh (n, 2)
    array each: when every obstacle's rows come from such a pair, the pair itself, else a copy row by row."""
    n = len(obstacles)
    if n == 0:
        return _NO_STATES
    pb, vb = getattr(obstacles[0].position, "base", None), getattr(obstacles[0].velocity, "base", None)
    if (type(pb) is np.ndarray and type(vb) is np.ndarray and pb.shape == vb.shape == (n, 2)
            and pb.dtype.char == vb.dtype.char == "d"):
        for o in obstacles:
            if getattr(o.position, "base", None) is not pb or getattr(o.velocity, "base", None) is not vb:
                break
        else:
            return pb, vb
    return (np.concatenate([np.asarray(o.position, dtype=float)[:2] for o in obstacles]).reshape(n, 2),
            np.concatenate([np.asarray(o.velocity, dtype=float)[:2] for o in obstacles]).reshape(n, 2))


_NO_STATES = (np.zeros((0, 2)), np.zeros((0, 2)))
_NO_SHAPES = np.zeros((0, 6))


def shapes(obstacles) -> np.ndarray:
    """(n, 6) float64: the last six columns of the obstacles' rows, their footprints (shared: not to be
    written)."""
    try:
        key = tuple([(o.shape, o.radius, o.half_size, o.yaw) for o in obstacles])
        out = _SHAPES.get(key) if key else _NO_SHAPES
    except TypeError:       # an unhashable half_size
        key, out = None, None
    if out is None:
        out = np.array([footprint(o)[1] for o in obstacles], dtype=float).reshape(-1, 6)
        if key is not None:
            if len(_SHAPES) > 4096:
                _SHAPES.clear()
            _SHAPES[key] = out
    return out


_STATIC_ROWS: dict[int, tuple] = {}    # id -> (the static obstacle, its row): the same objects come every tick


def rows3d(obstacles) -> np.ndarray:
    """(n, 13) float64: the obstacles as quadplan.kernels.space takes them (centre, velocity, solid). A static
    obstacle's row is kept with the obstacle itself (frozen: the row cannot change; kept, its id cannot be
    reused), so a tick packs only the movers."""
    out = np.empty((len(obstacles), 13))
    for k, o in enumerate(obstacles):
        if not o.moving:
            kept = _STATIC_ROWS.get(id(o))
            if kept is not None and kept[0] is o:
                out[k] = kept[1]
                continue
        if o.shape == "sphere":
            solid = (2.0, float(o.radius), 0.0, 0.0, 0.0, 0.0, float(o.radius))
        else:
            box, radius, hx, hy, c, s = footprint(o)[1]
            solid = (box, radius, hx, hy, c, s, float(o.height) / 2.0)
        out[k] = (*floats(o.position), float(o.z), *floats(o.velocity), float(o.vz), *solid)
        if not o.moving:
            if len(_STATIC_ROWS) > 4096:
                _STATIC_ROWS.clear()
            _STATIC_ROWS[id(o)] = (o, out[k].copy())
    return out
