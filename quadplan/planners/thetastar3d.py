"""`thetastar3d`: Lazy Theta* on the voxel grid of a 3-D world: any-angle paths in space.

Reference: A. Nash, S. Koenig, C. Tovey, "Lazy Theta*: Any-Angle Path Planning and Path Length Analysis
in 3D", AAAI 2010.

A vertex is queued with its neighbour's parent as its own parent on trust (the straight line from it),
and when it is expanded the line of sight is checked; without it the vertex takes the best of its
expanded neighbours instead. One line of sight per expansion instead of one per edge, which is what
makes Theta* affordable in 3-D. The line of sight walks every voxel the segment between two centres
passes through (conservative where it crosses an edge or corner exactly), so the paths are clear of the
inflated solids at the voxel resolution and never longer than A*'s (tests/test_voxel_search.py). The
heuristic is the straight line while a search stays within a budget of expansions (`straight_line_first`);
once one does not (behind a wall it fans out), the episode's searches take the static map's grid cost-to-go
(astar3d's reverse search) scaled to an any-angle length (`voxel_search.any_angle_h`). Grid, replanning
and follower: quadplan.planners.grid3d.
"""

from __future__ import annotations

import numpy as np

from quadplan.kernels import voxel_search as vs
from quadplan.planners import register
from quadplan.planners.grid3d import SPACE, VoxelPlanner


@register
class ThetaStar3D(VoxelPlanner):
    name = "thetastar3d"
    description = "Lazy Theta* (any-angle) on a voxel grid (0.1 m), replanned every 0.5 s or when blocked"

    uses_reverse = True

    def reset(self, obs) -> None:
        super().reset(obs)
        self._guided = False

    def search(self, blocked: np.ndarray, start, goal, reverse):
        if not self._guided:
            voxels, cost = straight_line_first(blocked, start, goal)
            if cost >= 0.0:
                return voxels, cost
            self._guided = True
        work, search = SPACE.arrays(blocked.size)
        return vs.voxel_search(blocked, start, goal, True, *reverse(), *work, search)


BUDGET = 100        # expansions per voxel of straight-line distance before Theta* takes the cost-to-go's guidance


def straight_line_first(blocked: np.ndarray, start, goal) -> tuple[np.ndarray, float]:
    """Lazy Theta* guided by the straight line, given up after BUDGET expansions per voxel of the distance
    between the ends (at least 1,000; cost -1 then). In open worlds it expands a few hundred voxels (forest,
    canopy, urban, dodge: at most 85 per voxel of distance); behind a wall it fans out (windows: up to 565,
    250 ms a search), and the cost-to-go's guidance, whose reverse search is paid for once, is cheaper."""
    work, search = SPACE.arrays(blocked.size)
    distance = float(np.linalg.norm(np.asarray(start, dtype=float) - np.asarray(goal, dtype=float)))
    return vs.voxel_search(blocked, start, goal, True, *vs.no_reverse(), *work, search,
                           max(int(BUDGET * distance), 1000))
