"""The voxel occupancy map that perception builds from scans: log-odds over a fixed box of space.

Voxel (i, j, k) is the cube [lower + (i, j, k) x resolution, + resolution). Each scan walks its rays
through the voxels (an exact 3-D DDA, quadplan/kernels/occupancy.py): the voxels a ray crosses before
its end take `miss` (free), the voxel of a return takes `hit`, once per voxel per scan and a return
before free space; log-odds stay within `clamp`, so a voxel seen for long turns over within a bounded
number of scans (from 3.5 to free in 9 misses) and a mover's trace is cleared by the rays that later
pass where it was. A voxel is occupied when its log-odds exceed `occupied`: an unknown voxel (0) is not.

Resolution: DEFAULT_RESOLUTION = 0.2 m, from benchmarks/occupancy_speed.py (dense:0, 10 x 10 x 4 m,
rays to 8 m, CPU time side by side with `mj_multiRay` for the same rays). A ray walks range /
resolution voxels, so the map costs nearly half at 0.2 m what it does at 0.1 m: integrating a 64 x 48
depth scan costs about 1.2-1.4 x its rays at 0.1 m (a 16 x 360 LiDAR scan 1.6-1.8 x) and 0.7-0.8 x at
0.2 m (LiDAR 0.75-0.9 x), so only 0.2 m leaves the rest of perception a share of the rays' budget. The box then
holds 50,000 voxels (450 kB); a surface is blurred by under 0.2 m, against a quad 0.27 m in radius.
Memory is 9 bytes a voxel (log-odds, the scan's stamp, the box cover's scratch); a map above MAX_VOXELS
(8 million, 72 MB: e.g. 40 x 40 x 5 m at 0.1 m, 100 x 100 x 6.4 m at 0.2 m) is refused in one line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadplan.kernels import occupancy as _k

DEFAULT_RESOLUTION = 0.2   # m
MAX_VOXELS = 8_000_000
_RESTAMP = 2**29           # scans before the stamps (int32, 2 scan + 1) are reset


@dataclass(frozen=True)
class Occupancy:
    """A read-only view of the map: log-odds `array` (float32, (nx, ny, nz)) of the voxels from `origin`
    (the box's lower corner) at `resolution`. The array is the live map's: copy it to keep a scan's."""

    origin: np.ndarray
    resolution: float
    array: np.ndarray


class OccupancyMap:
    """Log-odds voxels over [lower, upper) (the upper side rounded up to whole voxels)."""

    def __init__(self, lower, upper, resolution: float = DEFAULT_RESOLUTION, *, hit: float = 0.85,
                 miss: float = -0.4, clamp=(-2.0, 3.5), occupied: float = 0.0):
        lower, upper = _vector(lower, "lower"), _vector(upper, "upper")
        if not (math.isfinite(resolution) and resolution > 0):
            raise ValueError(f"occupancy map: resolution: expected a positive number of metres, got {resolution}")
        if not np.all(upper > lower):
            raise ValueError(f"occupancy map: upper {upper.tolist()} must exceed lower {lower.tolist()} on every axis")
        low, high = (float(c) for c in clamp)
        if not (hit > 0 > miss and low <= occupied < high):
            raise ValueError(f"occupancy map: expected hit > 0 > miss and clamp[0] <= occupied < clamp[1], got "
                             f"hit={hit}, miss={miss}, clamp=({low}, {high}), occupied={occupied}")
        shape = tuple(max(int(math.ceil(s / resolution - 1e-9)), 1) for s in upper - lower)
        if math.prod(shape) > MAX_VOXELS:
            raise ValueError(f"occupancy map: {shape[0]} x {shape[1]} x {shape[2]} = {math.prod(shape):,} voxels at "
                             f"{resolution:g} m (at most {MAX_VOXELS:,}): use a coarser resolution")
        self.lower, self.resolution, self.shape = lower, float(resolution), shape
        self.upper = lower + np.array(shape) * self.resolution
        self.hit, self.miss, self.clamp = float(hit), float(miss), (low, high)
        # Comparisons against float32 log-odds agree in numba and numpy when the threshold is a float32.
        self.occupied = float(np.float32(occupied))
        self._logodds = np.zeros(shape, dtype=np.float32)
        self._stamps = np.zeros(shape, dtype=np.int32)
        self._columns = np.zeros(shape[:2], dtype=np.int32)     # occupied voxels per vertical column
        self._state = np.zeros(_k.STATE_SIZE, dtype=np.int64)
        self._boxes = (-1, np.zeros((0, 6), np.int64), None)    # (version, box_cells, boxes) of the last
        self._covered = np.zeros(shape, dtype=np.bool_)         # the box cover's scratch, kept clear

    @property
    def version(self) -> int:
        """Changes whenever the occupied set does (a scan that flips some voxel)."""
        return int(self._state[_k.VERSION])

    @property
    def count(self) -> int:
        """The number of occupied voxels."""
        return int(self._state[_k.COUNT])

    def integrate(self, origin, ends, hit, walk=None) -> None:
        """One scan: rays from `origin` (3,) to `ends` (N, 3), `hit` (N,) where the end is a return; `walk`
        (N,), default all: the rays that clear the free space before their end (the others mark their
        return only)."""
        origin = _vector(origin, "integrate: origin")
        ends = np.ascontiguousarray(ends, dtype=float)
        hit = np.ascontiguousarray(hit, dtype=bool)
        walk = np.ones(len(hit), bool) if walk is None else np.ascontiguousarray(walk, dtype=bool)
        if ends.ndim != 2 or ends.shape[1] != 3 or hit.shape != (ends.shape[0],) or walk.shape != hit.shape:
            raise ValueError(f"occupancy map: integrate: expected ends (N, 3), hit (N,) and walk (N,), got "
                             f"{ends.shape}, {hit.shape} and {walk.shape}")
        if not np.isfinite(ends).all():
            raise ValueError("occupancy map: integrate: ends must be finite (a ray without a return ends at range)")
        if self._state[_k.SCAN] >= _RESTAMP:
            self._stamps[:] = 0
            self._state[_k.SCAN] = 0
        _k.integrate(self._logodds, self._stamps, self._state, self._columns, self.lower, self.resolution, origin,
                     ends, hit, walk, self.miss, self.hit, self.clamp[0], self.clamp[1], self.occupied)

    def explains(self, points) -> np.ndarray:
        """(N,) bool: is the voxel of each point (N, 3), or one of its six face neighbours, occupied?"""
        points = np.ascontiguousarray(points, dtype=float).reshape(-1, 3)
        out = np.empty(points.shape[0], dtype=bool)
        _k.explains(self._logodds, self.lower, self.resolution, self.occupied, points, out)
        return out

    def occupied_voxels(self) -> np.ndarray:
        """(K, 3) int: the indices of the occupied voxels."""
        return np.argwhere(self._logodds > self.occupied)

    def box_cells(self) -> np.ndarray:
        """(B, 6) int64 rows [i0, j0, k0, i1, j1, k1): the voxel index ranges (upper ends excluded) of
        disjoint boxes covering exactly the occupied voxels (merged greedily: runs along x, grown in y,
        then in z), recomputed only when `version` has changed (read-only)."""
        version = self.version
        if self._boxes[0] != version:
            index = np.empty((self.count, 6), dtype=np.int64)
            n = _k.merge_boxes(self._logodds, self.occupied, self._columns, self._covered, index)
            cells = index[:n]
            cells.flags.writeable = False
            self._boxes = (version, cells, None)
        return self._boxes[1]

    def boxes(self) -> np.ndarray:
        """(B, 6) float64 rows (xlo, ylo, zlo, xhi, yhi, zhi): `box_cells` in metres (read-only, cached
        likewise)."""
        cells = self.box_cells()
        if self._boxes[2] is None:
            boxes = np.concatenate([self.lower, self.lower]) + cells * self.resolution
            boxes.flags.writeable = False
            self._boxes = (*self._boxes[:2], boxes)
        return self._boxes[2]

    def view(self) -> Occupancy:
        """The map as a read-only `Occupancy` (no copy)."""
        array = self._logodds.view()
        array.flags.writeable = False
        return Occupancy(self.lower.copy(), self.resolution, array)


def _vector(value, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ValueError(f"occupancy map: {name}: expected 3 finite numbers, got {np.asarray(value).tolist()}")
    return v
