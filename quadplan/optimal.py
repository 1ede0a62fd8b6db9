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

Accuracy: segments are checked exactly. Arcs are checked at points every ARC_STEP = 2 cm against the
other obstacles and the arena, so a path can cut into a neighbouring inflated obstacle by at most the
sagitta of a 2 cm chord (< 0.1 mm for radii above 0.5 mm). Lengths are exact to floating point: no
over-estimate from polygonised discs (a 64-gon would add up to 1/cos(pi/64) - 1 = 0.12 %).

If the start or goal is closer than `inflate` to a static footprint (possible in hand-written files:
validation only keeps them out of the footprints), the inflation is reduced to that clearance so the
quad can leave; the result is then the optimum for a slightly thinner quad.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csr_array
from scipy.sparse.csgraph import dijkstra

from quadplan.airframe import QUAD_RADIUS
from quadplan.scenario import Scenario

EPS = 1e-9            # m: tolerance for touching an inflated boundary (paths run along it)
ARC_STEP = 0.02       # m: spacing of the clearance checks along arcs
BLOCK = 2             # obstacles per vectorised clearance pass
_START, _GOAL = 0, 1  # node ids


def optimal_length(scenario: Scenario, inflate: float = QUAD_RADIUS) -> float:
    """Length of the shortest static path (m); math.inf when the goal cannot be reached."""
    return _solve(scenario, inflate, want_path=False)[0]


def optimal_path(scenario: Scenario, inflate: float = QUAD_RADIUS) -> np.ndarray | None:
    """That path as a polyline (K, 2), arcs sampled every ARC_STEP; None when there is none."""
    return _solve(scenario, inflate, want_path=True)[1]


# ------------------------------------------------------------------------------------------ clearance

def _point_segment_distance(p, a, b) -> np.ndarray:
    """Distance from points p to segments a->b, all (..., 2) and broadcast together."""
    ax, ay = a[..., 0], a[..., 1]
    dx, dy = b[..., 0] - ax, b[..., 1] - ay
    qx, qy = p[..., 0] - ax, p[..., 1] - ay
    u = np.clip((qx * dx + qy * dy) / np.maximum(dx * dx + dy * dy, 1e-300), 0.0, 1.0)
    return np.hypot(qx - u * dx, qy - u * dy)


class _Footprints:
    """The static footprints as arrays, for clearance queries vectorised over points and obstacles."""

    def __init__(self, statics):
        cyl = [o for o in statics if o.shape == "cylinder"]
        box = [o for o in statics if o.shape == "box"]
        self.cyl_c = np.array([o.position for o in cyl], dtype=float).reshape(-1, 2)
        self.cyl_r = np.array([o.radius for o in cyl], dtype=float)
        self.box_c = np.array([o.position for o in box], dtype=float).reshape(-1, 2)
        self.box_cos = np.cos([o.yaw for o in box])
        self.box_sin = np.sin([o.yaw for o in box])
        self.box_h = np.array([o.half_size for o in box], dtype=float).reshape(-1, 2)

    def _local(self, p, boxes=slice(None)):
        """Points (..., 2) in the frames of `boxes` (broadcast against the points' leading axes)."""
        d = p - self.box_c[boxes]
        c, s = self.box_cos[boxes], self.box_sin[boxes]
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)

    def _rect(self, lp, boxes=slice(None)):
        q = np.abs(lp) - self.box_h[boxes]
        outside = np.hypot(np.maximum(q[..., 0], 0.0), np.maximum(q[..., 1], 0.0))
        return outside + np.minimum(np.maximum(q[..., 0], q[..., 1]), 0.0)

    def points(self, p) -> np.ndarray:
        """Smallest signed distance from points (M, 2) to any footprint."""
        best = np.full(len(p), np.inf)
        if len(self.cyl_r):
            d = p[:, None, :] - self.cyl_c[None]
            best = np.minimum(best, (np.hypot(d[..., 0], d[..., 1]) - self.cyl_r).min(axis=1))
        if len(self.box_h):
            best = np.minimum(best, self._rect(self._local(p[:, None, :])).min(axis=1))
        return best

    def segments_clear(self, a, b, need: float) -> np.ndarray:
        """Which segments a->b (S, 2) keep at least `need` from every footprint."""
        ok = np.ones(len(a), dtype=bool)
        if len(self.cyl_r):
            d = _point_segment_distance(self.cyl_c[None], a[:, None], b[:, None]) - self.cyl_r
            ok &= (d >= need - EPS).all(axis=1)
        if not len(self.box_h):
            return ok
        # Exact tests only for the (segment, box) pairs that come near the box's circumscribed disc.
        rough = _point_segment_distance(self.box_c[None], a[:, None], b[:, None]) - np.hypot(*self.box_h.T)
        seg, box = np.nonzero((rough < need - EPS) & ok[:, None])
        if not len(seg):
            return ok
        la, lb = self._local(a[seg], box), self._local(b[seg], box)
        # Does the segment enter the open rectangle? (Shrunk by EPS: running along a side is fine.)
        hs = self.box_h[box] - EPS
        d = lb - la
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-hs - la) / d, (hs - la) / d
        inside = np.abs(la) < hs
        lo = np.where(d == 0, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
        hi = np.where(d == 0, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
        crosses = np.maximum(lo.max(axis=-1), 0.0) < np.minimum(hi.min(axis=-1), 1.0)
        # Disjoint convex sets: the distance is attained at a vertex of one of them.
        dist = np.minimum(self._rect(la, box), self._rect(lb, box))
        for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
            dist = np.minimum(dist, _point_segment_distance(self.box_h[box] * (sx, sy), la, lb))
        ok[seg[crosses | (dist < need - EPS)]] = False
        return ok


def _segments_clear(a, b, blocks: list[_Footprints], need: float) -> np.ndarray:
    """Which segments keep at least `need` from every footprint.

    Obstacles are taken a few at a time and blocked segments dropped at once: in a dense field nearly
    all candidate tangents are blocked by the first obstacles tried."""
    alive = np.arange(len(a))
    for fp in blocks:
        if not len(alive):
            break
        alive = alive[fp.segments_clear(a[alive], b[alive], need)]
    out = np.zeros(len(a), dtype=bool)
    out[alive] = True
    return out


def _points_clear(p, blocks: list[_Footprints], need: float) -> np.ndarray:
    alive = np.arange(len(p))
    for fp in blocks:
        alive = alive[fp.points(p[alive]) >= need - EPS]
    out = np.zeros(len(p), dtype=bool)
    out[alive] = True
    return out


def _in_arena(p, arena) -> np.ndarray:
    return ((p[:, 0] >= -EPS) & (p[:, 0] <= arena[0] + EPS)
            & (p[:, 1] >= -EPS) & (p[:, 1] <= arena[1] + EPS))


# ------------------------------------------------------------------------------------------- tangents

def _circles(statics, inflate: float):
    """Centres (N, 2) and radii (N,) of the circles that carry every bend of a shortest path."""
    centres, radii = [], []
    for o in statics:
        if o.shape == "cylinder":
            centres.append(o.position)
            radii.append(o.radius + inflate)
            continue
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        hx, hy = o.half_size
        for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
            lx, ly = sx * hx, sy * hy
            centres.append((o.position[0] + c * lx - s * ly, o.position[1] + s * lx + c * ly))
            radii.append(inflate)
    return np.array(centres, dtype=float), np.array(radii, dtype=float)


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
    fp = [_Footprints(statics[k:k + BLOCK]) for k in range(0, len(statics), BLOCK)]
    if _segments_clear(start[None], goal[None], fp, need)[0]:
        return straight, ends

    centres, radii = _circles(statics, need)
    n = len(radii)
    # Candidate segments: circle-circle common tangents, then start/goal-to-circle tangents.
    i, j = np.triu_indices(n, 1)
    a, b, tha, thb, ok = _common_tangents(centres[i], radii[i], centres[j], radii[j])
    ca, cb = np.tile(i, 4), np.tile(j, 4)
    for pid, p in ((-1, start), (-2, goal)):
        pts = np.broadcast_to(p, (n, 2))
        pa, pb, _, pth, pok = _common_tangents(pts, np.zeros(n), centres, radii)
        keep = np.arange(2 * n)             # a point has only the two outer tangents (the inner equal them)
        a, b = np.concatenate([a, pa[keep]]), np.concatenate([b, pb[keep]])
        tha, thb = np.concatenate([tha, np.zeros(2 * n)]), np.concatenate([thb, pth[keep]])
        ok = np.concatenate([ok, pok[keep]])
        ca = np.concatenate([ca, np.full(2 * n, pid)])
        cb = np.concatenate([cb, np.tile(np.arange(n), 2)])
    ok &= _in_arena(a, scenario.arena) & _in_arena(b, scenario.arena)
    idx = np.flatnonzero(ok)
    idx = idx[_segments_clear(a[idx], b[idx], fp, need)]
    a, b, tha, thb, ca, cb = a[idx], b[idx], tha[idx], thb[idx], ca[idx], cb[idx]

    # Nodes: start, goal, then one per segment end on a circle.
    m = len(idx)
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
    arc_ok = _arcs_clear(centres[arc_circle], radii[arc_circle], arc_from, arc_sweep, fp, need,
                         scenario.arena)
    u_nodes, v_nodes = u_nodes[arc_ok], v_nodes[arc_ok]
    arc_circle, arc_from, arc_sweep = arc_circle[arc_ok], arc_from[arc_ok], arc_sweep[arc_ok]

    eu = np.concatenate([ids_a, u_nodes])
    ev = np.concatenate([ids_b, v_nodes])
    ew = np.concatenate([seg_len, radii[arc_circle] * arc_sweep])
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
            sweep = arc_sweep[k] if u == u_nodes[k] else -arc_sweep[k]
            steps = max(1, math.ceil(radii[arc_circle[k]] * abs(sweep) / ARC_STEP))
            th = node_angle[u] + sweep * np.arange(1, steps) / steps
            points.extend(centres[arc_circle[k]] + radii[arc_circle[k]] * np.stack([np.cos(th), np.sin(th)], 1))
        points.append(node_pos[v])
    return length, np.array(points)


def _arcs_clear(centre, radius, start_angle, sweep, fp, need, arena) -> np.ndarray:
    """Which arcs keep `need` from every footprint and stay in the arena, checked every ARC_STEP
    (the midpoints first: that alone rejects most arcs that run through their own box)."""
    def clear_at(k, count):
        pos = np.repeat(np.arange(len(k)), count)        # sample -> position in k
        arc = k[pos]
        within = np.arange(len(pos)) - np.repeat(np.cumsum(count) - count, count)
        th = start_angle[arc] + sweep[arc] * (within + 0.5) / count[pos]
        pts = centre[arc] + radius[arc, None] * np.stack([np.cos(th), np.sin(th)], axis=1)
        good = _in_arena(pts, arena) & _points_clear(pts, fp, need)
        return np.bincount(pos[~good], minlength=len(k)) == 0

    k = np.flatnonzero(clear_at(np.arange(len(sweep)), np.ones(len(sweep), dtype=int)))
    count = np.clip(np.ceil(radius[k] * sweep[k] / ARC_STEP), 1, 10_000).astype(int)
    ok = np.zeros(len(sweep), dtype=bool)
    ok[k[clear_at(k, count)]] = True
    return ok
