"""The episode record's `optimal_length` (SPEC §4): the shortest collision-free path from start to goal
around the static obstacles, any-angle, for a disc of radius `inflate` that stays inside the arena.

Method: an exact tangent visibility graph, not a polygon approximation. Inflating a cylinder's disc of
radius r by R gives a disc of radius r + R; inflating a box gives a rounded rectangle, which is the
convex hull of four discs of radius R centred on its corners. Among convex obstacles a shortest path
is made of segments tangent to the obstacle boundaries and of arcs along them (a box side is the
common tangent of two corner discs), so every bend lies on one of these circles. The graph's nodes are
the start, the goal and the tangent points of every common tangent of two circles and of every tangent
from the start or goal to a circle; its edges are the tangent segments that keep clear of every
inflated obstacle and the arcs between neighbouring tangent points on one circle that keep clear.
Dijkstra on it gives the length.

The arena is convex and an obstacle reaching past its wall only makes convex corners in free space,
so the walls never bend a shortest path: they only prune (tangent points outside are dropped, arcs
leaving the arena are rejected). The path's centre may touch the boundary (a goal on it is legal).

Accuracy: segments are checked exactly; so are arcs on circles that no other obstacle and no wall
cuts (there an arc is clear exactly when its midpoint is). Arcs on the other circles are checked at
points every ARC_STEP = 2 cm, so a path can cut into a neighbouring inflated obstacle between two of
them by at most ARC_STEP^2 / (8 * inflate) (0.2 mm for the quad's 0.27 m: every inflated boundary
bends with a radius of at least `inflate`). Lengths are exact to floating point: no over-estimate from
polygonised discs (a 64-gon would add up to 1/cos(pi/64) - 1 = 0.12 %).

Cost: a few milliseconds for the generated worlds (about 4 ms for `dense`, 45 circles). Most of the
O(N^2) candidate tangents die in cheap tests (their tangent points lie inside another obstacle)
before the exact segment test.

If the start or goal is closer than `inflate` to a static footprint (possible in hand-written files:
validation only keeps them out of the footprints), the inflation is reduced to that clearance so the
quad can leave; the result is then the optimum for a slightly thinner quad.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.sparse import csr_array
from scipy.sparse.csgraph import dijkstra

from quadplan.flight.airframe import QUAD_RADIUS
from quadplan.worlds.optimal3d import METHOD_3D, optimal_length_3d
from quadplan.worlds.scenario import Scenario

EPS = 1e-9            # m: tolerance for touching an inflated boundary (paths run along it)
ARC_STEP = 0.02       # m: spacing of the clearance checks along arcs
BLOCK = 3             # obstacles per vectorised pass over the candidate segments
HASH_CELL = 1.0       # m: cell of the hash grid that pairs points with nearby obstacles
_START, _GOAL = 0, 1  # node ids


METHOD_2D = "tangent-visibility-graph"   # exact (module docstring)


def optimal_length_method(scenario: Scenario) -> str:
    """How `optimal_length` computes the scenario's value (the record's optimal_length_method)."""
    return METHOD_3D if scenario.dims == 3 else METHOD_2D


@functools.lru_cache(maxsize=256)
def optimal_length(scenario: Scenario, inflate: float = QUAD_RADIUS) -> float:
    """Length of the shortest static path (m); math.inf when the goal cannot be reached. In a 3-D world
    (`dims == 3`) the 3-D value of quadplan.worlds.optimal3d. Cached: every record of a world asks."""
    if scenario.dims == 3:
        return optimal_length_3d(scenario, inflate)
    return _solve(scenario, inflate, want_path=False)[0]


def optimal_path(scenario: Scenario, inflate: float = QUAD_RADIUS) -> np.ndarray | None:
    """That path as a polyline (K, 2) from start to goal; None when there is none.

    Each arc becomes a polygon around it with sides of at most ARC_STEP tangent to the circle, so the
    polyline keeps the full clearance and is longer than the arc by under ARC_STEP^2 / (12 r) per metre
    of arc (r the arc radius: < 0.02 % for r >= 0.27 m)."""
    return _solve(scenario, inflate, want_path=True)[1]


# ------------------------------------------------------------------------------------------ clearance

def _rows(a: np.ndarray, idx) -> np.ndarray:
    """a[idx] for an (N, 2) array and integer indices (np.take is many times faster here)."""
    return a.take(idx, axis=0)


def _point_segment_distance(p, a, b) -> np.ndarray:
    """Distance from points p to segments a->b, all (..., 2) and broadcast together."""
    ax, ay = a[..., 0], a[..., 1]
    dx, dy = b[..., 0] - ax, b[..., 1] - ay
    qx, qy = p[..., 0] - ax, p[..., 1] - ay
    u = np.minimum(np.maximum((qx * dx + qy * dy) / np.maximum(dx * dx + dy * dy, 1e-300), 0.0), 1.0)
    return np.hypot(qx - u * dx, qy - u * dy)


class _Footprints:
    """The static footprints as arrays, for clearance queries vectorised over items and obstacles.

    A query first pairs each point or segment with the obstacles whose bounding box (grown by `need`)
    its own bounding box meets, then tests only those pairs exactly. Points find their obstacles
    through a hash grid over the arena (HASH_CELL), so that many points cost little."""

    def __init__(self, statics, need: float, arena=None):
        self.need = need
        self.centre = np.array([o.position for o in statics], dtype=float).reshape(-1, 2)
        self.is_box = np.array([o.shape == "box" for o in statics], dtype=bool)
        self.radius = np.array([o.radius if o.shape == "cylinder" else 0.0 for o in statics])
        self.half = np.array([o.half_size if o.shape == "box" else (0.0, 0.0) for o in statics]).reshape(-1, 2)
        yaw = np.array([o.yaw if o.shape == "box" else 0.0 for o in statics])
        self.cos, self.sin = np.cos(yaw), np.sin(yaw)
        self.bound = np.where(self.is_box, np.hypot(self.half[:, 0], self.half[:, 1]), self.radius)
        self.inner = np.where(self.is_box, self.half.min(axis=1), self.radius)
        reach = (self.bound + need)[:, None]
        self.lo, self.hi = self.centre - reach, self.centre + reach
        self.grid = None if arena is None else self._hash(arena)

    def subset(self, k) -> _Footprints:
        """The obstacles k alone (for segment tests; without the hash grid)."""
        sub = object.__new__(_Footprints)
        sub.need, sub.grid = self.need, None
        for name in ("centre", "is_box", "radius", "half", "cos", "sin", "bound", "inner", "lo", "hi"):
            setattr(sub, name, getattr(self, name)[k])
        return sub

    def _hash(self, arena):
        """Cell -> obstacles whose grown bounding box meets it, as (cells in y, starts, counts, flat)."""
        nx, ny = (int(math.floor(v / HASH_CELL)) + 1 for v in arena)
        lo = np.clip(np.floor(self.lo / HASH_CELL).astype(int), 0, (nx - 1, ny - 1))
        hi = np.clip(np.floor(self.hi / HASH_CELL).astype(int), 0, (nx - 1, ny - 1))
        members = [[] for _ in range(nx * ny)]
        for k in range(len(self.lo)):
            for cx in range(lo[k, 0], hi[k, 0] + 1):
                for cy in range(lo[k, 1], hi[k, 1] + 1):
                    members[cx * ny + cy].append(k)
        counts = np.array([len(m) for m in members])
        flat = np.array([k for m in members for k in m], dtype=int)
        return nx, ny, np.cumsum(counts) - counts, counts, flat

    def _point_pairs(self, p):
        """(point, obstacle) candidate pairs for points inside the arena (outside ones: no guarantee)."""
        if self.grid is None:
            return self._pairs(p, p)
        nx, ny, starts, counts, flat = self.grid
        cx = np.clip((p[:, 0] / HASH_CELL).astype(int), 0, nx - 1)
        cy = np.clip((p[:, 1] / HASH_CELL).astype(int), 0, ny - 1)
        cell = cx * ny + cy
        n = counts[cell]
        i = np.repeat(np.arange(len(p)), n)
        offset = np.arange(len(i)) - np.repeat(np.cumsum(n) - n, n)
        return i, flat[np.repeat(starts[cell], n) + offset]

    def _pairs(self, lo, hi):
        meet = ((hi[:, None, 0] >= self.lo[:, 0]) & (lo[:, None, 0] <= self.hi[:, 0])
                & (hi[:, None, 1] >= self.lo[:, 1]) & (lo[:, None, 1] <= self.hi[:, 1]))
        return np.nonzero(meet)

    def _local(self, p, k):
        """Points p (P, 2) in the frames of obstacles k (P,)."""
        d = p - _rows(self.centre, k)
        c, s = self.cos[k], self.sin[k]
        return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=-1)

    def _rect(self, lp, k):
        q = np.abs(lp) - _rows(self.half, k)
        outside = np.hypot(np.maximum(q[:, 0], 0.0), np.maximum(q[:, 1], 0.0))
        return outside + np.minimum(np.maximum(q[:, 0], q[:, 1]), 0.0)

    def distances(self, p, k) -> np.ndarray:
        """Signed distance from points p (P, 2) to the footprints of obstacles k (P,)."""
        d = np.empty(len(p))
        cyl, box = np.flatnonzero(~self.is_box[k]), np.flatnonzero(self.is_box[k])
        kc, kb = k[cyl], k[box]
        d[cyl] = np.hypot(*(_rows(p, cyl) - _rows(self.centre, kc)).T) - self.radius[kc]
        d[box] = self._rect(self._local(_rows(p, box), kb), kb)
        return d

    def points_clear(self, p) -> np.ndarray:
        """Which points (P, 2) inside the arena keep at least `need` from every footprint."""
        i, k = self._point_pairs(p)
        ok = np.ones(len(p), dtype=bool)
        ok[i[self.distances(_rows(p, i), k) < self.need - EPS]] = False
        return ok

    def segment_failures(self, a, b) -> np.ndarray:
        """Indices of the segments a->b (S, 2) that come closer than `need` to some footprint."""
        i, k = self._pairs(np.minimum(a, b), np.maximum(a, b))
        a, b = _rows(a, i), _rows(b, i)
        # Distance to the centre: exact for a disc, and rules out a box whose circumscribed disc is far.
        to_centre = _point_segment_distance(_rows(self.centre, k), a, b)
        # A disc's test is exact; a box blocks for sure what comes within its inscribed disc, and is
        # tested exactly only for what passes between that and its circumscribed disc.
        fail = to_centre - self.inner[k] < self.need - EPS
        near = np.flatnonzero(self.is_box[k] & ~fail & (to_centre - self.bound[k] < self.need - EPS))
        if len(near):
            kb = k[near]
            la, lb = self._local(_rows(a, near), kb), self._local(_rows(b, near), kb)
            half = _rows(self.half, kb)
            # Does the segment enter the open rectangle? (Shrunk by EPS: running along a side is fine.)
            hs = half - EPS
            d = lb - la
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (-hs - la) / d, (hs - la) / d
            inside = np.abs(la) < hs
            lo = np.where(d == 0, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
            hi = np.where(d == 0, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
            crosses = np.maximum(lo.max(axis=1), 0.0) < np.minimum(hi.min(axis=1), 1.0)
            # Disjoint convex sets: the distance is attained at a vertex of one of them.
            dist = np.minimum(self._rect(la, kb), self._rect(lb, kb))
            for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
                dist = np.minimum(dist, _point_segment_distance(half * (sx, sy), la, lb))
            fail[near] = crosses | (dist < self.need - EPS)
        return i[fail]


def _segments_clear(a, b, fp: _Footprints, blocks: list[_Footprints]) -> np.ndarray:
    """Which segments keep at least `need` from every footprint.

    Obstacles are tried a few at a time, the most obstructive first (counted on a sample of the
    segments), and blocked segments are dropped at once: in a dense field nearly every candidate
    tangent is blocked, most of them by the first obstacles tried."""
    alive = np.arange(len(a))
    for block in blocks:
        if not len(alive):
            break
        fail = block.segment_failures(_rows(a, alive), _rows(b, alive))
        keep = np.ones(len(alive), dtype=bool)
        keep[fail] = False
        alive = alive[keep]
    ok = np.zeros(len(a), dtype=bool)
    ok[alive] = True
    return ok


def _blocks(statics, fp: _Footprints, a, b, size: int = BLOCK) -> list[_Footprints]:
    """The obstacles in blocks of `size`, ordered by how many of a sample of segments they block."""
    if len(statics) <= size:
        return [fp]
    sample = np.arange(0, len(a), max(1, len(a) // 256))
    a, b = _rows(a, sample), _rows(b, sample)
    i, k = fp._pairs(np.minimum(a, b), np.maximum(a, b))
    to_centre = _point_segment_distance(_rows(fp.centre, k), _rows(a, i), _rows(b, i))
    kills = np.bincount(k[to_centre - fp.bound[k] < fp.need], minlength=len(statics))
    order = np.argsort(-kills, kind="stable")
    return [fp.subset(order[c:c + size]) for c in range(0, len(order), size)]


def _points_clear(p, fp: _Footprints, chunk: int = 8192) -> np.ndarray:
    ok = np.ones(len(p), dtype=bool)
    for c in range(0, len(p), chunk):
        ok[c:c + chunk] = fp.points_clear(p[c:c + chunk])
    return ok


def _in_arena(p, arena) -> np.ndarray:
    return ((p[:, 0] >= -EPS) & (p[:, 0] <= arena[0] + EPS)
            & (p[:, 1] >= -EPS) & (p[:, 1] <= arena[1] + EPS))


# ------------------------------------------------------------------------------------------- tangents

def _circles(statics, inflate: float):
    """Centres (N, 2), radii (N,) and obstacle indices (N,) of the circles that carry every bend of a
    shortest path."""
    centres, radii, owners = [], [], []
    for k, o in enumerate(statics):
        if o.shape == "cylinder":
            centres.append(o.position)
            radii.append(o.radius + inflate)
            owners.append(k)
            continue
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        hx, hy = o.half_size
        for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
            lx, ly = sx * hx, sy * hy
            centres.append((o.position[0] + c * lx - s * ly, o.position[1] + s * lx + c * ly))
            radii.append(inflate)
            owners.append(k)
    return np.array(centres, dtype=float), np.array(radii, dtype=float), np.array(owners)


def _crowded(centres, radii, owners, fp: _Footprints, arena) -> np.ndarray:
    """Circles that another inflated obstacle or the arena wall cuts: only their arcs need sampling.

    On any other circle an arc between two tangent points is clear exactly when its midpoint is (for
    a box corner it must then lie on the rounded corner itself)."""
    reach = radii[:, None]
    c, k = fp._pairs(centres - reach, centres + reach)
    other = k != owners[c]
    c, k = c[other], k[other]
    cut = fp.distances(_rows(centres, c), k) < radii[c] + fp.need - EPS
    crowded = np.zeros(len(radii), dtype=bool)
    crowded[c[cut]] = True
    return crowded | np.any((centres - reach < 0.0) | (centres + reach > np.asarray(arena)), axis=1)


def _common_tangents(c1, r1, c2, r2):
    """The four common tangents of circle pairs (vectorised over pairs); r1 = 0 makes circle 1 a point.

    Returns, per tangent, the two touching points, their angles on their circles and a validity mask."""
    d = c2 - c1
    dist = np.hypot(d[:, 0], d[:, 1])
    safe = np.where(dist > 0, dist, 1.0)
    u = d / safe[:, None]
    perp = np.stack([-u[:, 1], u[:, 0]], axis=1)
    out = []
    for inner in (False, True):
        r2s = -r2 if inner else r2          # inner tangents touch circle 2 on the far side
        cos_a = (r1 - r2s) / safe
        valid = (dist > 0) & (np.abs(cos_a) <= 1.0)
        sin_a = np.sqrt(np.clip(1.0 - cos_a**2, 0.0, None))
        for sign in (1.0, -1.0):
            n = u * cos_a[:, None] + perp * (sign * sin_a)[:, None]
            p1 = c1 + r1[:, None] * n
            p2 = c2 + r2s[:, None] * n
            th1 = np.arctan2(n[:, 1], n[:, 0])
            th2 = np.arctan2(-n[:, 1], -n[:, 0]) if inner else th1
            out.append((p1, p2, th1, th2, valid))
    return [np.concatenate(parts) for parts in zip(*out, strict=True)]


# ------------------------------------------------------------------------------------------- the graph

def _solve(scenario: Scenario, inflate: float, want_path: bool):
    start = np.asarray(scenario.start, dtype=float)
    goal = np.asarray(scenario.goal, dtype=float)
    statics = scenario.static_obstacles
    straight = float(np.hypot(*(goal - start)))
    ends = np.stack([start, goal])
    if not statics:
        return straight, ends
    clear = min(float(np.min(o.distance(ends))) for o in statics)
    if clear <= 0.0:
        return math.inf, None
    need = max(min(float(inflate), clear - 1e-7), 0.0)
    fp = _Footprints(statics, need, scenario.arena)
    if not len(fp.segment_failures(start[None], goal[None])):
        return straight, ends

    centres, radii, owners = _circles(statics, need)
    n = len(radii)
    # Candidate segments: circle-circle common tangents, then start/goal-to-circle tangents.
    i, j = np.triu_indices(n, 1)
    a, b, tha, thb, ok = _common_tangents(_rows(centres, i), radii[i], _rows(centres, j), radii[j])
    ca, cb = np.tile(i, 4), np.tile(j, 4)
    # The start (circle id -1) and goal (-2) as zero-radius circles; a point has only the two outer
    # tangents (its inner ones are the same lines), the first 2 * 2n rows.
    pts = np.repeat(ends, n, axis=0)
    pa, pb, _, pth, pok = _common_tangents(pts, np.zeros(2 * n), np.tile(centres, (2, 1)), np.tile(radii, 2))
    keep = slice(0, 4 * n)
    a, b = np.concatenate([a, pa[keep]]), np.concatenate([b, pb[keep]])
    tha, thb = np.concatenate([tha, np.zeros(4 * n)]), np.concatenate([thb, pth[keep]])
    ok = np.concatenate([ok, pok[keep]])
    ca = np.concatenate([ca, np.tile(np.repeat([-1, -2], n), 2)])
    cb = np.concatenate([cb, np.tile(np.arange(n), 4)])
    # Tangent points inside the arena and clear of every obstacle first: a cheap point test that
    # removes most candidates (in a dense field > 90 %) before the segment test.
    ok &= _in_arena(a, scenario.arena) & _in_arena(b, scenario.arena)
    cand = np.flatnonzero(ok)
    cand = cand[_points_clear(_rows(a, cand), fp)]
    cand = cand[_points_clear(_rows(b, cand), fp)]
    a_c, b_c = _rows(a, cand), _rows(b, cand)
    sel = cand[_segments_clear(a_c, b_c, fp, _blocks(statics, fp, a_c, b_c))]
    a, b, tha, thb, ca, cb = _rows(a, sel), _rows(b, sel), tha[sel], thb[sel], ca[sel], cb[sel]

    # Nodes: start, goal, then one per segment end on a circle.
    m = len(sel)
    ids_a = np.where(ca == -1, _START, np.where(ca == -2, _GOAL, 2 + np.arange(m)))
    ids_b = 2 + m + np.arange(m)
    on_circle = ca >= 0
    node_pos = np.concatenate([ends, a, b])
    node_circle = np.concatenate([[-1, -1], np.where(on_circle, ca, -1), cb])
    node_angle = np.concatenate([[0.0, 0.0], tha, thb])
    seg_len = np.hypot(*(b - a).T)

    # Arcs between neighbouring nodes on each circle, both ways round when there are only two.
    nodes = np.flatnonzero(node_circle >= 0)
    order = nodes[np.lexsort((node_angle[nodes], node_circle[nodes]))]
    circ = node_circle[order]
    first = np.r_[True, circ[1:] != circ[:-1]]
    group_start = np.maximum.accumulate(np.where(first, np.arange(len(order)), 0))
    last = np.r_[circ[1:] != circ[:-1], True]
    nxt = np.where(last, group_start, np.arange(len(order)) + 1)
    has_pair = nxt != np.arange(len(order))
    u_nodes, v_nodes = order[has_pair], order[nxt[has_pair]]
    arc_circle = node_circle[u_nodes]
    arc_from = node_angle[u_nodes]
    arc_sweep = np.mod(node_angle[v_nodes] - arc_from, 2 * np.pi)
    crowded = _crowded(centres, radii, owners, fp, scenario.arena)
    arc_ok = _arcs_clear(_rows(centres, arc_circle), radii[arc_circle], arc_from, arc_sweep, crowded[arc_circle],
                         fp, scenario.arena)
    u_nodes, v_nodes = u_nodes[arc_ok], v_nodes[arc_ok]
    arc_circle, arc_from, arc_sweep = arc_circle[arc_ok], arc_from[arc_ok], arc_sweep[arc_ok]

    eu = np.concatenate([ids_a, u_nodes])
    ev = np.concatenate([ids_b, v_nodes])
    ew = np.concatenate([seg_len, radii[arc_circle] * arc_sweep])
    if not len(ew):
        return math.inf, None
    n_nodes = len(node_pos)
    # Keep the shortest of parallel edges (a sparse matrix would add them up).
    lo, hi = np.minimum(eu, ev), np.maximum(eu, ev)
    key = lo.astype(np.int64) * n_nodes + hi
    pick = np.lexsort((ew, key))
    pick = pick[np.r_[True, key[pick][1:] != key[pick][:-1]]]
    graph = csr_array((np.maximum(ew[pick], 1e-12), (lo[pick], hi[pick])), shape=(n_nodes, n_nodes))
    dist, pred = dijkstra(graph, directed=False, indices=_START, return_predecessors=True)
    length = float(dist[_GOAL])
    if not math.isfinite(length) or not want_path:
        return length, None
    n_seg = len(ids_a)
    arcs = {(int(lo[k]), int(hi[k])): k - n_seg for k in pick if k >= n_seg}
    chain = [_GOAL]
    while chain[-1] != _START:
        chain.append(int(pred[chain[-1]]))
    chain.reverse()
    points = [node_pos[_START]]
    for u, v in zip(chain[:-1], chain[1:], strict=True):
        k = arcs.get((min(u, v), max(u, v)))
        if k is not None:
            # A polygon around the arc (vertices at the mid-angles, sides tangent to the circle), so that
            # the polyline never cuts into the inflated obstacle.
            sweep = arc_sweep[k] if u == u_nodes[k] else -arc_sweep[k]
            rho = radii[arc_circle[k]]
            steps = max(1, math.ceil(rho * abs(sweep) / ARC_STEP))
            th = node_angle[u] + sweep * (np.arange(steps) + 0.5) / steps
            outer = rho / math.cos(sweep / steps / 2)
            points.extend(centres[arc_circle[k]] + outer * np.stack([np.cos(th), np.sin(th)], 1))
        points.append(node_pos[v])
    return length, np.array(points)


def _arcs_clear(centre, radius, start_angle, sweep, crowded, fp, arena) -> np.ndarray:
    """Which arcs keep `need` from every footprint and stay in the arena: the midpoint of each, then
    points every ARC_STEP along those on crowded circles."""
    def clear_at(k, count):
        pos = np.repeat(np.arange(len(k)), count)        # sample -> position in k
        arc = k[pos]
        within = np.arange(len(pos)) - np.repeat(np.cumsum(count) - count, count)
        th = start_angle[arc] + sweep[arc] * (within + 0.5) / count[pos]
        pts = _rows(centre, arc) + radius[arc, None] * np.stack([np.cos(th), np.sin(th)], axis=1)
        good = _in_arena(pts, arena) & _points_clear(pts, fp)
        return np.bincount(pos[~good], minlength=len(k)) == 0

    ok = clear_at(np.arange(len(sweep)), np.ones(len(sweep), dtype=int))
    k = np.flatnonzero(ok & crowded)
    count = np.clip(np.ceil(radius[k] * sweep[k] / ARC_STEP), 1, 10_000).astype(int)
    ok[k] = clear_at(k, count)
    return ok
