"""`dstar-lite3d`: incremental replanning with D* Lite on the 26-connected voxel grid, as footprints enter
and leave voxels.

Reference: S. Koenig, M. Likhachev, "D* Lite", AAAI 2002 — the optimised version (its Figure 4).

The 2-D `dstar-lite` (quadplan.planners.dstar_lite: keys, ties, the k_m shift, the optimised repair
rules) on the graph of `astar3d` (quadplan.kernels.voxel_search: moves to the 26 neighbours at the dyadic
costs 1, sqrt 2, sqrt 3 voxels, so sums are exact and key ties are ties; no edge or corner cutting), with
octile3 as the heuristic. The search runs backwards from the goal; between replans the state takes over
the grid of the tick (the shell's static layer with the movers marked on a copy) and repairs the
vertices around every voxel whose state changed since the grid it last saw, then continues
ComputeShortestPath from the robot's voxel. A new goal voxel (the static map restarted) or a grid of
another shape starts a new search. Checked against fresh A* and scipy's Dijkstra after random changes
and moves (tests/test_dstar_lite3d.py). The kernels are quadplan.kernels.voxel_dstar.

Memory: about 75 bytes a voxel (g, rhs, the queue, the neighbourhood counts, the stamps, the copy of the
grid), within the shell's bound of 100 (quadplan.planners.grid3d.MAX_VOXELS).
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import voxel_dstar as kernels
from quadplan.planners import register
from quadplan.planners.grid3d import VoxelPlanner

INF = math.inf


class DStarLite3D:
    """D* Lite on a voxel grid (cost in voxels). Construct, then `update(blocked, start)` whenever the
    occupancy changes or the robot moves; `path()` and `cost` give the current shortest path."""

    def __init__(self, blocked: np.ndarray, start, goal):
        self.shape = blocked.shape
        self.cells = np.ascontiguousarray(blocked, dtype=np.bool_).copy()
        self.goal, self.start = self._voxel(goal), self._voxel(start)
        self.km, self._stamp, self.changed = 0.0, 0, 0
        (self.g, self.rhs, self.near, self.mark, self.keys, self.verts, self.pos,
         self._n) = kernels.dstar_init(self.cells, self._flat(self.start), self._flat(self.goal))

    def _voxel(self, v) -> tuple[int, int, int]:
        i, j, k = (int(c) for c in v)
        if not all(0 <= c < n for c, n in zip((i, j, k), self.shape, strict=True)):
            raise ValueError(f"voxel {(i, j, k)} outside the grid {self.shape}")
        return i, j, k

    def _flat(self, v) -> int:
        return (v[0] * self.shape[1] + v[1]) * self.shape[2] + v[2]

    def update(self, blocked: np.ndarray, start) -> int:
        """Move the start to `start`, take over the occupancy `blocked`, replan incrementally. Returns the
        number of voxels whose occupancy changed."""
        if blocked.shape != self.shape:
            raise ValueError("grid shape changed")
        last, self.start = self.start, self._voxel(start)
        self._stamp += 1
        self._n, changed, self.km = kernels.dstar_update(
            self.cells, np.ascontiguousarray(blocked, dtype=np.bool_), self.g, self.rhs, self.near, self.keys,
            self.verts, self.pos, self._n, self.mark, self._stamp, self._flat(last), self._flat(self.start),
            self._flat(self.goal), self.km)
        self.changed = int(changed)
        return self.changed

    @property
    def queue_size(self) -> int:
        """Vertices in the priority queue U."""
        return int(self._n)

    @property
    def cost(self) -> float:
        """Cost of the shortest path from the start, in voxels (inf if unreachable)."""
        if self.start == self.goal:
            return INF if self.cells[self.goal] else 0.0
        return float(self.rhs[self._flat(self.start)])

    def path(self) -> np.ndarray:
        """Voxels (n, 3) from the start to the goal; none if unreachable."""
        if self.cost == INF:
            return np.empty((0, 3), dtype=np.int64)
        return kernels.dstar_path(self.cells, self.g, self._flat(self.start), self._flat(self.goal))


@register
class DStarLite3DPlanner(VoxelPlanner):
    name = "dstar-lite3d"
    description = "D* Lite (optimised) on a 26-connected voxel grid (0.1 m), repaired as footprints enter and leave"

    def reset(self, obs) -> None:
        super().reset(obs)
        self._dstar: DStarLite3D | None = None

    def search(self, blocked: np.ndarray, start, goal, reverse: tuple):
        goal = tuple(int(c) for c in goal)
        if self._dstar is None or self._dstar.goal != goal or self._dstar.shape != blocked.shape:
            self._dstar = DStarLite3D(blocked, start, goal)
        else:
            self._dstar.update(blocked, start)
        return self._dstar.path(), self._dstar.cost

    def debug(self) -> dict:
        out = super().debug()
        if self._dstar is not None:
            out["queue"], out["changed"] = self._dstar.queue_size, self._dstar.changed
        return out
