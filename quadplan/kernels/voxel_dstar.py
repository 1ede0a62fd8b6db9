"""D* Lite's inner loops on the 26-connected voxel grid (quadplan.planners.dstar_lite3d documents the
algorithm; quadplan.kernels.grid's D* Lite is the same on the 8-connected grid).

The graph is quadplan.kernels.voxel_search's: voxel (i, j, k) is vertex (i * ny + j) * nz + k, its moves,
dyadic costs and `can_move` rule (no edge or corner cutting); none out of a blocked voxel. A move's rule
reads its bounding box, the same from either end, so the graph is undirected: the predecessors of a voxel
are its successors. A voxel that changes changes the edges whose bounding box holds it: the out-edges of
the voxels of its 3 x 3 x 3 neighbourhood.

The state of planners.dstar_lite3d.DStarLite3D: its copy of the occupancy `cells`, g and rhs (flat), the
queue U on quadplan.kernels.grid's indexed heap (keys (k1, k2, vertex)), `near[u]`: the vertices of u's
3 x 3 x 3 neighbourhood (u too) with a finite g, and `mark`, stamps of the vertices an update collected.
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import kernel
from quadplan.kernels.grid import changed_cells, copy_cells, heap_remove, heap_set, new_heap
from quadplan.kernels.voxel_search import COST, MDI, MDJ, MDK, free_around, legal, octile3

INF = math.inf


@kernel(inline=True)
def legal_moves(cells, i, j, k):
    """The legal moves out of voxel (i, j, k) as bits in MOVES order (none out of a blocked voxel)."""
    out = 0
    if cells[i, j, k]:
        return out
    free = free_around(cells, i, j, k)
    for m in range(26):
        if legal(free, m):
            out |= 1 << m
    return out


@kernel(inline=True)
def dkey(g, rhs, s, i, j, k, si, sj, sk, km):
    """The key of vertex s = voxel (i, j, k), the start at (si, sj, sk): (k1, the underconsistent first
    and then towards the larger g, the vertex), as in quadplan.kernels.grid.dkey."""
    m = min(g[s], rhs[s])
    k2 = -INF if g[s] < rhs[s] else -m
    return m + octile3(si, sj, sk, i, j, k) + km, k2, float(s)


@kernel(inline=True)
def best_rhs(cells, g, i, j, k):
    """min over the successors s' of voxel (i, j, k) of c(u, s') + g(s')."""
    nx, ny, nz = cells.shape
    best = INF
    if cells[i, j, k]:
        return best
    free = free_around(cells, i, j, k)
    for m in range(26):
        if legal(free, m):
            best = min(best, COST[m] + g[((i + MDI[m]) * ny + j + MDJ[m]) * nz + k + MDK[m]])
    return best


@kernel(inline=True)
def set_g(g, near, shape, u, v):
    """g(u) = v, keeping `near` (g going finite or infinite counts in the 3 x 3 x 3 neighbourhood)."""
    was, now = g[u] != INF, v != INF
    g[u] = v
    if was == now:
        return
    nx, ny, nz = shape
    i, j, k = u // (ny * nz), (u // nz) % ny, u % nz
    for a in range(max(i - 1, 0), min(i + 2, nx)):
        for b in range(max(j - 1, 0), min(j + 2, ny)):
            for c in range(max(k - 1, 0), min(k + 2, nz)):
                near[(a * ny + b) * nz + c] += 1 if now else -1


@kernel(inline=True)
def update_vertex(keys, verts, pos, n, g, rhs, u, i, j, k, si, sj, sk, km):
    if g[u] != rhs[u]:
        k1, k2, k3 = dkey(g, rhs, u, i, j, k, si, sj, sk, km)
        return heap_set(keys, verts, pos, n, u, k1, k2, k3)
    return heap_remove(keys, verts, pos, n, u)


@kernel
def compute_shortest_path(cells, g, rhs, near, keys, verts, pos, n, start, goal, km):
    """ComputeShortestPath (optimised); returns the queue's new size."""
    nx, ny, nz = cells.shape
    si, sj, sk = start // (ny * nz), (start // nz) % ny, start % nz
    while n > 0:
        u = verts[0]
        i, j, k = u // (ny * nz), (u // nz) % ny, u % nz
        a_old, b_old = keys[0, 0], keys[0, 1]
        a_start, b_start, _ = dkey(g, rhs, start, si, sj, sk, si, sj, sk, km)
        if not ((a_old < a_start or (a_old == a_start and b_old < b_start)) or rhs[start] > g[start]):
            break
        a_new, b_new, c_new = dkey(g, rhs, u, i, j, k, si, sj, sk, km)
        if a_old < a_new or (a_old == a_new and b_old < b_new):
            n = heap_set(keys, verts, pos, n, u, a_new, b_new, c_new)
            continue
        overconsistent = g[u] > rhs[u]
        g_old = g[u]
        set_g(g, near, cells.shape, u, rhs[u] if overconsistent else INF)
        if overconsistent:
            n = heap_remove(keys, verts, pos, n, u)
        if not cells[i, j, k]:
            free = free_around(cells, i, j, k)
            for m in range(26):
                if not legal(free, m):
                    continue
                a, b, c = i + MDI[m], j + MDJ[m], k + MDK[m]
                s = (a * ny + b) * nz + c
                if s == goal:
                    continue
                if overconsistent:
                    # A neighbour whose rhs stays keeps its queue state and key (a lower bound).
                    if COST[m] + g[u] < rhs[s]:
                        rhs[s] = COST[m] + g[u]
                        n = update_vertex(keys, verts, pos, n, g, rhs, s, a, b, c, si, sj, sk, km)
                elif rhs[s] == COST[m] + g_old:
                    rhs[s] = best_rhs(cells, g, a, b, c)
                    n = update_vertex(keys, verts, pos, n, g, rhs, s, a, b, c, si, sj, sk, km)
        if not overconsistent:
            # rhs(u) does not depend on g(u) (no self loops): only its queue state changes.
            n = update_vertex(keys, verts, pos, n, g, rhs, u, i, j, k, si, sj, sk, km)
    return n


@kernel
def dstar_init(cells, start, goal):
    """A D* Lite state on `cells` (the caller's copy) after its first ComputeShortestPath: g, rhs, near,
    mark, the queue (keys, verts, pos) and its size."""
    nx, ny, nz = cells.shape
    size = nx * ny * nz
    g, rhs = np.full(size, INF), np.full(size, INF)
    near, mark = np.zeros(size, dtype=np.int64), np.zeros(size, dtype=np.int64)
    keys, verts, pos = new_heap(size)
    rhs[goal] = 0.0
    n = update_vertex(keys, verts, pos, 0, g, rhs, goal, goal // (ny * nz), (goal // nz) % ny, goal % nz,
                      start // (ny * nz), (start // nz) % ny, start % nz, 0.0)
    n = compute_shortest_path(cells, g, rhs, near, keys, verts, pos, n, start, goal, 0.0)
    return g, rhs, near, mark, keys, verts, pos, n


@kernel
def dstar_update(cells, new, g, rhs, near, keys, verts, pos, n, mark, stamp, last, start, goal, km):
    """DStarLite3D.update: the start moved from `last` (km grows by the heuristic between them), take over
    the occupancy `new`, repair the vertices whose out-edges changed, replan. Returns (queue size, voxels
    changed, km)."""
    nx, ny, nz = cells.shape
    si, sj, sk = start // (ny * nz), (start // nz) % ny, start % nz
    km += octile3(last // (ny * nz), (last // nz) % ny, last % nz, si, sj, sk)
    changed = changed_cells(cells, new)
    # Every vertex with an out-edge whose cost may change: the 3 x 3 x 3 neighbourhoods of the changed
    # voxels, less the vertices with g = rhs = inf whose neighbours all have g = inf: such a vertex keeps
    # rhs = inf whatever its edges cost and stays out of the queue.
    aff = np.empty(27 * len(changed), dtype=np.int64)
    n_aff = 0
    for u in changed:
        i, j, k = u // (ny * nz), (u // nz) % ny, u % nz
        for a in range(max(i - 1, 0), min(i + 2, nx)):
            for b in range(max(j - 1, 0), min(j + 2, ny)):
                for c in range(max(k - 1, 0), min(k + 2, nz)):
                    v = (a * ny + b) * nz + c
                    if mark[v] != stamp and (near[v] != 0 or rhs[v] != INF):
                        mark[v] = stamp
                        aff[n_aff] = v
                        n_aff += 1
    if len(changed):
        before = np.empty(n_aff, dtype=np.int64)
        for q in range(n_aff):
            u = aff[q]
            before[q] = legal_moves(cells, u // (ny * nz), (u // nz) % ny, u % nz)
        copy_cells(new, cells)
        # The optimised rules: a cheaper edge can only lower rhs(u); a dearer one forces a full
        # recomputation only if rhs(u) was achieved through it. An edge costs its move's length or inf,
        # so the edges that changed are the moves u gained (cheaper) or lost (dearer).
        for q in range(n_aff):
            u = aff[q]
            if u == goal:
                continue
            rhs_u, recompute = rhs[u], False
            i, j, k = u // (ny * nz), (u // nz) % ny, u % nz
            now = legal_moves(cells, i, j, k)
            flips = now ^ before[q]
            for m in range(26):
                if not flips >> m & 1:
                    continue
                c, g_v = COST[m], g[((i + MDI[m]) * ny + j + MDJ[m]) * nz + k + MDK[m]]
                if now >> m & 1:
                    rhs_u = min(rhs_u, c + g_v)
                elif rhs[u] == c + g_v:
                    recompute = True      # rhs(u) was achieved through an edge that got dearer
            if recompute:
                rhs_u = best_rhs(cells, g, i, j, k)
            if rhs_u != rhs[u]:           # else u keeps its queue state and key, as in an expansion
                rhs[u] = rhs_u
                n = update_vertex(keys, verts, pos, n, g, rhs, u, i, j, k, si, sj, sk, km)
    return compute_shortest_path(cells, g, rhs, near, keys, verts, pos, n, start, goal, km), len(changed), km


@kernel
def dstar_path(cells, g, start, goal):
    """The path: greedy descent on c + g from the start, ties towards the smaller vertex, (n, 3) voxels;
    empty when it finds no way (an unreachable start is the caller's to check)."""
    nx, ny, nz = cells.shape
    size = nx * ny * nz
    path = np.empty((64, 3), dtype=np.int64)
    u, n = start, 1
    path[0, 0], path[0, 1], path[0, 2] = start // (ny * nz), (start // nz) % ny, start % nz
    while u != goal:
        i, j, k = u // (ny * nz), (u // nz) % ny, u % nz
        best, nxt = INF, -1
        if not cells[i, j, k]:
            free = free_around(cells, i, j, k)
            for m in range(26):
                if not legal(free, m):
                    continue
                s = ((i + MDI[m]) * ny + j + MDJ[m]) * nz + k + MDK[m]
                v = COST[m] + g[s]
                if nxt < 0 or v < best or (v == best and s < nxt):
                    best, nxt = v, s
        if best == INF or n > size:
            return path[:0]
        if n == path.shape[0]:
            path = np.concatenate((path, np.empty_like(path)))
        u = nxt
        path[n, 0], path[n, 1], path[n, 2] = u // (ny * nz), (u // nz) % ny, u % nz
        n += 1
    return path[:n]
