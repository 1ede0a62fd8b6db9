"""`astar3d`: A* on the 26-connected voxel grid of a 3-D world, replanned as the movers move.

Reference: P. E. Hart, N. J. Nilsson, B. Raphael, "A Formal Basis for the Heuristic Determination of
Minimum Cost Paths", IEEE Trans. Systems Science and Cybernetics 4(2), 1968.

Moves to the 26 neighbours at cost 1, sqrt 2 or sqrt 3 voxels, no edge or corner cutting; the heuristic
is the static map's exact cost-to-go (a reverse A* from the goal, resumed on demand: Silver's Reverse
Resumable A*, restarted when a static obstacle is first seen): exact where nothing moves, so a search
expands little more than the path's voxels, and admissible and consistent whatever the movers block, so
every path is a shortest one on the grid of the tick (tests/test_voxel_search.py against scipy's
Dijkstra). The grid, replanning and follower are those of quadplan.planners.grid3d; the search is
quadplan.kernels.voxel_search.
"""

from __future__ import annotations

import numpy as np

from quadplan.kernels import voxel_search as vs
from quadplan.planners import register
from quadplan.planners.grid3d import SPACE, VoxelPlanner


@register
class AStar3D(VoxelPlanner):
    name = "astar3d"
    description = "A* on a 26-connected voxel grid (0.1 m), guided by the static cost-to-go, replanned every 0.5 s"

    uses_reverse = True

    def search(self, blocked: np.ndarray, start, goal, reverse: tuple):
        work, search = SPACE.arrays(blocked.size)
        return vs.voxel_search(blocked, start, goal, False, *reverse(), *work, search)
