"""Kernels of the voxel grid (quadplan/planners/voxels.py): solids marked into a 3-D boolean array.

A voxel (i, j, k) is the cube whose centre is origin + (i + 1/2, j + 1/2, k + 1/2) x resolution. It is
blocked when the quad, a flat cylinder of radius `horizontal` and half-height `vertical` (its own size plus
the margins) centred there, would touch the solid: the inflation is the Minkowski sum of the solid with that
cylinder, so it is anisotropic. For a prism (cylinder, yawed box) the sum is the footprint grown by
`horizontal` over the vertical extent grown by `vertical`; for a ball of radius r it is the set of points
whose horizontal offset d and vertical offset h satisfy max(d - horizontal, 0)^2 + max(|h| - vertical, 0)^2
<= r^2.

Solids arrive as rows of floats: SHAPE (CYLINDER, BOX or SPHERE), the centre (x, y, z), RADIUS, the box's
half sides HX, HY, the half-height HZ, and the yaw's COS and SIN.
"""

from __future__ import annotations

import math

from quadplan.kernels import kernel

CYLINDER, BOX, SPHERE = 0.0, 1.0, 2.0
SHAPE, X, Y, Z, RADIUS, HX, HY, HZ, COS, SIN = range(10)
ROW_WIDTH = 10


@kernel(inline=True)
def _footprint(row, dx, dy):
    """Signed distance from the offset (dx, dy) to a disc's or a yawed rectangle's footprint."""
    if row[SHAPE] != BOX:
        return math.sqrt(dx * dx + dy * dy) - row[RADIUS]
    lx = abs(row[COS] * dx + row[SIN] * dy) - row[HX]
    ly = abs(-row[SIN] * dx + row[COS] * dy) - row[HY]
    ox, oy = max(lx, 0.0), max(ly, 0.0)
    return math.sqrt(ox * ox + oy * oy) + min(max(lx, ly), 0.0)


@kernel(inline=True)
def touches(row, dx, dy, dz, horizontal, vertical):
    """Does the quad's cylinder at offset (dx, dy, dz) from the solid's centre touch the solid?"""
    if row[SHAPE] == SPHERE:
        across = max(math.sqrt(dx * dx + dy * dy) - horizontal, 0.0)
        up = max(abs(dz) - vertical, 0.0)
        return across * across + up * up <= row[RADIUS] * row[RADIUS]
    return abs(dz) <= row[HZ] + vertical and _footprint(row, dx, dy) <= horizontal


@kernel
def mark(blocked, origin, resolution, rows, horizontal, vertical, changed):
    """Set blocked[i, j, k] for every voxel whose centre the inflated solids (rows, (n, ROW_WIDTH)) hold;
    each solid visits only the voxels of its inflated bounding box. Returns how many voxels it set; their
    flat indices go into `changed` while it has room (`unmark` takes them back)."""
    ni, nj, nk = blocked.shape
    count = 0
    for n in range(rows.shape[0]):
        row = rows[n]
        if row[SHAPE] == BOX:
            reach = math.sqrt(row[HX] * row[HX] + row[HY] * row[HY]) + horizontal
        else:
            reach = row[RADIUS] + horizontal
        tall = (row[RADIUS] if row[SHAPE] == SPHERE else row[HZ]) + vertical
        lo_i = max(int(math.floor((row[X] - reach - origin[0]) / resolution)), 0)
        hi_i = min(int(math.ceil((row[X] + reach - origin[0]) / resolution)), ni)
        lo_j = max(int(math.floor((row[Y] - reach - origin[1]) / resolution)), 0)
        hi_j = min(int(math.ceil((row[Y] + reach - origin[1]) / resolution)), nj)
        lo_k = max(int(math.floor((row[Z] - tall - origin[2]) / resolution)), 0)
        hi_k = min(int(math.ceil((row[Z] + tall - origin[2]) / resolution)), nk)
        for i in range(lo_i, hi_i):
            dx = origin[0] + (i + 0.5) * resolution - row[X]
            for j in range(lo_j, hi_j):
                dy = origin[1] + (j + 0.5) * resolution - row[Y]
                for k in range(lo_k, hi_k):
                    if not blocked[i, j, k]:
                        dz = origin[2] + (k + 0.5) * resolution - row[Z]
                        if touches(row, dx, dy, dz, horizontal, vertical):
                            blocked[i, j, k] = True
                            if count < changed.shape[0]:
                                changed[count] = (i * nj + j) * nk + k
                            count += 1
    return count


@kernel
def unmark(blocked, changed, n):
    """Clear the first n voxels of `changed` (flat indices `mark` set): a copy of a grid that `mark` marked,
    with every voxel it set recorded, is the grid again."""
    flat = blocked.reshape(-1)
    for q in range(n):
        flat[changed[q]] = False


@kernel
def mark_slabs(blocked, origin, resolution, floor, top, vertical):
    """Block the voxels whose centre is within `vertical` of the floor at z = `floor` or below it, and,
    when `top` is finite, within `vertical` of a solid ceiling at z = `top` or above it."""
    for k in range(blocked.shape[2]):
        z = origin[2] + (k + 0.5) * resolution
        if z - floor < vertical or top - z < vertical:
            blocked[:, :, k] = True

