"""`thetastar3d`: Lazy Theta* on the voxel grid of a 3-D world: any-angle paths in space.

Reference: A. Nash, S. Koenig, C. Tovey, "Lazy Theta*: Any-Angle Path Planning and Path Length Analysis
in 3D", AAAI 2010.

A vertex is queued with its neighbour's parent as its own parent on trust (the straight line from it),
and when it is expanded the line of sight is checked; without it the vertex takes the best of its
expanded neighbours instead. One line of sight per expansion instead of one per edge, which is what
makes Theta* affordable in 3-D. The line of sight walks every voxel the segment between two centres
passes through (conservative where it crosses an edge or corner exactly), so the paths are clear of the
inflated solids at the voxel resolution and never longer than A*'s (tests/test_voxel_search.py). The
heuristic is the straight line while a search stays within a budget of expansions (`grid3d.AnyAngleSearch`);
once one does not (behind a wall it fans out), the episode's searches take the static map's grid cost-to-go
(astar3d's reverse search) scaled to an any-angle length (`voxel_search.any_angle_h`). Grid, replanning
and follower: quadplan.planners.grid3d.
"""

from __future__ import annotations

import numpy as np

from quadplan.planners import register
from quadplan.planners.grid3d import AnyAngleSearch, VoxelPlanner


@register
class ThetaStar3D(VoxelPlanner):
    name = "thetastar3d"
    description = "Lazy Theta* (any-angle) on a voxel grid (0.1 m), replanned every 0.5 s or when blocked"

    uses_reverse = True

    def reset(self, obs) -> None:
        super().reset(obs)
        self._search = AnyAngleSearch()

    def search(self, blocked: np.ndarray, start, goal, reverse):
        return self._search(blocked, start, goal, reverse)
