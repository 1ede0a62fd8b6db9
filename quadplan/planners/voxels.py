"""A voxel grid over an arena's volume: what the 3-D grid planners search and what the 3-D families'
feasibility check looks at.

Voxel (i, j, k) is the cube [origin + (i, j, k) x resolution, + resolution); its centre stands for it. A
voxel is blocked when the quad centred there would touch a solid, the solids inflated anisotropically (the
quad is flat): horizontally by `horizontal` (the quad's radius plus a margin), vertically by `vertical` (its
half-height plus a margin); see quadplan/kernels/voxel.py. The floor, and a solid ceiling, block the
voxels within `vertical` of them.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from quadplan.kernels import voxel as _k
from quadplan.planners.base import ObstacleState

DEFAULT_RESOLUTION = 0.1   # m
_NEIGHBOURS = np.ones((3, 3, 3), dtype=bool)   # 26-connectivity
_NONE = np.zeros(0, dtype=np.int64)             # no room to record the voxels a mark sets


def solid_rows(obstacles) -> np.ndarray:
    """The kernel's rows for `Obstacle`s (as they are at t = 0) or `ObstacleState`s (as observed)."""
    rows = np.zeros((len(obstacles), _k.ROW_WIDTH))
    code = {"cylinder": _k.CYLINDER, "box": _k.BOX, "sphere": _k.SPHERE}
    for n, o in enumerate(obstacles):
        if isinstance(o, ObstacleState):
            centre = (float(o.position[0]), float(o.position[1]), float(o.z))
            half_size = o.half_size
        else:
            centre, half_size = o.origin, o.half_size
        rows[n] = (code[o.shape], *centre, o.radius, *half_size, o.height / 2.0, math.cos(o.yaw), math.sin(o.yaw))
    return rows


def swept_rows(movers, horizon: float, step: float) -> np.ndarray:
    """The kernel's rows of moving `ObstacleState`s swept along their observed velocity over `horizon` s:
    each at n + 1 evenly spaced times from 0 to `horizon`, n = ceil(speed x horizon / step), at most 20 (all
    movers' rows at once: per mover the products and sums a mover's own arrays would take)."""
    if not movers:
        return np.zeros((0, _k.ROW_WIDTH))
    counts, scales, ends = [], [], []
    for o in movers:
        speed = math.hypot(float(o.velocity[0]), float(o.velocity[1]), float(o.vz))
        n = 0 if speed == 0.0 else min(int(math.ceil(speed * horizon / step)), 20)
        counts.append(n + 1)
        scales.append(horizon / max(n, 1))
        ends.append(horizon if n else 0.0)
    counts = np.array(counts)
    last = np.cumsum(counts) - 1
    # t = arange(n + 1) x horizon / max(n, 1) per mover (np.linspace(0, horizon, n + 1) without its overhead),
    # its last time exactly horizon
    t = (np.arange(last[-1] + 1) - np.repeat(last + 1 - counts, counts)) * np.repeat(scales, counts)
    t[last] = ends
    motion = np.repeat(np.array([(o.position[0], o.position[1], o.z, o.velocity[0], o.velocity[1], o.vz)
                                 for o in movers], dtype=float), counts, axis=0)
    rows = np.repeat(solid_rows(movers), counts, axis=0)
    rows[:, _k.X] = motion[:, 0] + motion[:, 3] * t
    rows[:, _k.Y] = motion[:, 1] + motion[:, 4] * t
    rows[:, _k.Z] = motion[:, 2] + motion[:, 5] * t
    return rows


class VoxelGrid:
    """A boolean occupancy array (True = blocked) over a box of space."""

    def __init__(self, size, resolution: float = DEFAULT_RESOLUTION, origin=(0.0, 0.0, 0.0)):
        self.origin = np.asarray(origin, dtype=float)
        self.resolution = float(resolution)
        self.shape = tuple(max(int(math.ceil(s / self.resolution - 1e-9)), 1) for s in size)
        self.blocked = np.zeros(self.shape, dtype=bool)
        self.version = 0        # counts the marks into `blocked` (a copy made before one is stale)

    @classmethod
    def from_obstacles(cls, size, obstacles, horizontal: float, vertical: float,
                       resolution: float = DEFAULT_RESOLUTION, ceiling: bool = False, origin=(0.0, 0.0, 0.0)):
        """The grid over `size` = (x, y, z) with `obstacles` (`Obstacle`s or `ObstacleState`s), the floor at
        the origin's z and, with `ceiling`, a solid top at the grid's top, all inflated."""
        grid = cls(size, resolution, origin)
        grid.mark(obstacles, horizontal, vertical)
        top = grid.origin[2] + size[2] if ceiling else math.inf
        _k.mark_slabs(grid.blocked, grid.origin, grid.resolution, grid.origin[2], top, float(vertical))
        return grid

    def mark(self, obstacles, horizontal: float, vertical: float) -> None:
        """Block the voxels the inflated obstacles hold."""
        if len(obstacles):
            self.mark_rows(solid_rows(obstacles), horizontal, vertical)

    def mark_rows(self, rows: np.ndarray, horizontal: float, vertical: float, into: np.ndarray | None = None,
                  changed: np.ndarray | None = None) -> int:
        """Block the voxels the inflated solids (the kernel's rows) hold, in `blocked` or in `into` (an array
        of the grid's shape); return how many it set, their flat indices in `changed` while it has room."""
        if not len(rows):
            return 0
        if into is None:
            self.version += 1
        return _k.mark(self.blocked if into is None else into, self.origin, self.resolution, rows, float(horizontal),
                       float(vertical), _NONE if changed is None else changed)

    def index_of(self, point) -> tuple[int, int, int]:
        """The voxel holding a point (x, y, z), clipped into the grid."""
        idx = np.floor((np.asarray(point, dtype=float) - self.origin) / self.resolution).astype(int)
        return tuple(int(min(max(v, 0), n - 1)) for v, n in zip(idx, self.shape, strict=True))

    def centre(self, index) -> np.ndarray:
        """A voxel's centre (x, y, z)."""
        return self.origin + (np.asarray(index, dtype=float) + 0.5) * self.resolution

    def in_bounds(self, point) -> bool:
        rel = (np.asarray(point, dtype=float) - self.origin) / self.resolution
        return bool(np.all(rel >= 0.0) and np.all(rel < np.array(self.shape)))

    def free(self, point) -> bool:
        """Is the point inside the grid and its voxel free?"""
        return self.in_bounds(point) and not self.blocked[self.index_of(point)]

    def connected(self, a, b) -> bool:
        """Are points a and b in free voxels joined by a 26-connected chain of free voxels?"""
        if not (self.free(a) and self.free(b)):
            return False
        labels, _ = ndimage.label(~self.blocked, structure=_NEIGHBOURS)
        return bool(labels[self.index_of(a)] == labels[self.index_of(b)])
