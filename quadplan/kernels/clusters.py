"""Kernels of the tracker (quadplan/perception/tracking.py): Euclidean clusters of a point cloud, their split
between tracks, their extents, the circle fitted to a cluster's points for its centre (`fit_circles`, and
`spread`, the extents about the fitted centre), the span that bounds the cells' coordinates, the clusters'
association to tracks (`associate`), and which points lie within reach of tracks' cylinders (`within`).

`label` is single-linkage clustering at distance `link`: two points at most `link` apart are in one cluster,
and clusters chain. Points are binned into cubic cells of side SIDE x link, a hair under link / sqrt(3), so
that the points of one cell are all within `link` of each other: a cell is a node of a union-find, and
a point's partners lie in its own cell or in one of the 124 cells at most two steps away on each axis
(three steps away is 2 SIDE link > link). The cells live in an open-addressing hash table (no grid over
the cloud's bounding box, so memory is O(N) however far apart the points are); the points are
counting-sorted by cell. Each pair of neighbouring cells is looked at once, and only while they are in
different clusters: then its points' pairs are tested, exactly, until one is within `link` (a point farther
than `link` from the other cell's bounding box is passed over with its pairs). So a dense
surface costs a few tests per cell, not per pair of points: expected time O(N) at bounded density. A second
table marks the vertical columns (x, y) that hold cells (by hash, so a collision only costs a look), and a
neighbouring column it does not mark is skipped with its five cells: a cell's 62 neighbours take 13 column
looks and 5 probes in each marked one. With both, the label kernel costs 0.64-0.68 x what it did on the
tracker's points of forest and crossing depth episodes, with the same labels.
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import kernel

SIDE = 0.57735      # a cell's side over link: under 1 / sqrt(3) = 0.5773502..., with room for rounding
# Spatial-hash multipliers (large primes). Cell coordinates are non-negative and below 2**21 (CELLS), so a
# cell packs into one int64 key and the products stay inside int64 under both backends.
CELLS = 1 << 21
REACH = 2           # the neighbouring cells: up to this many steps away on each axis
_P1, _P2, _P3 = 73856093, 19349663, 83492791


@kernel(inline=True)
def _slot(keys, cx, cy, cz, mask):
    """The table slot of cell (cx, cy, cz): its own, or the empty one where it would go (linear probing)."""
    key = (cx << 42) | (cy << 21) | cz
    h = ((cx * _P1) ^ (cy * _P2) ^ (cz * _P3)) & mask
    while keys[h] >= 0 and keys[h] != key:
        h = (h + 1) & mask
    return h


@kernel(inline=True)
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]     # path halving
        i = parent[i]
    return i


@kernel(inline=True)
def _touch(points, order, a0, a1, b0, b1, link2, bounds, e):
    """Whether some point order[a0:a1] is within sqrt(link2) of some point order[b0:b1] (cell e, its points'
    bounding box bounds[e]). A point farther than that from the box is skipped: the box's gap to it, rounded as
    the points' differences are, bounds its rounded distance to every point of e from below."""
    for a in range(a0, a1):
        i = order[a]
        gap2 = 0.0
        for d in range(3):
            g = max(bounds[e, d] - points[i, d], points[i, d] - bounds[e, 3 + d], 0.0)
            gap2 += g * g
        if gap2 > link2:
            continue
        for b in range(b0, b1):
            j = order[b]
            ex = points[i, 0] - points[j, 0]
            ey = points[i, 1] - points[j, 1]
            ez = points[i, 2] - points[j, 2]
            if ex * ex + ey * ey + ez * ez <= link2:
                return True
    return False


@kernel
def label(points, link):
    """Cluster labels (N,) int64 of points (N, 3): single linkage at distance `link` (> 0), the clusters
    numbered 0, 1, ... in the order of their first point."""
    n = points.shape[0]
    labels = np.empty(n, np.int64)
    if n == 0:
        return labels
    side = SIDE * link
    lo = np.empty(3)
    for d in range(3):
        lo[d] = points[0, d]
        for i in range(n):
            lo[d] = min(lo[d], points[i, d])
    # each point's cell, offset by REACH so that every neighbour's coordinates are >= 0
    cells = np.empty((n, 3), np.int64)
    for i in range(n):
        for d in range(3):
            cells[i, d] = np.int64(np.floor((points[i, d] - lo[d]) / side)) + REACH
    size = 1
    while size < 2 * n:
        size *= 2
    mask = size - 1
    keys = np.full(size, -1, np.int64)            # the cells' packed coordinates, -1 where empty
    ids = np.empty(size, np.int64)
    columns = np.zeros(size, np.bool_)            # a column (x, y) may hold cells: set at its hash (collisions too)
    cell_of = np.empty(n, np.int64)
    ncells = 0
    for i in range(n):
        cx, cy, cz = cells[i, 0], cells[i, 1], cells[i, 2]
        h = _slot(keys, cx, cy, cz, mask)
        if keys[h] < 0:
            keys[h] = (cx << 42) | (cy << 21) | cz
            ids[h] = ncells
            ncells += 1
            columns[((cx * _P1) ^ (cy * _P2)) & mask] = True
        cell_of[i] = ids[h]
    # counting sort: the points of cell c are order[start[c]:start[c + 1]], in index order
    start = np.zeros(ncells + 1, np.int64)
    for i in range(n):
        start[cell_of[i] + 1] += 1
    for c in range(ncells):
        start[c + 1] += start[c]
    fill = start[:ncells].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1
    parent = np.arange(ncells)
    link2 = link * link
    bounds = np.empty((ncells, 6))              # each cell's points' bounding box: lower x, y, z, upper x, y, z
    for c in range(ncells):
        for d in range(3):
            bounds[c, d], bounds[c, 3 + d] = math.inf, -math.inf
    for i in range(n):
        c = cell_of[i]
        for d in range(3):
            bounds[c, d] = min(bounds[c, d], points[i, d])
            bounds[c, 3 + d] = max(bounds[c, 3 + d], points[i, d])
    for c in range(ncells):
        p = order[start[c]]
        for dx in range(0, REACH + 1):          # the neighbours after the cell (lexicographically): each pair once
            for dy in range(-REACH, REACH + 1):
                if dx == 0 and dy < 0:
                    continue
                if not columns[(((cells[p, 0] + dx) * _P1) ^ ((cells[p, 1] + dy) * _P2)) & mask]:
                    continue                            # an empty column: none of its five cells to probe
                for dz in range(-REACH, REACH + 1):
                    if dx == 0 and dy == 0 and dz <= 0:
                        continue
                    h = _slot(keys, cells[p, 0] + dx, cells[p, 1] + dy, cells[p, 2] + dz, mask)
                    if keys[h] < 0:                       # no point there
                        continue
                    e = ids[h]
                    rc, re = _root(parent, c), _root(parent, e)
                    if rc != re and _touch(points, order, start[c], start[c + 1], start[e], start[e + 1], link2,
                                           bounds, e):
                        parent[max(rc, re)] = min(rc, re)
    # number the clusters by their first point
    name = np.full(ncells, -1, np.int64)
    count = 0
    for i in range(n):
        r = _root(parent, cell_of[i])
        if name[r] < 0:
            name[r] = count
            count += 1
        labels[i] = name[r]
    return labels


@kernel
def extents(points, labels, count, origin, push):
    """Per cluster k < count: (centres (count, 3), sizes (count,) int64, radii (count,), half_heights (count,)).

    A centre is the cluster's centroid; with `push` > 0 it is then moved horizontally away from `origin` by
    push x the cluster's half-width across the horizontal line of sight, when the centroid is farther from
    the origin than that half-width. The half-width is sqrt(3) x the standard deviation of the points'
    coordinate across the line of sight: a silhouette's half-width (a cylinder's radius) when the points
    spread evenly across it, as rays from afar do, and steadier than the extreme points, which jump by a
    ray's spacing as the view moves. The radius is the largest horizontal distance of a point from its
    centre, the half-height the largest vertical one."""
    centres = np.zeros((count, 3))
    sizes = np.zeros(count, np.int64)
    for i in range(points.shape[0]):
        k = labels[i]
        sizes[k] += 1
        for d in range(3):
            centres[k, d] += points[i, d]
    for k in range(count):
        for d in range(3):
            centres[k, d] /= max(sizes[k], 1)
    if push > 0.0:
        # the line of sight's horizontal direction (bx, by) / reach per cluster, and the spread across it
        bx = centres[:, 0] - origin[0]
        by = centres[:, 1] - origin[1]
        reach = np.sqrt(bx * bx + by * by)
        across = np.zeros(count)
        across2 = np.zeros(count)
        for i in range(points.shape[0]):
            k = labels[i]
            if reach[k] > 0.0:
                u = (-(points[i, 0] - origin[0]) * by[k] + (points[i, 1] - origin[1]) * bx[k]) / reach[k]
                across[k] += u
                across2[k] += u * u
        for k in range(count):
            if sizes[k] == 0:
                continue
            mean = across[k] / sizes[k]
            half = np.sqrt(3.0 * max(across2[k] / sizes[k] - mean * mean, 0.0))
            if reach[k] > 0.0 and reach[k] > half:
                centres[k, 0] += push * half * bx[k] / reach[k]
                centres[k, 1] += push * half * by[k] / reach[k]
    radii, half_heights = spread(points, labels, count, centres)
    return centres, sizes, radii, half_heights


@kernel
def span(points):
    """The points' (N, 3) largest extent along an axis (max - min; 0 for none), or -1 if a coordinate is not
    finite: one pass for the tracker's checks of its input."""
    out = 0.0
    for d in range(3):
        lo, hi = math.inf, -math.inf
        for i in range(points.shape[0]):
            x = points[i, d]
            if not math.isfinite(x):
                return -1.0
            lo = min(lo, x)
            hi = max(hi, x)
        if points.shape[0]:
            out = max(out, hi - lo)
    return out


@kernel
def split(points, labels, count, axes, radii, link):
    """Split, in `labels` (the points' (N, 3) clusters, `count` of them), every cluster that reaches two or more
    tracks between them; return the new number of labels. Track h is a vertical axis at axes[h] (x, y) of
    radius radii[h]; a point's gap to it is its horizontal distance to the axis less the radius, and it reaches
    the track within `link`. A cluster's tracks (its holders, in index order) take its points by least gap (the
    first holder at a tie); the points of the second holder on get new labels count, count + 1, ..., one per
    holder, cluster by cluster in label order (a label for each such holder even when it takes no point)."""
    n, m = points.shape[0], axes.shape[0]
    gap = np.empty((n, m))
    reach = np.zeros((count, m), np.bool_)       # which tracks each cluster reaches
    for i in range(n):
        for h in range(m):
            dx = points[i, 0] - axes[h, 0]
            dy = points[i, 1] - axes[h, 1]
            gap[i, h] = np.sqrt(dx * dx + dy * dy) - radii[h]
            if gap[i, h] <= link:
                reach[labels[i], h] = True
    # per cluster and track: the label its points get, -1 if not a holder (the first holder keeps the cluster's)
    new = np.full((count, m), -1, np.int64)
    holders = np.zeros(count, np.int64)
    total = count
    for c in range(count):
        for h in range(m):
            if reach[c, h]:
                holders[c] += 1
                new[c, h] = c if holders[c] == 1 else total
                total += 1 if holders[c] > 1 else 0
    for i in range(n):
        c = labels[i]
        if holders[c] < 2:
            continue
        best = -1
        for h in range(m):
            if new[c, h] >= 0 and (best < 0 or gap[i, h] < gap[i, best]):
                best = h
        labels[i] = new[c, best]
    return total


@kernel
def fit_circles(points, labels, count, centres, prior_radii, prior_share, origin, iterations):
    """Refine, in place, the horizontal centres (count, 3) of the clusters k with prior_radii[k] > 0 by fitting
    an upright cylinder's circle to their points: Gauss-Newton on (cx, cy, r), the points' residuals
    |p - c| - r, plus a prior pulling r toward prior_radii[k] with the weight of prior_share x the cluster's
    points (it holds r where a short arc leaves the curvature unknown). The start is the given centre. A fit
    is kept only if it is finite, its radius within (0, 2 prior), and its centre farther from `origin` than
    the points' centroid (a near side bulges toward the sensor); else the centre stays as given and the
    cluster's radius is 0. Returns the fitted radii (count,)."""
    sums = np.zeros((count, 9))      # J^T J (xx, xy, xr, yy, yr, rr) and J^T f (x, y, r) per cluster
    fit = np.zeros((count, 3))
    mean = np.zeros((count, 2))
    sizes = np.zeros(count)
    for i in range(points.shape[0]):
        k = labels[i]
        if k < count and prior_radii[k] > 0.0:
            sizes[k] += 1.0
            mean[k, 0] += points[i, 0]
            mean[k, 1] += points[i, 1]
    for k in range(count):
        fit[k, 0], fit[k, 1], fit[k, 2] = centres[k, 0], centres[k, 1], prior_radii[k]
        if sizes[k] > 0:
            mean[k, 0] /= sizes[k]
            mean[k, 1] /= sizes[k]
    for _ in range(iterations):
        sums[:, :] = 0.0
        for i in range(points.shape[0]):
            k = labels[i]
            if k >= count or prior_radii[k] <= 0.0:
                continue
            dx = points[i, 0] - fit[k, 0]
            dy = points[i, 1] - fit[k, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if d < 1e-9:
                continue
            jx, jy = -dx / d, -dy / d          # d f / d (cx, cy); d f / d r = -1
            f = d - fit[k, 2]
            sums[k, 0] += jx * jx
            sums[k, 1] += jx * jy
            sums[k, 2] -= jx
            sums[k, 3] += jy * jy
            sums[k, 4] -= jy
            sums[k, 5] += 1.0
            sums[k, 6] += jx * f
            sums[k, 7] += jy * f
            sums[k, 8] -= f
        for k in range(count):
            if prior_radii[k] <= 0.0 or sizes[k] < 3:
                continue
            w = prior_share * sizes[k]
            a, b, c = sums[k, 0], sums[k, 1], sums[k, 2]
            e, g, h = sums[k, 3], sums[k, 4], sums[k, 5] + w
            u, v, s = -sums[k, 6], -sums[k, 7], -(sums[k, 8] + w * (fit[k, 2] - prior_radii[k]))
            # the 3 x 3 symmetric system [[a, b, c], [b, e, g], [c, g, h]] step = (u, v, s), by Cramer's rule
            det = a * (e * h - g * g) - b * (b * h - g * c) + c * (b * g - e * c)
            if not abs(det) > 1e-12:
                fit[k, 2] = -1.0                 # singular: no fit
                continue
            sx = (u * (e * h - g * g) - b * (v * h - g * s) + c * (v * g - e * s)) / det
            sy = (a * (v * h - g * s) - u * (b * h - g * c) + c * (b * s - v * c)) / det
            sr = (a * (e * s - v * g) - b * (b * s - v * c) + u * (b * g - e * c)) / det
            fit[k, 0] += sx
            fit[k, 1] += sy
            fit[k, 2] += sr
    out = np.zeros(count)
    for k in range(count):
        r0 = prior_radii[k]
        if r0 <= 0.0 or sizes[k] < 3:
            continue
        r = fit[k, 2]
        near = (mean[k, 0] - origin[0]) ** 2 + (mean[k, 1] - origin[1]) ** 2
        far = (fit[k, 0] - origin[0]) ** 2 + (fit[k, 1] - origin[1]) ** 2
        if math.isfinite(fit[k, 0]) and math.isfinite(fit[k, 1]) and 0.0 < r < 2.0 * r0 and far > near:
            centres[k, 0], centres[k, 1] = fit[k, 0], fit[k, 1]
            out[k] = r
    return out


@kernel
def spread(points, labels, count, centres):
    """Per cluster k < count, around centres[k]: the largest horizontal distance of its points (radii) and the
    largest vertical one (half_heights)."""
    radii = np.zeros(count)
    half_heights = np.zeros(count)
    for i in range(points.shape[0]):
        k = labels[i]
        if k >= count:
            continue
        ex = points[i, 0] - centres[k, 0]
        ey = points[i, 1] - centres[k, 1]
        radii[k] = max(radii[k], np.sqrt(ex * ex + ey * ey))
        half_heights[k] = max(half_heights[k], abs(points[i, 2] - centres[k, 2]))
    return radii, half_heights


@kernel
def within(points, cylinders, out):
    """out[n] |= whether point n (N, 3) lies in one of the `cylinders` (M, 5) rows [x, y, z, radius,
    half_height]: horizontally within radius of (x, y) (np.hypot) and vertically within half_height of z. The
    vertical test comes first and the horizontal one is settled by the squares where they are clear of the
    radius by far more than rounding (np.hypot is within an ulp of the root, the sum of squares within two
    of the square): the same answers, the root taken only near and inside the cylinder."""
    for n in range(points.shape[0]):
        for c in range(cylinders.shape[0]):
            if not abs(points[n, 2] - cylinders[c, 2]) <= cylinders[c, 4]:
                continue
            dx = points[n, 0] - cylinders[c, 0]
            dy = points[n, 1] - cylinders[c, 1]
            r = cylinders[c, 3]
            if dx * dx + dy * dy > r * r * (1.0 + 1e-9):
                continue
            if np.hypot(dx, dy) <= r:
                out[n] = True
                break


@kernel
def associate(centres, predicted, gate):
    """Per cluster centre (C, 3), the index of its track among the tracks' `predicted` positions (T, 3), or -1:
    the pairs within `gate`, nearest first (ties in the order of cluster, then track), each cluster and each
    track taken once. Distances as numpy's norm sums them: x^2 + y^2, + z^2, then the root."""
    nc, nt = centres.shape[0], predicted.shape[0]
    distance = np.empty(nc * nt)
    for j in range(nc):
        for k in range(nt):
            dx = centres[j, 0] - predicted[k, 0]
            dy = centres[j, 1] - predicted[k, 1]
            dz = centres[j, 2] - predicted[k, 2]
            distance[j * nt + k] = np.sqrt(dx * dx + dy * dy + dz * dz)
    owner = np.full(nc, -1, np.int64)
    taken = np.zeros(nt, np.bool_)
    for flat in np.argsort(distance, kind="mergesort"):
        if distance[flat] > gate:
            break
        j, k = flat // nt, flat % nt
        if owner[j] < 0 and not taken[k]:
            owner[j] = k
            taken[k] = True
    return owner
