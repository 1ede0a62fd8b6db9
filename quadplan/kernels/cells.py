"""Kernels of the fuzzy cell map (quadplan/planners/cells.py): obstacle terms added to a window of cells.

A window is a block of a padded part (`PaddedPart`: the goal term, or the goal and static terms, over the
grid padded by a few cells, with the cells' centres and which of them are inside the grid). Obstacles
arrive as three arrays (quadplan.planners.packing): positions and velocities (n, 2) and shapes (n, 6), the
footprints. Each cell's value is the part, plus gain / R for every obstacle (inf where R <= 0), the
static obstacles first, then np.minimum(value, clip), and clip outside the grid: the operations of
CellMap._plus_static and _plus_moving in their order, so the floats are numpy's.
"""

from __future__ import annotations

import numpy as np

from quadplan.kernels import kernel
from quadplan.kernels.local import footprint_distance


@kernel
def _add_terms(value, positions, velocities, shapes, gain, lookahead, x, y, centre_mode, quad_radius):
    """value + gain / R for each obstacle, R at the cell centre (x, y) from the obstacle at position +
    lookahead x velocity: its centre's distance (centre mode) or its footprint's less the quad radius."""
    for k in range(positions.shape[0]):
        dx = x - (positions[k, 0] + lookahead * velocities[k, 0])
        dy = y - (positions[k, 1] + lookahead * velocities[k, 1])
        if centre_mode:
            r = np.hypot(dx, dy)
        else:
            f = shapes[k]
            r = footprint_distance(f[0], f[1], f[2], f[3], f[4], f[5], dx, dy) - quad_radius
        value = value + (gain / r if r > 0.0 else np.inf)
    return value


@kernel
def window(part, centres, inside, i0, j0, out, statics, static_gain, movers, gain, lookahead, centre_mode,
           quad_radius, clip):
    """out[a, b] for the padded cells [i0, i0 + rows) x [j0, j0 + cols) (rows, cols = out.shape): part plus
    the statics' terms (where they are) and the movers' (lookahead s ahead), clipped; clip outside the grid.
    statics, movers: (positions, velocities, shapes) each."""
    sp, sv, ss = statics
    mp, mv, ms = movers
    for a in range(out.shape[0]):
        for b in range(out.shape[1]):
            i, j = i0 + a, j0 + b
            if not inside[i, j]:
                out[a, b] = clip
                continue
            x, y = centres[i, j, 0], centres[i, j, 1]
            v = _add_terms(part[i, j], sp, sv, ss, static_gain, 0.0, x, y, centre_mode, quad_radius)
            v = _add_terms(v, mp, mv, ms, gain, lookahead, x, y, centre_mode, quad_radius)
            out[a, b] = v if v < clip or v != v else clip     # np.minimum(value, clip)


@kernel
def static_terms(part, centres, statics, gain, centre_mode, quad_radius, out):
    """out = part + the statics' terms at every cell (unclipped): CellMap.static_array."""
    sp, sv, ss = statics
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = _add_terms(part[i, j], sp, sv, ss, gain, 0.0, centres[i, j, 0], centres[i, j, 1], centre_mode,
                                   quad_radius)
