"""The grid planners' inner loops: footprint marking, line of sight, path checks, A*, Theta*, D* Lite.

quadplan/planners/grid.py documents the grid (cells, moves, the line of sight rule, the marking) and
astar.py, thetastar.py and dstar_lite.py the searches; this module is their arithmetic, over numpy
arrays and scalars, so that it runs compiled (numba) or interpreted (the reference) alike.

Grids are 2-D bool arrays `blocked[i, j]`; the searches number cell (i, j) by the flat index
i * ny + j, so the order of flat indices is the order of (i, j) tuples (D* Lite's ties).

Open lists are one indexed binary heap: a vertex sits in it at most once, with its current key, a
row (k1, k2, k3) of `keys` compared lexicographically; `verts` holds the vertices in heap order and
`pos[v]` v's place (-1: not queued). Heap functions return the new number of entries. A* and
Theta* follow a lazy-deletion heap, which pops a vertex at its *smallest* pushed entry, by keeping
min(old key, new key) (`heap_push_min`); k3 is the push counter there and the vertex in D* Lite.

Footprints are rows of `FOOTPRINT` floats (see `planners.grid.footprint_args`); `footprint_setup`
derives the sweep samples and the windows, a row of `SETUP` floats.
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import kernel

# planners.grid.SQRT2: sqrt(2) rounded to 30 fractional bits (dyadic: sums of move costs are exact).
SQRT2 = 1518500250.0 / 1073741824.0
# planners.grid.MOVES: 4 orthogonal moves first, then the 4 diagonals.
MDI = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
MDJ = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)
COST = np.array([1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2])
INF = math.inf

# A footprint row: is_box, position, velocity, sweep horizon, radius, half sizes, cos and sin of the
# yaw, reach (bounding radius + inflation), inflation.
BOX, PX, PY, VX, VY, HORIZON, RADIUS, HX, HY, COS, SIN, REACH, INFLATION = range(13)
FOOTPRINT = 13
# Its setup row: sweep samples after the first (t = np.linspace(0, horizon, n + 1)[1:]) and their
# step, squared reach and a disc's certainly-inside radius with margins, whether the two samples
# around a cell's projection on the sweep settle it (and 1 / (|v|^2 step) to find them), and the
# window of cells all samples can reach [I0, I1) x [J0, J1).
N, STEP, REACH2, INNER2, SWEPT, INV, I0, I1, J0, J1 = range(10)
SETUP = 10
MAX_SWEPT_SAMPLES = 4096


# -- distances ---------------------------------------------------------------------------------------


@kernel(inline=True)
def octile(ai, aj, bi, bj):
    """The exact 8-connected cost between two cells on an empty grid, in cells."""
    dx, dy = abs(ai - bi), abs(aj - bj)
    return max(dx, dy) + (SQRT2 - 1.0) * min(dx, dy)


@kernel(inline=True)
def euclid(ai, aj, bi, bj):
    """Straight-line distance in cells: the square root of an exact integer, correctly rounded."""
    dx, dy = ai - bi, aj - bj
    return math.sqrt(float(dx * dx + dy * dy))


@kernel(inline=True)
def can_move(blocked, i, j, m):
    """Whether move m out of the free cell (i, j) is legal: into a free cell, cutting no corner."""
    nx, ny = blocked.shape
    a, b = i + MDI[m], j + MDJ[m]
    return 0 <= a < nx and 0 <= b < ny and not blocked[a, b] and (m < 4 or not (blocked[a, j] or blocked[i, b]))


# -- the indexed heap --------------------------------------------------------------------------------


@kernel(inline=True)
def key_less(a1, b1, c1, a2, b2, c2):
    if a1 != a2:
        return a1 < a2
    if b1 != b2:
        return b1 < b2
    return c1 < c2


@kernel(inline=True)
def _move(keys, verts, pos, dst, src):
    keys[dst, 0], keys[dst, 1], keys[dst, 2] = keys[src, 0], keys[src, 1], keys[src, 2]
    verts[dst] = verts[src]
    pos[verts[dst]] = dst


@kernel(inline=True)
def _place(keys, verts, pos, k, a, b, c, v):
    keys[k, 0], keys[k, 1], keys[k, 2] = a, b, c
    verts[k] = v
    pos[v] = k


@kernel(inline=True)
def sift_up(keys, verts, pos, k):
    a, b, c, v = keys[k, 0], keys[k, 1], keys[k, 2], verts[k]
    while k > 0:
        p = (k - 1) // 2
        if not key_less(a, b, c, keys[p, 0], keys[p, 1], keys[p, 2]):
            break
        _move(keys, verts, pos, k, p)
        k = p
    _place(keys, verts, pos, k, a, b, c, v)


@kernel(inline=True)
def sift_down(keys, verts, pos, n, k):
    a, b, c, v = keys[k, 0], keys[k, 1], keys[k, 2], verts[k]
    while True:
        m = 2 * k + 1
        if m >= n:
            break
        if m + 1 < n and key_less(keys[m + 1, 0], keys[m + 1, 1], keys[m + 1, 2], keys[m, 0], keys[m, 1], keys[m, 2]):
            m += 1
        if not key_less(keys[m, 0], keys[m, 1], keys[m, 2], a, b, c):
            break
        _move(keys, verts, pos, k, m)
        k = m
    _place(keys, verts, pos, k, a, b, c, v)


@kernel(inline=True)
def heap_set(keys, verts, pos, n, v, a, b, c):
    """Insert v with key (a, b, c), or give the queued v this key."""
    k = pos[v]
    if k < 0:
        _place(keys, verts, pos, n, a, b, c, v)
        sift_up(keys, verts, pos, n)
        return n + 1
    up = key_less(a, b, c, keys[k, 0], keys[k, 1], keys[k, 2])
    keys[k, 0], keys[k, 1], keys[k, 2] = a, b, c
    if up:
        sift_up(keys, verts, pos, k)
    else:
        sift_down(keys, verts, pos, n, k)
    return n


@kernel(inline=True)
def heap_push_min(keys, verts, pos, n, v, a, b, c):
    """Insert v, or lower its key to min(current, key): where a lazy-deletion heap would pop it."""
    k = pos[v]
    if k < 0 or key_less(a, b, c, keys[k, 0], keys[k, 1], keys[k, 2]):
        return heap_set(keys, verts, pos, n, v, a, b, c)
    return n


@kernel(inline=True)
def heap_remove(keys, verts, pos, n, v):
    k = pos[v]
    if k < 0:
        return n
    pos[v] = -1
    n -= 1
    if n == k:
        return n
    _move(keys, verts, pos, k, n)     # the last entry fills the hole, then finds its place
    moved = verts[k]
    sift_up(keys, verts, pos, k)
    sift_down(keys, verts, pos, n, pos[moved])
    return n


@kernel
def new_heap(size):
    """keys, verts, pos of an empty heap for vertices 0 .. size - 1."""
    return np.empty((size, 3)), np.empty(size, dtype=np.int64), np.full(size, -1, dtype=np.int64)


# -- line of sight and the path checks ---------------------------------------------------------------


@kernel
def occupied(blocked, fps, setup, res, i, j):
    """Whether cell (i, j) is blocked, or would be once the footprints `fps` were marked."""
    if blocked[i, j]:
        return True
    nx, ny = blocked.shape
    for k in range(fps.shape[0]):  # noqa: SIM110 - loops, not generators, in kernels
        if footprint_blocks(fps[k], setup[k], res, nx, ny, i, j):
            return True
    return False


@kernel(inline=True)
def walk_start(x, y, x1, y1):
    """The supercover walk from (x, y) to (x1, y1) (planners.grid.OccupancyGrid.line_of_sight): the
    segment crosses the next vertical cell boundary after (2k + 1) / (2 dx) of its length and the
    next horizontal one after (2m + 1) / (2 dy); `err` compares the two. (dx, dy, sx, sy, err)"""
    dx, dy = abs(x1 - x), abs(y1 - y)
    return dx, dy, 1 if x1 > x else -1, 1 if y1 > y else -1, dx - dy


@kernel(inline=True)
def walk_step(x, y, err, dx, dy, sx, sy):
    """The walk's next cell and err, and whether it steps diagonally through a corner (on a tie)."""
    if err > 0:
        return x + sx, y, err - 2 * dy, False
    if err < 0:
        return x, y + sy, err + 2 * dx, False
    return x + sx, y + sy, err + 2 * dx - 2 * dy, True


@kernel(inline=True)
def line_of_sight(blocked, x, y, x1, y1, check_start):
    """Whether every cell the segment between the centres of (x, y) and (x1, y1) touches is free; at
    a corner both cells beside it must be."""
    nx, ny = blocked.shape
    if not (0 <= x < nx and 0 <= y < ny and 0 <= x1 < nx and 0 <= y1 < ny) or (check_start and blocked[x, y]):
        return False
    dx, dy, sx, sy, err = walk_start(x, y, x1, y1)
    while x != x1 or y != y1:
        a, b, err, corner = walk_step(x, y, err, dx, dy, sx, sy)
        if (corner and (blocked[a, y] or blocked[x, b])) or blocked[a, b]:
            return False
        x, y = a, b
    return True


@kernel
def line_of_sight_among(blocked, fps, setup, res, x, y, x1, y1, check_start):
    """line_of_sight through the cells `occupied` answers for (the footprints marked); a walk of its
    own, as the plain one is Theta*'s inner loop."""
    nx, ny = blocked.shape
    if not (0 <= x < nx and 0 <= y < ny and 0 <= x1 < nx and 0 <= y1 < ny) or (
            check_start and occupied(blocked, fps, setup, res, x, y)):
        return False
    dx, dy, sx, sy, err = walk_start(x, y, x1, y1)
    while x != x1 or y != y1:
        a, b, err, corner = walk_step(x, y, err, dx, dy, sx, sy)
        if (corner and (occupied(blocked, fps, setup, res, a, y) or occupied(blocked, fps, setup, res, x, b))
                or occupied(blocked, fps, setup, res, a, b)):
            return False
        x, y = a, b
    return True


@kernel
def path_blocked_among(blocked, res, cells, first, fps):
    """Whether some segment cells[k] -> cells[k + 1], k >= first, lost line of sight on `blocked` with
    the footprints marked (without marking them); the start of the first segment is not judged (the
    robot may sit in the margin)."""
    nx, ny = blocked.shape
    setup = np.empty((fps.shape[0], SETUP))
    for k in range(fps.shape[0]):
        footprint_setup(fps[k], res, nx, ny, setup[k])
    for k in range(max(first, 0), cells.shape[0] - 1):
        if not line_of_sight_among(blocked, fps, setup, res, cells[k, 0], cells[k, 1], cells[k + 1, 0],
                                   cells[k + 1, 1], k > first):
            return True
    return False


@kernel
def world_path(cells, res, sx, sy, gx, gy, out):
    """out (n + 2, 2): (sx, sy), the centres of the n `cells` ((cell + 0.5) x res, as OccupancyGrid.centres),
    then (gx, gy): the path the follower flies."""
    n = cells.shape[0]
    out[0, 0], out[0, 1] = sx, sy
    for k in range(n):
        out[k + 1, 0] = (float(cells[k, 0]) + 0.5) * res
        out[k + 1, 1] = (float(cells[k, 1]) + 0.5) * res
    out[n + 1, 0], out[n + 1, 1] = gx, gy


@kernel
def nearest_free(blocked, ci, cj):
    """The free cell nearest to (ci, cj) in squared cell distance, the first in row-major order among
    equals (np.argmin over np.argwhere), or (-1, -1) when every cell is blocked."""
    nx, ny = blocked.shape
    best, bi, bj = -1, -1, -1
    for i in range(nx):
        di2 = (i - ci) * (i - ci)
        if best >= 0 and di2 >= best:
            continue    # no cell of this row can be nearer
        for j in range(ny):
            d2 = di2 + (j - cj) * (j - cj)
            if (best < 0 or d2 < best) and not blocked[i, j]:
                best, bi, bj = d2, i, j
    return bi, bj


# -- footprint marking ---------------------------------------------------------------------------------


@kernel(inline=True)
def first_centre(v, res, n, right):
    """np.searchsorted(centres, v, side="right" if right else "left") on the cell centres
    (i + 0.5) res, i < n: found from a guess, then by the same comparisons on the exact centres."""
    guess = math.ceil(v / res - 0.5) if v == v else 0.0     # NaN -> 0
    i = 0 if not guess >= 0.0 else (n if guess > n else int(guess))
    while i > 0 and not ((i - 1 + 0.5) * res <= v if right else (i - 1 + 0.5) * res < v):
        i -= 1
    while i < n and ((i + 0.5) * res <= v if right else (i + 0.5) * res < v):
        i += 1
    return i


@kernel(inline=True)
def sample_centre(f, n, step, k):
    """The centre of sweep sample k (0: the observed position; n: at the horizon)."""
    if k == 0:
        return f[PX], f[PY]
    if k == n:
        t = f[HORIZON]
    elif step == 0.0:
        t = k / n * f[HORIZON]
    else:
        t = k * step
    return f[PX] + t * f[VX], f[PY] + t * f[VY]


@kernel(inline=True)
def within(f, dx, dy):
    """The reference's formula: the signed distance from (dx, dy) off a sample's centre to the
    footprint (geometry.rect_distance, geometry.disc_distance) is below the inflation."""
    if f[BOX] != 0.0:
        lx = abs(f[COS] * dx + f[SIN] * dy) - f[HX]
        ly = abs(-f[SIN] * dx + f[COS] * dy) - f[HY]
        outside = np.hypot(lx if lx > 0.0 else 0.0, ly if ly > 0.0 else 0.0)
        m = lx if lx > ly else ly
        d = outside + (m if m < 0.0 else 0.0)
    else:
        d = np.hypot(dx, dy) - f[RADIUS]
    return d < f[INFLATION]


@kernel
def footprint_setup(f, res, nx, ny, out):
    """Fill the setup row `out` of footprint `f` on an (nx, ny) grid of cell size `res`."""
    reach, horizon = f[REACH], f[HORIZON]
    speed = np.hypot(f[VX], f[VY])
    n, step = 0, 0.0
    if horizon > 0 and speed > 0:
        n = int(math.ceil(speed * horizon / (0.5 * res)))
        step = horizon / n      # np.linspace: k * step, the last one exact
    box = f[BOX] != 0.0
    ri = f[RADIUS] + f[INFLATION]
    v2 = f[VX] * f[VX] + f[VY] * f[VY]
    scale = 1.0 + abs(f[PX]) + abs(f[PY]) + (abs(f[VX]) + abs(f[VY])) * horizon
    # (reach well above the rounding of the coordinates: an accepted cell is inside the window)
    swept = not box and 1 <= n <= MAX_SWEPT_SAMPLES and step > 0.0 and v2 > 0.0 and reach > 1e-6 * scale
    out[N], out[STEP] = n, step
    out[REACH2] = reach * reach * (1.0 + 1e-9)
    out[INNER2] = -1.0 if box else ri * ri * (1.0 - 1e-9)
    out[SWEPT] = 1.0 if swept else 0.0
    out[INV] = 1.0 / (v2 * step) if swept else 0.0
    # sample coordinates are monotone in t: the windows of the two ends bound all the others
    px, py = f[PX], f[PY]
    x1, y1 = sample_centre(f, n, step, n)
    out[I0] = first_centre((px if px < x1 else x1) - reach, res, nx, False)
    out[I1] = first_centre((px if px > x1 else x1) + reach, res, nx, True)
    out[J0] = first_centre((py if py < y1 else y1) - reach, res, ny, False)
    out[J1] = first_centre((py if py > y1 else y1) + reach, res, ny, True)


@kernel(inline=True)
def sample_blocks(f, n, step, res, nx, ny, k, i, j):
    """Whether sample k blocks cell (i, j) in the reference: inside its window and within inflation."""
    cx, cy = sample_centre(f, n, step, k)
    reach = f[REACH]
    if (i < first_centre(cx - reach, res, nx, False) or i >= first_centre(cx + reach, res, nx, True)
            or j < first_centre(cy - reach, res, ny, False) or j >= first_centre(cy + reach, res, ny, True)):
        return False
    return within(f, (i + 0.5) * res - cx, (j + 0.5) * res - cy)


@kernel(inline=True)
def sweep_sample(f, inv, n, x, y):
    """The sweep sample just below the projection of (x, y) on the sweep line, clamped to [0, n - 1]: it or the
    next one is the nearest (`swept_settles`)."""
    kf = math.floor(((x - f[PX]) * f[VX] + (y - f[PY]) * f[VY]) * inv)
    return 0 if kf < 0.0 else (n - 1 if kf > n - 1 else int(kf))


@kernel(inline=True)
def settles(x, y, ax, ay, bx, by, reach2, inner2):
    """1: (x, y) is blocked by the nearer of samples (ax, ay) and (bx, by), 0: not, -1: on the rim (`swept_settles`)."""
    best, d2 = (x - ax) * (x - ax) + (y - ay) * (y - ay), (x - bx) * (x - bx) + (y - by) * (y - by)
    if d2 < best:
        best = d2
    if best > reach2:
        return 0
    if best < inner2:
        return 1
    return -1


@kernel(inline=True)
def swept_settles(f, s, res, i, j):
    """A swept disc: the squared distance to the samples is convex along the sweep, so the nearest
    sample to cell (i, j) is one of the two around its projection on the sweep line. 1: blocked, 0:
    not, -1: on the rim (within the margins), for every sample to decide exactly."""
    n, step = int(s[N]), s[STEP]
    x, y = (i + 0.5) * res, (j + 0.5) * res
    k = sweep_sample(f, s[INV], n, x, y)
    ax, ay = sample_centre(f, n, step, k)
    bx, by = sample_centre(f, n, step, k + 1)
    return settles(x, y, ax, ay, bx, by, s[REACH2], s[INNER2])


@kernel(inline=True)
def footprint_blocks(f, s, res, nx, ny, i, j):
    """Whether marking footprint `f` (setup `s`) on an (nx, ny) grid blocks cell (i, j): mark()'s
    decision for one cell."""
    if i < s[I0] or i >= s[I1] or j < s[J0] or j >= s[J1]:
        return False
    if s[SWEPT] != 0.0:
        settled = swept_settles(f, s, res, i, j)
        if settled >= 0:
            return settled == 1
    n, step = int(s[N]), s[STEP]
    for m in range(n + 1):  # noqa: SIM110 - loops, not generators, in kernels
        if sample_blocks(f, n, step, res, nx, ny, m, i, j):
            return True
    return False


@kernel
def mark(blocked, res, fps):
    """Block every cell whose centre is closer than the inflation to a footprint of `fps` at its
    observed position or a sweep sample (planners.grid.OccupancyGrid.mark).

    Cells already blocked are not evaluated again (the result is an or). Squared distances with a
    relative margin of 1e-9, far wider than any rounding, settle most cells without the exact formula:
    beyond the reach of a sample a cell cannot be blocked by it, and well inside a disc's inflated
    radius it is; only the cells in between are judged by the reference's formula."""
    nx, ny = blocked.shape
    s = np.empty(SETUP)
    samples = np.empty((2, 64))             # a swept disc's sample centres, grown as needed
    for q in range(fps.shape[0]):
        f = fps[q]
        footprint_setup(f, res, nx, ny, s)
        n, step, reach, reach2, inner2 = int(s[N]), s[STEP], f[REACH], s[REACH2], s[INNER2]
        if s[SWEPT] != 0.0:
            # A cell is blocked only within `reach` of a sample on both axes (footprint_blocks), so each row
            # visits the columns of the samples within reach of it, plus a cell of slack for rounding.
            px, py, vx, vy, horizon, slack = f[PX], f[PY], f[VX], f[VY], f[HORIZON], reach + res
            j0, j1, inv = int(s[J0]), int(s[J1]), s[INV]
            if samples.shape[1] < n + 1:
                samples = np.empty((2, n + 1))
            sx, sy = samples[0], samples[1]
            for m in range(n + 1):
                sx[m], sy[m] = sample_centre(f, n, step, m)
            for i in range(int(s[I0]), int(s[I1])):
                x = (i + 0.5) * res
                lo, hi = 0.0, horizon           # the times whose sample is within `slack` of x across
                if vx != 0.0:
                    ta, tb = (x - slack - px) / vx, (x + slack - px) / vx
                    lo, hi = max(lo, min(ta, tb)), min(hi, max(ta, tb))
                    if lo > hi:
                        continue
                elif abs(x - px) > slack:
                    continue
                ya, yb = py + lo * vy, py + hi * vy
                ja = max(j0, int(math.floor((min(ya, yb) - slack) / res - 0.5)))
                jb = min(j1, int(math.ceil((max(ya, yb) + slack) / res - 0.5)) + 1)
                for j in range(ja, jb):
                    if blocked[i, j]:
                        continue
                    y = (j + 0.5) * res         # swept_settles, the samples' centres looked up
                    k = sweep_sample(f, inv, n, x, y)
                    settled = settles(x, y, sx[k], sy[k], sx[k + 1], sy[k + 1], reach2, inner2)
                    if settled == 1:
                        blocked[i, j] = True
                    elif settled < 0:
                        for m in range(n + 1):  # on the rim: every sample, exactly
                            if sample_blocks(f, n, step, res, nx, ny, m, i, j):
                                blocked[i, j] = True
                                break
            continue
        for k in range(n + 1):
            cx, cy = sample_centre(f, n, step, k)
            i0, i1 = first_centre(cx - reach, res, nx, False), first_centre(cx + reach, res, nx, True)
            j0, j1 = first_centre(cy - reach, res, ny, False), first_centre(cy + reach, res, ny, True)
            for i in range(i0, i1):
                dx = (i + 0.5) * res - cx
                for j in range(j0, j1):
                    if blocked[i, j]:
                        continue
                    dy = (j + 0.5) * res - cy
                    d2 = dx * dx + dy * dy
                    if d2 > reach2:
                        continue
                    if d2 < inner2 or within(f, dx, dy):
                        blocked[i, j] = True


# -- A* and Theta* -----------------------------------------------------------------------------------


@kernel
def summed_area(blocked, sat):
    """Fill sat[i, j] (nx + 1, ny + 1) with the number of blocked cells in blocked[:i, :j]."""
    nx, ny = blocked.shape
    for j in range(ny + 1):
        sat[0, j] = 0
    for i in range(nx):
        run = 0
        sat[i + 1, 0] = 0
        for j in range(ny):
            run += 1 if blocked[i, j] else 0
            sat[i + 1, j + 1] = sat[i, j + 1] + run


@kernel(inline=True)
def los_boxed(blocked, sat, x, y, x1, y1):
    """line_of_sight, at once when no cell of the segment's bounding box is blocked (the walk never
    leaves the box, so it would find none either)."""
    i0, i1, j0, j1 = min(x, x1), max(x, x1), min(y, y1), max(y, y1)
    if sat[i1 + 1, j1 + 1] - sat[i0, j1 + 1] - sat[i1 + 1, j0] + sat[i0, j0] == 0:
        return True
    return line_of_sight(blocked, x, y, x1, y1, True)


@kernel
def trace(parent, start, goal, ny):
    """The cells from start to goal following parent pointers, (n, 2)."""
    n, u = 1, goal
    while u != start:
        u = parent[u]
        n += 1
    cells = np.empty((n, 2), dtype=np.int64)
    u = goal
    for k in range(n - 1, -1, -1):
        cells[k, 0], cells[k, 1] = u // ny, u % ny
        u = parent[u]
    return cells


@kernel
def search_space(nx, ny):
    """grid_search's work arrays for an (nx, ny) grid, kept from one search to the next: g, parent,
    closed, `seen` (the number of the search that last touched each vertex: its g, parent, closed
    and queue place hold only then, so nothing is cleared per search), the heap, Theta*'s table."""
    size = nx * ny
    keys, verts, pos = new_heap(size)
    return (np.empty(size), np.empty(size, dtype=np.int64), np.empty(size, dtype=np.bool_),
            np.zeros(size, dtype=np.int64), keys, verts, pos, np.empty((nx + 1, ny + 1), dtype=np.int64))


@kernel(inline=True)
def touch(g, closed, seen, pos, search, v):
    """v seen by this search: unvisited unless it was already."""
    if seen[v] != search:
        seen[v] = search
        g[v] = INF
        closed[v] = False
        pos[v] = -1


@kernel
def grid_search(blocked, si, sj, ti, tj, theta, g, parent, closed, seen, keys, verts, pos, sat, search):
    """A* (planners.astar.astar: keys (f, -g, push counter)), or with `theta` Theta*
    (planners.thetastar.theta_star: keys (f, 0, push counter)), in the work arrays of `search_space`
    as search number `search` (> 0, a new one each time). (cells (n, 2), cost in cells), or an empty
    (0, 2) array and inf when the goal is unreachable or either end is blocked."""
    nx, ny = blocked.shape
    if not (0 <= si < nx and 0 <= sj < ny and 0 <= ti < nx and 0 <= tj < ny) or blocked[si, sj] or blocked[ti, tj]:
        return np.empty((0, 2), dtype=np.int64), INF
    start, goal = si * ny + sj, ti * ny + tj
    if theta:
        summed_area(blocked, sat)
    touch(g, closed, seen, pos, search, start)
    g[start] = 0.0
    parent[start] = start
    tie = 0
    n = heap_set(keys, verts, pos, 0, start, euclid(si, sj, ti, tj) if theta else octile(si, sj, ti, tj), 0.0, tie)
    while n > 0:
        u = verts[0]
        n = heap_remove(keys, verts, pos, n, u)
        if u == goal:
            return trace(parent, start, goal, ny), g[goal]
        closed[u] = True
        ui = u // ny                        # (a remainder is a second division: a product is not)
        uj = u - ui * ny
        pu = parent[u]
        pi = pu // ny
        pj = pu - pi * ny
        legal = legal_moves(blocked, ui, uj)   # can_move for the eight moves, from one look at the 3 x 3
        for m in range(8):
            if not (legal >> m) & 1:
                continue
            a, b = ui + MDI[m], uj + MDJ[m]
            t = a * ny + b
            touch(g, closed, seen, pos, search, t)
            if closed[t]:
                continue
            src, gt = u, g[u] + COST[m]
            # Theta*: path 2 (through the parent of u) when visible, else path 1 (the grid edge). When
            # neither would lower g(t) the line of sight changes nothing: not asked.
            if theta and pu != u:
                g2 = g[pu] + euclid(pi, pj, a, b)
                if g2 >= g[t] and gt >= g[t]:
                    continue
                if los_boxed(blocked, sat, pi, pj, a, b):
                    src, gt = pu, g2
            if gt < g[t]:
                g[t] = gt
                parent[t] = src
                tie += 1
                if theta:
                    n = heap_push_min(keys, verts, pos, n, t, gt + euclid(a, b, ti, tj), 0.0, tie)
                else:
                    n = heap_push_min(keys, verts, pos, n, t, gt + octile(a, b, ti, tj), -gt, tie)
    return np.empty((0, 2), dtype=np.int64), INF


# -- D* Lite -------------------------------------------------------------------------------------------
# The state of planners.dstar_lite.DStarLite: its copy of the occupancy `cells`, g and rhs (flat),
# the queue U (keys (k1, k2, vertex)), `near[u]`: the vertices of u's 3 x 3 neighbourhood (u too)
# with a finite g, and `mark`, stamps of the vertices an update has collected.


def _move_masks() -> np.ndarray:
    """MOVE_MASK[p]: the legal moves out of a cell as bits in MOVES order, from its 3 x 3
    neighbourhood's blocked cells as bits (di + 1) * 3 + (dj + 1); none out of a blocked cell."""
    masks = np.zeros(512, dtype=np.int64)
    for p in range(512):
        if p >> 4 & 1:
            continue
        for k in range(8):
            target, side_i, side_j = (MDI[k] + 1) * 3 + MDJ[k] + 1, (MDI[k] + 1) * 3 + 1, 3 + MDJ[k] + 1
            if not p >> target & 1 and (k < 4 or not (p >> side_i & 1 or p >> side_j & 1)):
                masks[p] |= 1 << k
    return masks


MOVE_MASK = _move_masks()


@kernel(inline=True)
def legal_moves(cells, i, j):
    """The legal moves out of (i, j) as MOVES bits, outside the grid counting as blocked."""
    nx, ny = cells.shape
    p = 0
    for di in range(-1, 2):
        for dj in range(-1, 2):
            a, b = i + di, j + dj
            if not (0 <= a < nx and 0 <= b < ny) or cells[a, b]:
                p |= 1 << ((di + 1) * 3 + dj + 1)
    return MOVE_MASK[p]


@kernel(inline=True)
def dkey(g, rhs, s, i, j, si, sj, km):
    """DStarLite.key of vertex s = cell (i, j), the start at (si, sj): (k1, the underconsistent first
    and then towards the larger g, the vertex). (Cells come with their row and column: the searches
    divide a flat index once.)"""
    m = min(g[s], rhs[s])
    k2 = -INF if g[s] < rhs[s] else -m
    return m + octile(si, sj, i, j) + km, k2, float(s)


@kernel(inline=True)
def best_rhs(cells, g, i, j):
    """min over the successors s' of cell (i, j) of c(u, s') + g(s')."""
    ny = cells.shape[1]
    best = INF
    if cells[i, j]:
        return best
    for m in range(8):
        if can_move(cells, i, j, m):
            best = min(best, COST[m] + g[(i + MDI[m]) * ny + j + MDJ[m]])
    return best


@kernel(inline=True)
def set_g(g, near, u, v, ny):
    """g(u) = v, keeping `near` (g going finite or infinite counts in the 3 x 3 neighbourhood)."""
    was, now = g[u] != INF, v != INF
    g[u] = v
    if was == now:
        return
    nx = near.shape[0] // ny
    i, j = u // ny, u % ny
    for a in range(max(i - 1, 0), min(i + 2, nx)):
        for b in range(max(j - 1, 0), min(j + 2, ny)):
            near[a * ny + b] += 1 if now else -1


@kernel(inline=True)
def update_vertex(keys, verts, pos, n, g, rhs, u, i, j, si, sj, km):
    if g[u] != rhs[u]:
        k1, k2, k3 = dkey(g, rhs, u, i, j, si, sj, km)
        return heap_set(keys, verts, pos, n, u, k1, k2, k3)
    return heap_remove(keys, verts, pos, n, u)


@kernel
def compute_shortest_path(cells, g, rhs, near, keys, verts, pos, n, start, goal, km):
    """DStarLite.compute_shortest_path; returns the queue's new size."""
    nx, ny = cells.shape
    si, sj = start // ny, start % ny
    while n > 0:
        u = verts[0]
        i, j = u // ny, u % ny
        a_old, b_old = keys[0, 0], keys[0, 1]
        a_start, b_start, _ = dkey(g, rhs, start, si, sj, si, sj, km)
        if not ((a_old < a_start or (a_old == a_start and b_old < b_start)) or rhs[start] > g[start]):
            break
        a_new, b_new, c_new = dkey(g, rhs, u, i, j, si, sj, km)
        if a_old < a_new or (a_old == a_new and b_old < b_new):
            n = heap_set(keys, verts, pos, n, u, a_new, b_new, c_new)
            continue
        overconsistent = g[u] > rhs[u]
        g_old = g[u]
        set_g(g, near, u, rhs[u] if overconsistent else INF, ny)
        if overconsistent:
            n = heap_remove(keys, verts, pos, n, u)
        if not cells[i, j]:
            for m in range(8):
                a, b = i + MDI[m], j + MDJ[m]
                s = a * ny + b
                if not can_move(cells, i, j, m) or s == goal:
                    continue
                c = COST[m]
                if overconsistent:
                    # A neighbour whose rhs stays keeps its queue state and key (a lower bound).
                    if c + g[u] < rhs[s]:
                        rhs[s] = c + g[u]
                        n = update_vertex(keys, verts, pos, n, g, rhs, s, a, b, si, sj, km)
                elif rhs[s] == c + g_old:
                    rhs[s] = best_rhs(cells, g, a, b)
                    n = update_vertex(keys, verts, pos, n, g, rhs, s, a, b, si, sj, km)
        if not overconsistent:
            # rhs(u) does not depend on g(u) (no self loops): only its queue state changes.
            n = update_vertex(keys, verts, pos, n, g, rhs, u, i, j, si, sj, km)
    return n


@kernel
def changed_cells(cells, new):
    """The flat indices of the cells where `new` differs from `cells`, in order; 8 equal cells at a
    time are skipped as one 64-bit word (bools are 0 or 1)."""
    old_flat, new_flat = cells.reshape(-1), new.reshape(-1)
    size = old_flat.shape[0]
    words = size // 8
    old_words, new_words = old_flat[:8 * words].view(np.uint64), new_flat[:8 * words].view(np.uint64)
    out = np.empty(size, dtype=np.int64)
    n = 0
    for w in range(words + 1):
        if w < words and old_words[w] == new_words[w]:
            continue
        for u in range(8 * w, min(8 * w + 8, size)):
            if old_flat[u] != new_flat[u]:
                out[n] = u
                n += 1
    return out[:n]


@kernel
def copy_cells(src, dst):
    """dst[:, :] = src, as a loop over the flat cells (numba's slice assignment is ten times slower)."""
    src_flat, dst_flat = src.reshape(-1), dst.reshape(-1)
    for u in range(src_flat.shape[0]):
        dst_flat[u] = src_flat[u]


@kernel
def dstar_init(cells, start, goal):
    """A D* Lite state on `cells` (the caller's copy) after its first ComputeShortestPath: g, rhs,
    near, mark, the queue (keys, verts, pos) and its size."""
    size = cells.shape[0] * cells.shape[1]
    g, rhs = np.full(size, INF), np.full(size, INF)
    near, mark = np.zeros(size, dtype=np.int64), np.zeros(size, dtype=np.int64)
    keys, verts, pos = new_heap(size)
    rhs[goal] = 0.0
    ny = cells.shape[1]
    n = update_vertex(keys, verts, pos, 0, g, rhs, goal, goal // ny, goal % ny, start // ny, start % ny, 0.0)
    n = compute_shortest_path(cells, g, rhs, near, keys, verts, pos, n, start, goal, 0.0)
    return g, rhs, near, mark, keys, verts, pos, n


@kernel
def dstar_update(cells, new, g, rhs, near, keys, verts, pos, n, mark, stamp, last, start, goal, km):
    """DStarLite.update: the start moved from `last` (km grows by the heuristic between them), take
    over the occupancy `new`, repair the vertices whose out-edges changed, replan. Returns (queue
    size, cells changed, km)."""
    nx, ny = cells.shape
    km += octile(last // ny, last % ny, start // ny, start % ny)
    changed = changed_cells(cells, new)
    # Every vertex with an out-edge whose cost may change: the changed cells and their 8 neighbours
    # (the 4-neighbours hold the diagonal edges that cut a changed cell's corner), less the vertices
    # with g = rhs = inf whose neighbours all have g = inf: such a vertex keeps rhs = inf whatever its
    # edges cost and stays out of the queue (the reference's rules leave it as it is).
    aff = np.empty(9 * len(changed), dtype=np.int64)
    n_aff = 0
    for u in changed:
        i, j = u // ny, u % ny
        for a in range(max(i - 1, 0), min(i + 2, nx)):
            for b in range(max(j - 1, 0), min(j + 2, ny)):
                v = a * ny + b
                if mark[v] != stamp and (near[v] != 0 or rhs[v] != INF):
                    mark[v] = stamp
                    aff[n_aff] = v
                    n_aff += 1
    if len(changed):
        before = np.empty(n_aff, dtype=np.int64)
        for k in range(n_aff):
            before[k] = legal_moves(cells, aff[k] // ny, aff[k] % ny)
        copy_cells(new, cells)
        # The optimized rules: a cheaper edge can only lower rhs(u); a dearer one forces a full
        # recomputation only if rhs(u) was achieved through it. An edge costs its move's length or
        # inf, so the edges that changed are the moves u gained (cheaper) or lost (dearer).
        for k in range(n_aff):
            u = aff[k]
            if u == goal:
                continue
            rhs_u, recompute = rhs[u], False
            i, j = u // ny, u % ny
            now = legal_moves(cells, i, j)
            flips = now ^ before[k]
            for m in range(8):
                if not flips >> m & 1:
                    continue
                c, g_v = COST[m], g[u + MDI[m] * ny + MDJ[m]]
                if now >> m & 1:
                    rhs_u = min(rhs_u, c + g_v)
                elif rhs[u] == c + g_v:
                    recompute = True      # rhs(u) was achieved through an edge that got dearer
            if recompute:
                rhs_u = best_rhs(cells, g, i, j)
            if rhs_u != rhs[u]:           # else u keeps its queue state and key, as in an expansion
                rhs[u] = rhs_u
                n = update_vertex(keys, verts, pos, n, g, rhs, u, i, j, start // ny, start % ny, km)
    return compute_shortest_path(cells, g, rhs, near, keys, verts, pos, n, start, goal, km), len(changed), km


@kernel
def dstar_path(cells, g, start, goal):
    """DStarLite.path: greedy descent on c + g from the start, ties towards the smaller cell, (n, 2);
    empty when it finds no way (an unreachable start is the caller's to check)."""
    nx, ny = cells.shape
    size = nx * ny
    path = np.empty((64, 2), dtype=np.int64)
    u, n = start, 1
    path[0, 0], path[0, 1] = start // ny, start % ny
    while u != goal:
        i, j = u // ny, u % ny
        best, nxt = INF, -1
        if not cells[i, j]:
            for m in range(8):
                if not can_move(cells, i, j, m):
                    continue
                s = (i + MDI[m]) * ny + j + MDJ[m]
                v = COST[m] + g[s]
                if nxt < 0 or v < best or (v == best and s < nxt):
                    best, nxt = v, s
        if best == INF or n > size:
            return path[:0]
        if n == path.shape[0]:
            path = np.concatenate((path, np.empty_like(path)))
        u = nxt
        path[n, 0], path[n, 1] = u // ny, u % ny
        n += 1
    return path[:n]
