"""Kernels of the fuzzy cell map (quadplan/planners/cells.py): obstacle terms added to a window of cells.

A window is a block of a padded part (`PaddedPart`: the goal term, or the goal and static terms, over the
grid padded by a few cells, with the cells' centres and which of them are inside the grid). Obstacles
arrive as three arrays (quadplan.planners.packing): positions and velocities (n, 2) and shapes (n, 6), the
footprints. Each cell's value is the part, plus gain / R for every obstacle (inf where R <= 0), the static
obstacles first, then np.minimum(value, clip), and clip outside the grid: the operations of
CellMap._plus_static and _plus_moving in their order, so the floats are numpy's. The terms are added one
obstacle at a time over the whole window, which keeps each cell's sum in that order.
"""

from __future__ import annotations

import numpy as np

from quadplan.kernels import kernel
from quadplan.kernels.local import footprint_distance


@kernel
def _add_terms(out, centres, i0, j0, obstacles, gain, lookahead, centre_mode, quad_radius):
    """out[a, b] += gain / R for each obstacle (positions, velocities, shapes), in order, R at the centre of
    padded cell (i0 + a, j0 + b) from the obstacle at position + lookahead x velocity: its centre's distance
    (centre mode) or its footprint's less the quad radius."""
    positions, velocities, shapes = obstacles
    for k in range(positions.shape[0]):
        px = positions[k, 0] + lookahead * velocities[k, 0]
        py = positions[k, 1] + lookahead * velocities[k, 1]
        box, radius, hx, hy, c, s = shapes[k, 0], shapes[k, 1], shapes[k, 2], shapes[k, 3], shapes[k, 4], shapes[k, 5]
        for a in range(out.shape[0]):
            for b in range(out.shape[1]):
                dx, dy = centres[i0 + a, j0 + b, 0] - px, centres[i0 + a, j0 + b, 1] - py
                if centre_mode:
                    r = np.hypot(dx, dy)
                else:
                    r = footprint_distance(box, radius, hx, hy, c, s, dx, dy) - quad_radius
                out[a, b] = out[a, b] + (gain / r if r > 0.0 else np.inf)


@kernel
def window(part, centres, inside, i0, j0, out, statics, static_gain, movers, gain, lookahead, centre_mode,
           quad_radius, clip):
    """out[a, b] for the padded cells [i0, i0 + rows) x [j0, j0 + cols) (rows, cols = out.shape): part plus
    the statics' terms (where they are) and the movers' (lookahead s ahead), clipped; clip outside the grid.
    statics, movers: (positions, velocities, shapes) each."""
    rows, cols = out.shape
    out[:, :] = part[i0:i0 + rows, j0:j0 + cols]
    _add_terms(out, centres, i0, j0, statics, static_gain, 0.0, centre_mode, quad_radius)
    _add_terms(out, centres, i0, j0, movers, gain, lookahead, centre_mode, quad_radius)
    for a in range(rows):
        for b in range(cols):
            v = out[a, b]
            out[a, b] = clip if not inside[i0 + a, j0 + b] else (v if v < clip or v != v else clip)  # np.minimum


@kernel
def static_terms(part, centres, statics, gain, centre_mode, quad_radius, out):
    """out = part + the statics' terms at every cell (unclipped): CellMap.static_array."""
    out[:, :] = part
    _add_terms(out, centres, 0, 0, statics, gain, 0.0, centre_mode, quad_radius)
