"""Kernels of the occupancy map (quadplan/perception/occupancy.py): rays walked through log-odds voxels.

Voxel (i, j, k) is the cube [lower + (i, j, k) x resolution, + resolution) of a box of `shape` voxels.
A segment from `start` to `end` is walked with Amanatides and Woo's 3-D DDA: from the voxel holding its
first point inside the box, step to whichever face it meets next (at a tie, an edge or a corner, step
every tied axis at once: the segment only touches the voxels beside it there). The parameter of each
axis's next face is accumulated (t += resolution / |d|, their tDelta): over a walk of n voxels it
drifts by n roundings (about 1e-13 m on an 8 m ray), and the walk costs a third less than recomputing it.

One scan updates each voxel at most once, and a return takes precedence over free space (OctoMap's
rule): the voxels holding this scan's returns are stamped first, the rays then clear the unstamped
voxels they cross (the end voxel excluded), and each stamped voxel takes one `hit`. So the result does
not depend on the order of the rays, and rays grazing a surface do not erase what other rays of the
same scan see on it. Log-odds are float32 in the map, updated in float64 and clamped; a voxel is
occupied when its log-odds exceed `occupied`.

The bookkeeping `state` (int64) is [version, occupied count, scan]: the version counts the scans that
changed the occupied set; stamps are 2 scan (a return) and 2 scan + 1 (done this scan). `columns` (int32,
(nx, ny)) counts the occupied voxels of each vertical column, so that the box cover visits only the columns
that hold some (a map is mostly empty: forest:0's 252,000 voxels hold about 900).
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import kernel

VERSION, COUNT, SCAN = range(3)
STATE_SIZE = 3


@kernel(inline=True)
def trace(lower, resolution, shape, start, end, voxels):
    """Write the flat indices (i ny + j) nz + k of the voxels the segment start -> end crosses inside the
    box, in order, into `voxels` (at least sum(shape) + 1 long); return (their count, whether `end` lies
    in the box: then the last voxel written is end's). The segment is clipped to the box (half-open: its
    upper faces are outside)."""
    t0, t1 = 0.0, 1.0
    inside = True
    for a in range(3):
        lo, hi = lower[a], lower[a] + shape[a] * resolution
        s, d = start[a], end[a] - start[a]
        if not (lo <= end[a] < hi):
            inside = False
        if d == 0.0:
            if not (lo <= s < hi):
                return 0, False
        else:
            inverse = 1.0 / d
            ta, tb = (lo - s) * inverse, (hi - s) * inverse
            t0 = max(t0, min(ta, tb))
            t1 = min(t1, max(ta, tb))
    if t0 > t1 or (t0 == t1 and not inside):
        return 0, False
    nx, ny, nz = shape[0], shape[1], shape[2]
    dx, dy, dz = end[0] - start[0], end[1] - start[1], end[2] - start[2]
    ix = _index(lower[0], resolution, nx, start[0] + t0 * dx)
    iy = _index(lower[1], resolution, ny, start[1] + t0 * dy)
    iz = _index(lower[2], resolution, nz, start[2] + t0 * dz)
    flat = (ix * ny + iy) * nz + iz
    last = -1                               # end's voxel, when it is inside
    if inside:
        last = ((_index(lower[0], resolution, nx, end[0]) * ny + _index(lower[1], resolution, ny, end[1])) * nz
                + _index(lower[2], resolution, nz, end[2]))
    sx, sy, sz = _sign(dx), _sign(dy), _sign(dz)
    vx, vy, vz = _inverse(dx), _inverse(dy), _inverse(dz)
    tx = _face(lower[0], resolution, ix, sx, start[0], vx)   # the parameter at the next face, per axis
    ty = _face(lower[1], resolution, iy, sy, start[1], vy)
    tz = _face(lower[2], resolution, iz, sz, start[2], vz)
    ex, ey, ez = resolution * abs(vx), resolution * abs(vy), resolution * abs(vz)   # the parameter from face to face
    count = 0
    while count < voxels.shape[0]:
        voxels[count] = flat
        count += 1
        if flat == last:
            break
        if tx < ty and tx < tz:
            if tx > t1:
                break
            ix, flat, tx = _advance(ix, sx, tx, ex, flat, ny * nz)
            if not 0 <= ix < nx:
                break
        elif ty < tz and ty < tx:
            if ty > t1:
                break
            iy, flat, ty = _advance(iy, sy, ty, ey, flat, nz)
            if not 0 <= iy < ny:
                break
        elif tz < tx and tz < ty:
            if tz > t1:
                break
            iz, flat, tz = _advance(iz, sz, tz, ez, flat, 1)
            if not 0 <= iz < nz:
                break
        else:                               # an edge or a corner: every tied axis steps
            t = min(tx, min(ty, tz))
            if t > t1:
                break
            if tx == t:
                ix, flat, tx = _advance(ix, sx, tx, ex, flat, ny * nz)
            if ty == t:
                iy, flat, ty = _advance(iy, sy, ty, ey, flat, nz)
            if tz == t:
                iz, flat, tz = _advance(iz, sz, tz, ez, flat, 1)
            if not (0 <= ix < nx and 0 <= iy < ny and 0 <= iz < nz):
                break
    if inside and voxels[count - 1] != last and count < voxels.shape[0]:
        voxels[count] = last                # an end within rounding of a face: its voxel is next to this
        count += 1
    return count, inside


@kernel(inline=True)
def _advance(index, step, face, delta, flat, stride):
    """One step along an axis: the new index, flat index and parameter at the next face."""
    return index + step, flat + step * stride, face + delta


@kernel(inline=True)
def _index(lower, resolution, n, x):
    """The index along one axis of the voxel holding coordinate x, clamped into [0, n)."""
    return min(max(int(math.floor((x - lower) / resolution)), 0), n - 1)


@kernel(inline=True)
def _sign(d):
    return 1 if d > 0.0 else (-1 if d < 0.0 else 0)


@kernel(inline=True)
def _inverse(d):
    return 1.0 / d if d != 0.0 else 0.0


@kernel(inline=True)
def _face(lower, resolution, index, step, s, inverse):
    """The parameter at which the segment s + t d leaves voxel `index` along one axis (inf if d = 0);
    `inverse` = 1 / d."""
    if step == 0:
        return math.inf
    return (lower + (index + (1 if step > 0 else 0)) * resolution - s) * inverse


@kernel(inline=True)
def _add(values, v, delta, low, high, occupied):
    """Add delta to flat voxel v's log-odds, clamped; return the change in the occupied count (-1, 0, 1)."""
    old = float(values[v])
    values[v] = min(max(old + delta, low), high)
    new = float(values[v])
    return (1 if new > occupied else 0) - (1 if old > occupied else 0)


@kernel
def integrate(logodds, stamps, state, columns, lower, resolution, origin, ends, hit, walk, miss_value, hit_value, low,
              high, occupied):
    """One scan: rays from `origin` to `ends` (n, 3), `hit` (n,) where a ray's end is a return, `walk` (n,)
    where the ray clears the free space before its end (else only its return counts). Updates `logodds`
    and `stamps` (the box's shape, C order), `state` and `columns`."""
    shape = np.empty(3, dtype=np.int64)
    for a in range(3):
        shape[a] = logodds.shape[a]
    voxels = np.empty(shape[0] + shape[1] + shape[2] + 1, dtype=np.int64)
    values, marks, counts = logodds.reshape(-1), stamps.reshape(-1), columns.reshape(-1)   # flat views
    nz = shape[2]
    cell = np.empty(3, dtype=np.int64)
    state[SCAN] += 1
    returned, done = 2 * state[SCAN], 2 * state[SCAN] + 1
    changes, flips = 0, False
    returns = np.full(ends.shape[0], -1, dtype=np.int64)    # each return's flat voxel, -1 outside the box
    for r in range(ends.shape[0]):          # stamp the returns' voxels
        if hit[r] and _cell(lower, resolution, shape, ends[r], cell):
            returns[r] = (cell[0] * shape[1] + cell[1]) * shape[2] + cell[2]
            marks[returns[r]] = returned
    for r in range(ends.shape[0]):          # clear the rest of each ray walked
        if not walk[r]:
            continue
        count, inside = trace(lower, resolution, shape, origin, ends[r], voxels)
        if inside:
            count -= 1                      # the end voxel: a return, or where the range ran out
        for n in range(count):
            v = voxels[n]
            if marks[v] < returned:
                marks[v] = done
                change = _add(values, v, miss_value, low, high, occupied)
                if change != 0:             # rare: most misses leave a voxel on its side (no division then)
                    counts[v // nz] += change
                    changes += change
                    flips = True
    for r in range(ends.shape[0]):          # one hit per stamped voxel
        v = returns[r]
        if v >= 0 and marks[v] == returned:
            marks[v] = done
            change = _add(values, v, hit_value, low, high, occupied)
            if change != 0:
                counts[v // nz] += change
                changes += change
                flips = True
    state[COUNT] += changes
    if flips:
        state[VERSION] += 1


@kernel(inline=True)
def _cell(lower, resolution, shape, point, cell):
    """Write the voxel holding `point` into `cell`; return whether it is in the box (NaN is not)."""
    for a in range(3):
        rel = (point[a] - lower[a]) / resolution
        if not (0.0 <= rel < shape[a]):
            return False
        cell[a] = min(int(math.floor(rel)), shape[a] - 1)
    return True


@kernel
def explains(logodds, lower, resolution, occupied, points, out):
    """out[n] = whether point n's voxel or one of its six face neighbours is occupied."""
    shape = np.empty(3, dtype=np.int64)
    for a in range(3):
        shape[a] = logodds.shape[a]
    cell = np.empty(3, dtype=np.int64)
    for n in range(points.shape[0]):
        out[n] = False
        if not _cell(lower, resolution, shape, points[n], cell):
            continue
        i, j, k = cell[0], cell[1], cell[2]
        found = logodds[i, j, k] > occupied
        for a in range(3):
            for s in (-1, 1):
                cell[a] += s
                if not found and 0 <= cell[a] < shape[a]:
                    found = logodds[cell[0], cell[1], cell[2]] > occupied
                cell[a] -= s
        out[n] = found


@kernel
def merge_boxes(logodds, occupied, columns, covered, boxes):
    """Cover the occupied voxels exactly by disjoint boxes, greedily: from each uncovered occupied
    voxel in turn (in memory order: z fastest), a run along x, grown in y while every voxel of its next
    row is occupied and uncovered, then in z likewise. `columns` (nx, ny): the occupied voxels per
    column, or any count that is 0 only where a column holds none (its voxels are not visited as
    seeds). `covered` (bool, the map's shape): scratch, all False on entry and left so (kept by the
    caller: zeroing a map-sized array each call cost an eighth of the cover of forest:0's map). Rows of
    `boxes` (at least the occupied count, 6) get the boxes' index ranges [i0, j0, k0, i1, j1, k1) (upper
    ends excluded); return their number."""
    nx, ny, nz = logodds.shape
    n = 0
    for i in range(nx):                     # seeds in memory order, in the columns that hold some
        for j in range(ny):
            if columns[i, j] == 0:
                continue
            for k in range(nz):
                if not logodds[i, j, k] > occupied or covered[i, j, k]:
                    continue
                i1 = i + 1
                while i1 < nx and not covered[i1, j, k] and logodds[i1, j, k] > occupied:
                    i1 += 1
                j1 = j + 1
                while j1 < ny and _uncovered_occupied(logodds, covered, occupied, i, i1, j1, j1 + 1, k, k + 1):
                    j1 += 1
                k1 = k + 1
                while k1 < nz and _uncovered_occupied(logodds, covered, occupied, i, i1, j, j1, k1, k1 + 1):
                    k1 += 1
                _mark(covered, i, i1, j, j1, k, k1, True)
                boxes[n, 0] = i
                boxes[n, 1] = j
                boxes[n, 2] = k
                boxes[n, 3] = i1
                boxes[n, 4] = j1
                boxes[n, 5] = k1
                n += 1
    for b in range(n):
        _mark(covered, boxes[b, 0], boxes[b, 3], boxes[b, 1], boxes[b, 4], boxes[b, 2], boxes[b, 5], False)
    return n


@kernel(inline=True)
def _mark(covered, i0, i1, j0, j1, k0, k1, value):
    """Set the block [i0, i1) x [j0, j1) x [k0, k1) of `covered` to `value`."""
    for i in range(i0, i1):
        for j in range(j0, j1):
            for k in range(k0, k1):
                covered[i, j, k] = value


@kernel(inline=True)
def _uncovered_occupied(logodds, covered, occupied, i0, i1, j0, j1, k0, k1):
    """Is every voxel of the block occupied and not yet covered?"""
    for k in range(k0, k1):
        for j in range(j0, j1):
            for i in range(i0, i1):
                if covered[i, j, k] or not logodds[i, j, k] > occupied:
                    return False
    return True
