"""The 3-D grid planners' inner loops: moves on a 26-connected voxel grid, the static cost-to-go (a whole
field, or on demand by a resumable reverse search), A*, Lazy Theta* and the line of sight.

Grids are 3-D bool arrays `blocked[i, j, k]` (quadplan.planners.voxels.VoxelGrid); voxel (i, j, k) is
vertex (i * ny + j) * nz + k. A move goes to one of the 26 neighbours at cost 1, sqrt 2 or sqrt 3
voxels, each rounded to 30 fractional bits (dyadic, as quadplan.kernels.grid's sqrt 2: sums of move
costs are exact, so ties are ties); a diagonal move is allowed only when every voxel of the move's
bounding box is free (no corner or edge cutting), so the segment between the two centres stays in free
voxels. Open lists are quadplan.kernels.grid's indexed heap.
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import kernel
from quadplan.kernels.grid import heap_push_min, heap_remove, heap_set, new_heap

SQRT2 = 1518500250.0 / 1073741824.0
SQRT3 = 1859775393.0 / 1073741824.0
INF = math.inf


def _moves():
    out = [(di, dj, dk) for di in (-1, 0, 1) for dj in (-1, 0, 1) for dk in (-1, 0, 1) if (di, dj, dk) != (0, 0, 0)]
    out.sort(key=lambda d: (abs(d[0]) + abs(d[1]) + abs(d[2]), d))     # the 6 faces, 12 edges, 8 corners
    return np.array(out, dtype=np.int64)


MOVES = _moves()
MDI, MDJ, MDK = MOVES[:, 0].copy(), MOVES[:, 1].copy(), MOVES[:, 2].copy()
COST = np.array([(1.0, SQRT2, SQRT3)[abs(d).sum() - 1] for d in MOVES])


@kernel(inline=True)
def octile3(ai, aj, ak, bi, bj, bk):
    """The cost of the cheapest unobstructed 26-connected path between two voxels (the exact
    heuristic of an empty grid): sqrt 3 per step along all three axes, sqrt 2 along two, 1 along one."""
    d1, d2, d3 = abs(ai - bi), abs(aj - bj), abs(ak - bk)
    if d1 < d2:
        d1, d2 = d2, d1
    if d2 < d3:
        d2, d3 = d3, d2
    if d1 < d2:
        d1, d2 = d2, d1
    return SQRT3 * d3 + SQRT2 * (d2 - d3) + (d1 - d2)


@kernel(inline=True)
def euclid3(ai, aj, ak, bi, bj, bk):
    return math.sqrt((ai - bi) ** 2 + (aj - bj) ** 2 + (ak - bk) ** 2)


@kernel(inline=True)
def can_move(blocked, i, j, k, m):
    """Whether move m from voxel (i, j, k) stays in the grid and in free voxels, its bounding box
    included."""
    nx, ny, nz = blocked.shape
    di, dj, dk = MDI[m], MDJ[m], MDK[m]
    a, b, c = i + di, j + dj, k + dk
    if not (0 <= a < nx and 0 <= b < ny and 0 <= c < nz):
        return False
    for x in range(2 if di != 0 else 1):
        for y in range(2 if dj != 0 else 1):
            for z in range(2 if dk != 0 else 1):
                if (x or y or z) and blocked[i + x * di, j + y * dj, k + z * dk]:
                    return False
    return True


def _needs():
    """Per move, the bits of the 3 x 3 x 3 block about a voxel (bit (di + 1) 9 + (dj + 1) 3 + dk + 1) that its
    bounding box covers, the voxel itself left out: the voxels that must be free for the move (`can_move`)."""
    out = []
    for di, dj, dk in MOVES.tolist():
        bits = 0
        for x in range(2 if di else 1):
            for y in range(2 if dj else 1):
                for z in range(2 if dk else 1):
                    if x or y or z:
                        bits |= 1 << ((x * di + 1) * 9 + (y * dj + 1) * 3 + z * dk + 1)
        out.append(bits)
    return np.array(out, dtype=np.int64)


NEED = _needs()


@kernel(inline=True)
def free_around(blocked, i, j, k):
    """The free voxels of the 3 x 3 x 3 block about voxel (i, j, k) as bits (`_needs`' numbering); a voxel
    outside the grid is not free. Read once per expanded vertex, it answers its 26 moves (`legal`) with 27
    reads instead of the 98 of their bounding boxes."""
    nx, ny, nz = blocked.shape
    free = 0
    for a in range(-1, 2):
        x = i + a
        if not 0 <= x < nx:
            continue
        for b in range(-1, 2):
            y = j + b
            if not 0 <= y < ny:
                continue
            for c in range(-1, 2):
                z = k + c
                if 0 <= z < nz and not blocked[x, y, z]:
                    free |= 1 << ((a + 1) * 9 + (b + 1) * 3 + c + 1)
    return free


@kernel(inline=True)
def legal(free, m):
    """`can_move` of move m from the voxel whose `free_around` is `free`."""
    return (free & NEED[m]) == NEED[m]


@kernel
def search_space(size):
    """The work arrays of a search over `size` vertices: g, parent, closed, seen (the number of the
    search that last touched each vertex, so nothing is cleared per search) and the heap."""
    keys, verts, pos = new_heap(size)
    return (np.empty(size), np.empty(size, dtype=np.int64), np.empty(size, dtype=np.bool_),
            np.zeros(size, dtype=np.int64), keys, verts, pos)


@kernel(inline=True)
def _touch(g, closed, seen, pos, search, v):
    if seen[v] != search:
        seen[v] = search
        g[v] = INF
        closed[v] = False
        pos[v] = -1


@kernel
def distance_field(blocked, ti, tj, tk):
    """The cost (voxels) of the cheapest path from every voxel to (ti, tj, tk): Dijkstra over the
    reversed moves (the moves are symmetric); inf where none, or everywhere when the goal is blocked."""
    nx, ny, nz = blocked.shape
    field = np.full((nx, ny, nz), INF)
    if not (0 <= ti < nx and 0 <= tj < ny and 0 <= tk < nz) or blocked[ti, tj, tk]:
        return field
    keys, verts, pos = new_heap(nx * ny * nz)
    goal = (ti * ny + tj) * nz + tk
    flat = field.reshape(-1)
    flat[goal] = 0.0
    n = heap_set(keys, verts, pos, 0, goal, 0.0, 0.0, 0.0)
    while n > 0:
        u = verts[0]
        n = heap_remove(keys, verts, pos, n, u)
        ui, uj, uk = u // (ny * nz), (u // nz) % ny, u % nz
        free = free_around(blocked, ui, uj, uk)
        for m in range(26):
            if not legal(free, m):
                continue
            t = ((ui + MDI[m]) * ny + uj + MDJ[m]) * nz + uk + MDK[m]
            d = flat[u] + COST[m]
            if d < flat[t]:
                flat[t] = d
                n = heap_push_min(keys, verts, pos, n, t, d, 0.0, 0.0)
    return field


@kernel
def trace(parent, start, goal, ny, nz):
    """The voxels (n, 3) from start to goal along parent pointers."""
    n, u = 1, goal
    while u != start:
        u = parent[u]
        n += 1
    out = np.empty((n, 3), dtype=np.int64)
    u = goal
    for q in range(n - 1, -1, -1):
        out[q, 0], out[q, 1], out[q, 2] = u // (ny * nz), (u // nz) % ny, u % nz
        u = parent[u]
    return out


@kernel
def line_of_sight(blocked, ai, aj, ak, bi, bj, bk):
    """Whether the segment between the centres of two voxels passes through free voxels only: a voxel
    walk (Amanatides and Woo) in exact integer arithmetic, which, where it crosses an edge or a corner
    exactly, also checks every voxel meeting there (conservative at ties). The segment crosses the n-th
    boundary along an axis of extent D at t = (2n + 1) / 2D; scaled by 2 P, P the product of the non-zero
    extents, that is (2n + 1) P / D, an integer stepped by 2 P / D: the crossings are compared, and ties
    found, with no division or product in the walk."""
    if blocked[ai, aj, ak] or blocked[bi, bj, bk]:
        return False
    di, dj, dk = abs(bi - ai), abs(bj - aj), abs(bk - ak)
    si = 1 if bi > ai else (-1 if bi < ai else 0)
    sj = 1 if bj > aj else (-1 if bj < aj else 0)
    sk = 1 if bk > ak else (-1 if bk < ak else 0)
    scale = max(di, 1) * max(dj, 1) * max(dk, 1)
    never = 2 * scale * (di + dj + dk) + 1              # later than every crossing
    ti, tj, tk = (scale // di if di else never), (scale // dj if dj else never), (scale // dk if dk else never)
    ei, ej, ek = (2 * scale // di if di else 0), (2 * scale // dj if dj else 0), (2 * scale // dk if dk else 0)
    ni, nj, nk = 0, 0, 0                                  # boundaries crossed per axis
    i, j, k = ai, aj, ak
    while True:
        t = min(ti, min(tj, tk))
        if t >= never:
            return True
        mi, mj, mk = ti == t, tj == t, tk == t
        # every voxel meeting at this crossing but the one left (checked when entered)
        for x in range(2 if mi else 1):
            for y in range(2 if mj else 1):
                for z in range(2 if mk else 1):
                    if (x or y or z) and blocked[i + x * si, j + y * sj, k + z * sk]:
                        return False
        if mi:
            i += si
            ni += 1
            ti = ti + ei if ni < di else never
        if mj:
            j += sj
            nj += 1
            tj = tj + ej if nj < dj else never
        if mk:
            k += sk
            nk += 1
            tk = tk + ek if nk < dk else never


# -- the static cost-to-go on demand: Reverse Resumable A* ---------------------------------------------
# (D. Silver, "Cooperative Pathfinding", AIIDE 2005.) An A* from the goal towards the first start over the
# static map, kept between searches: a vertex it has closed has its exact static cost-to-go; a forward
# search that needs the cost of another resumes it until that vertex is closed. Its state: the static
# grid, the first start (its heuristic's target), the column bound below, g, closed, its heap and the heap's
# size (rn[0]).
#
# Its heuristic (`reverse_h`) is the larger of two consistent lower bounds on the cost to the first start: the
# octile distance, and a bound from the columns. Octile alone lets the search spread through every layer of
# the grid wherever obstacles make the route longer than the straight line (forest:0's first search closed
# 178,000 of 400,000 voxels). The column bound: every 3-D path projects onto an 8-connected path over the
# columns that are not blocked from floor to top (corners cut), costing no more (1, sqrt 2 or sqrt 3 per
# move against the projection's 0, 1 or sqrt 2), so its cost L >= the columns' shortest, D2; and climbing c
# voxels costs at least (sqrt 3 - sqrt 2) per voxel riding on one of the at most L moves, and 1 per voxel
# beyond. So cost >= D2 + (sqrt 3 - sqrt 2) min(c, D2) + max(c - D2, 0), a bound that changes by at most a
# move's cost along it (consistent; scaled by 1 - 1e-9 against rounding). The costs it finds are exact
# whatever the heuristic (dyadic sums), so only the work changes.

CLIMB = SQRT3 - SQRT2       # the least a voxel of climb adds to a move
SAFE = 1.0 - 1e-9


@kernel
def column_bound(blocked, first):
    """D2 per column (nx * ny,): the cost of the cheapest 8-connected path, corners cut, from `first`'s column
    over the columns not blocked from floor to top (Dijkstra); inf where there is none."""
    nx, ny, nz = blocked.shape
    open_ = np.zeros(nx * ny, dtype=np.bool_)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if not blocked[i, j, k]:
                    open_[i * ny + j] = True
                    break
    dist = np.full(nx * ny, INF)
    keys, verts, pos = new_heap(nx * ny)
    src = first[0] * ny + first[1]
    if not open_[src]:
        return dist
    dist[src] = 0.0
    n = heap_set(keys, verts, pos, 0, src, 0.0, 0.0, 0.0)
    while n > 0:
        u = verts[0]
        n = heap_remove(keys, verts, pos, n, u)
        ui, uj = u // ny, u % ny
        for di in range(-1, 2):
            for dj in range(-1, 2):
                a, b = ui + di, uj + dj
                if (di == 0 and dj == 0) or not (0 <= a < nx and 0 <= b < ny) or not open_[a * ny + b]:
                    continue
                d = dist[u] + (SQRT2 if di != 0 and dj != 0 else 1.0)
                w = a * ny + b
                if d < dist[w]:
                    dist[w] = d
                    n = heap_push_min(keys, verts, pos, n, w, d, 0.0, 0.0)
    return dist


@kernel(inline=True)
def reverse_h(first, rcolumns, ny, a, b, c):
    """The reverse search's heuristic at voxel (a, b, c): the larger of the octile distance to `first` and
    the column bound (the comment above); octile alone without a column table or where D2 is inf."""
    h = octile3(a, b, c, first[0], first[1], first[2])
    if rcolumns.shape[0] == 0:
        return h
    d2 = rcolumns[a * ny + b]
    if d2 == INF:
        return h
    climb = float(abs(c - first[2]))
    return max(h, (d2 + CLIMB * min(climb, d2) + max(climb - d2, 0.0)) * SAFE)


def no_reverse():
    """The arguments of `voxel_search` for no reverse search."""
    return (np.zeros((1, 1, 1), dtype=np.bool_), np.zeros(3, dtype=np.int64), np.zeros(0), np.zeros(0),
            np.zeros(0, dtype=np.bool_),
            np.zeros((0, 3)), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(1, dtype=np.int64))


def reverse_search(rblocked, goal, first, space=None):
    """A reverse search's arguments of `voxel_search`, begun at `goal` towards `first` on the static grid, in the
    arrays `space` of an earlier `reverse_space` of this size (cleared here) or in new ones."""
    if space is None:
        space = reverse_space(rblocked.size)
    elif space[0].shape[0] != rblocked.size:
        raise ValueError(f"reverse_search: a space of {space[0].shape[0]} vertices for a grid of {rblocked.size}")
    else:
        clear_reverse(space)
    rg, rclosed, rkeys, rverts, rpos, rn = space
    goal, first = np.asarray(goal, dtype=np.int64), np.asarray(first, dtype=np.int64)
    rcolumns = column_bound(rblocked, first)
    reverse_start(rblocked, goal, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn)
    return rblocked, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn


def reverse_space(size):
    """The arrays of a reverse search over `size` vertices: g, closed, the heap (keys, verts, pos), its size;
    cleared (`clear_reverse`)."""
    space = (np.empty(size), np.empty(size, dtype=np.bool_), np.empty((size, 3)), np.empty(size, dtype=np.int64),
             np.empty(size, dtype=np.int64), np.empty(1, dtype=np.int64))
    clear_reverse(space)
    return space


def clear_reverse(space) -> None:
    """A reverse search's arrays as before its start: every g inf, nothing closed, the heap empty."""
    rg, rclosed, _, _, rpos, rn = space
    rg.fill(INF)
    rclosed.fill(False)
    rpos.fill(-1)
    rn[0] = 0


@kernel
def reverse_start(rblocked, goal, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn):
    """Begin the reverse search at voxel `goal` towards voxel `first`."""
    nx, ny, nz = rblocked.shape
    v = (goal[0] * ny + goal[1]) * nz + goal[2]
    rg[v] = 0.0
    rn[0] = heap_set(rkeys, rverts, rpos, 0, v, reverse_h(first, rcolumns, ny, goal[0], goal[1], goal[2]), 0.0, 0.0)


@kernel(inline=True)
def cost_to_go(rblocked, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn, t):
    """Vertex t's exact static cost-to-go (voxels; inf when the goal cannot be reached from it), resuming
    the reverse search until t is closed."""
    if rclosed[t]:
        return rg[t]
    resume(rblocked, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn, t)
    return rg[t] if rclosed[t] else INF


def completed_reverse(rblocked, goal):
    """A reverse search's arguments, as if run to its end: every voxel's cost-to-go exact, each later lookup
    one read (for a planner that asks for voxels all over the map, as MPPI's roll-outs do). It is Dijkstra's
    field from `goal` (`distance_field`: the same dyadic sums, a third cheaper than running the search out
    with its heuristic), closed where finite, the heap empty."""
    goal = np.asarray(goal, dtype=np.int64)
    rg = distance_field(rblocked, goal[0], goal[1], goal[2]).reshape(-1)
    keys, verts, pos = new_heap(1)
    return rblocked, goal, np.zeros(0), rg, np.isfinite(rg), keys, verts, pos, np.zeros(1, dtype=np.int64)


@kernel(inline=True)
def resume(rblocked, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn, t):
    """Expand the reverse search until vertex t is closed (t = -1: until nothing is left open)."""
    nx, ny, nz = rblocked.shape
    n = rn[0]
    while n > 0:
        u = rverts[0]
        n = heap_remove(rkeys, rverts, rpos, n, u)
        rclosed[u] = True
        ui, uj, uk = u // (ny * nz), (u // nz) % ny, u % nz
        free = free_around(rblocked, ui, uj, uk)
        for m in range(26):
            if not legal(free, m):
                continue
            a, b, c = ui + MDI[m], uj + MDJ[m], uk + MDK[m]
            w = (a * ny + b) * nz + c
            d = rg[u] + COST[m]
            if not rclosed[w] and d < rg[w]:
                rg[w] = d
                n = heap_push_min(rkeys, rverts, rpos, n, w, d + reverse_h(first, rcolumns, ny, a, b, c), -d, 0.0)
        if u == t:
            break
    rn[0] = n


@kernel
def voxel_search(blocked, s, goal, theta, rblocked, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn,
                 g, parent, closed, seen, keys, verts, pos, search, budget=0):
    """A* (keys (f, -g, push counter)), or with `theta` Lazy Theta* (Nash, Koenig and Tovey 2010: keys
    (f, 0, push counter); a vertex takes its parent's parent on trust when queued and is checked when
    expanded), from voxel `s` to voxel `goal` (index triples), in `search_space`'s arrays as search
    number `search` (> 0, new each time).

    The heuristic: with a reverse search (`reverse_space`, `reverse_start` on the static map, towards
    the goal; rg non-empty) A* takes its exact static cost-to-go (`cost_to_go`): exact where nothing
    moved, admissible and consistent whatever more `blocked` blocks; Theta* takes that cost over
    ANY_ANGLE, or the straight line where that is longer (`any_angle_h`). Without one, octile3 (A*) or
    the straight line (Theta*). Returns (voxels (n, 3), cost in voxels), or an empty (0, 3) array and inf when
    unreachable or an end is blocked; with `budget` > 0, an empty array and -1 once that many vertices are
    expanded without reaching the goal."""
    nx, ny, nz = blocked.shape
    si, sj, sk = s[0], s[1], s[2]
    gi, gj, gk = goal[0], goal[1], goal[2]
    if not (0 <= si < nx and 0 <= sj < ny and 0 <= sk < nz and 0 <= gi < nx and 0 <= gj < ny and 0 <= gk < nz) \
            or blocked[si, sj, sk] or blocked[gi, gj, gk]:
        return np.empty((0, 3), dtype=np.int64), INF
    reverse = rg.shape[0] == blocked.size
    start, target = (si * ny + sj) * nz + sk, (gi * ny + gj) * nz + gk
    _touch(g, closed, seen, pos, search, start)
    g[start] = 0.0
    parent[start] = start
    tie = 0
    if reverse:
        h0 = cost_to_go(rblocked, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn, start)
        if theta:
            h0 = any_angle_h(h0, si, sj, sk, gi, gj, gk)
    else:
        h0 = euclid3(si, sj, sk, gi, gj, gk) if theta else octile3(si, sj, sk, gi, gj, gk)
    if h0 == INF:
        return np.empty((0, 3), dtype=np.int64), INF
    n = heap_set(keys, verts, pos, 0, start, h0, 0.0, tie)
    expanded = 0
    while n > 0:
        u = verts[0]
        n = heap_remove(keys, verts, pos, n, u)
        ui, uj, uk = u // (ny * nz), (u // nz) % ny, u % nz
        if theta and parent[u] != u:                # Lazy Theta*: is the trusted parent visible?
            p = parent[u]
            pi, pj, pk = p // (ny * nz), (p // nz) % ny, p % nz
            if not line_of_sight(blocked, pi, pj, pk, ui, uj, uk):
                best, best_v = INF, u
                for m in range(26):                 # the best closed neighbour instead
                    a, b, c = ui - MDI[m], uj - MDJ[m], uk - MDK[m]
                    if not (0 <= a < nx and 0 <= b < ny and 0 <= c < nz):
                        continue
                    v = (a * ny + b) * nz + c
                    if seen[v] == search and closed[v] and can_move(blocked, a, b, c, m) \
                            and g[v] + COST[m] < best:
                        best, best_v = g[v] + COST[m], v
                g[u], parent[u] = best, best_v
        if u == target:
            return trace(parent, start, target, ny, nz), g[target]
        closed[u] = True
        expanded += 1
        if expanded == budget:
            return np.empty((0, 3), dtype=np.int64), -1.0
        pu = parent[u]
        pi, pj, pk = pu // (ny * nz), (pu // nz) % ny, pu % nz
        free = free_around(blocked, ui, uj, uk)
        for m in range(26):
            if not legal(free, m):
                continue
            a, b, c = ui + MDI[m], uj + MDJ[m], uk + MDK[m]
            t = (a * ny + b) * nz + c
            _touch(g, closed, seen, pos, search, t)
            if closed[t]:
                continue
            if theta:
                src, gt = pu, g[pu] + euclid3(pi, pj, pk, a, b, c)
            else:
                src, gt = u, g[u] + COST[m]
            if gt < g[t]:
                if reverse:
                    h = cost_to_go(rblocked, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn, t)
                    if h == INF:                    # the goal cannot be reached from t even without movers
                        continue
                    if theta:
                        h = any_angle_h(h, a, b, c, gi, gj, gk)
                else:
                    h = euclid3(a, b, c, gi, gj, gk) if theta else octile3(a, b, c, gi, gj, gk)
                g[t] = gt
                parent[t] = src
                tie += 1
                n = heap_push_min(keys, verts, pos, n, t, gt + h, 0.0 if theta else -gt, tie)
    return np.empty((0, 3), dtype=np.int64), INF


# The grid's cost-to-go over an any-angle path's length is at most max over directions of octile / Euclid
# (1.12809, at (1, 0.415, 0.317)) in open space; next to solids, where the grid may not cut a corner the line
# of sight passes, it can be a little more: Theta* guided by it is then a slightly weighted search. Guided by
# the straight line alone, it fans out behind every wall (a window's detour: 46 ms a search on windows:0,
# against about 1 ms so).
ANY_ANGLE = 1.1281


@kernel(inline=True)
def any_angle_h(cost, a, b, c, gi, gj, gk):
    """Theta*'s heuristic from the static cost-to-go `cost` (voxels) at voxel (a, b, c): cost / ANY_ANGLE,
    or the straight line to the goal where that is longer."""
    return max(cost / ANY_ANGLE, euclid3(a, b, c, gi, gj, gk))


@kernel
def path_clear(blocked, voxels, first):
    """Whether the polyline through the voxels' centres from voxel `first` on has line of sight on `blocked`."""
    for q in range(first, voxels.shape[0] - 1):
        if not line_of_sight(blocked, voxels[q, 0], voxels[q, 1], voxels[q, 2], voxels[q + 1, 0], voxels[q + 1, 1],
                             voxels[q + 1, 2]):
            return False
    return True


@kernel
def nearest_free(blocked, i, j, k):
    """The free voxel whose centre is nearest to voxel (i, j, k)'s (itself when free; ties to the first in
    index order), searched in growing cubes; (-1, -1, -1) when every voxel is blocked."""
    nx, ny, nz = blocked.shape
    if not blocked[i, j, k]:
        return i, j, k
    best, bi, bj, bk = INF, -1, -1, -1
    r = 1
    while r < max(nx, ny, nz):
        if best <= (r - 1) * (r - 1):          # nothing in this shell can be nearer than what was found
            break
        for a in range(max(i - r, 0), min(i + r, nx - 1) + 1):
            for b in range(max(j - r, 0), min(j + r, ny - 1) + 1):
                for c in range(max(k - r, 0), min(k + r, nz - 1) + 1):
                    if max(abs(a - i), abs(b - j), abs(c - k)) != r or blocked[a, b, c]:
                        continue
                    d = (a - i) ** 2 + (b - j) ** 2 + (c - k) ** 2
                    if d < best or (d == best and (a, b, c) < (bi, bj, bk)):
                        best, bi, bj, bk = d, a, b, c
        r += 1
    return bi, bj, bk
