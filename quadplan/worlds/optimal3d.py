"""`optimal_length` in a 3-D world (SPEC §7): the shortest path from the start at its take-off altitude to
the goal (`goal3`) around the static obstacles, for the quad as a flat vertical cylinder (radius `inflate`,
default QUAD_RADIUS = 0.27 m; half-height QUAD_HALF_HEIGHT = 0.04 m) that stays inside the arena.

Configuration space: the path is the quad's centre. A solid's obstacle is its Minkowski sum with the
quad's cylinder (not a ball): for a cylinder or yawed box, the footprint grown by R (a disc of radius
r + R, a rectangle with corners rounded by R) over the vertical extent grown by h; for a sphere, the
points whose cylinder comes within r of the ball's centre (quadplan.kernels.solids tests segments
against these sets exactly). The arena bounds the centre: x in [0, size_x], y in [0, size_y] (as in 2-D)
and z in [h, height - h] (the body between the floor and the arena's height; no top without a height;
a start or goal lower or higher widens the range to it).

Method ("visibility-graph-3d+shortening"): exact shortest paths among polyhedra are NP-hard in 3-D
(Canny and Reif), so the route is found on a graph and its length made tight by pulling it taut.
1. Each inflated solid is enclosed in a polyhedron: its grown footprint in a circumscribed polygon
   (POLYGON_SIDES outward normals per full turn; a box's polygon keeps its flat sides), a sphere's
   sum in a stack of SPHERE_BANDS such prisms. Graph nodes are the start, the goal, and points just
   outside the polyhedra's edges: the polygon corners at the top and bottom rims (and every SIDE_STEP
   along long sides, where a path crosses a wall's top), and on the vertical edges at the start's and
   goal's altitudes, every LEVEL_STEP between the rims and where an even climb from start to goal
   would pass. Nodes inside an obstacle or outside the arena are dropped.
2. Edges join every pair of nodes whose segment is clear of the exact inflated solids (checked
   exactly, not against the polyhedra); Dijkstra from both ends gives the shortest route and up to
   CANDIDATES others through nodes off it, within CLASS_SLACK of it (routes passing the obstacles
   differently, one of which may be the optimum's class when the discretisation makes it look longer).
3. Each route is pulled taut against the exact solids (quadplan.kernels.solids.shorten: each vertex
   moves toward the chord of its neighbours as far as stays clear, and slides along the faces and
   edges that hold it back), new vertices are put either side of every bend so that it can spread
   round a curved side, and again, for ROUGH_ROUNDS rounds; the shortest is refined for up to ROUNDS,
   until no bend's new vertices would be nearer than SEGMENT_MIN / 2. A polyline hugging a curved
   side of radius rho with segments s long is longer than the arc by about (s / rho)^2 / 12 of it.

Bound. The value V is the length of a path every segment of which is checked clear of the exact
configuration-space obstacles (to 1e-9 m), so it is never below the optimum: opt <= V. Above it,
V <= (1 + EPSILON) opt with EPSILON = 0.5 %, provided one of the candidate routes is in the optimal
route's class (passes each obstacle on the same side, over or under): its shortening converges to
that class's shortest path, and the stopping rule leaves well under 0.1 % (measured: below 0.05 % on
the tests' worlds). The graph holds a route of the optimal class whenever that class's path with its
bends moved to the nearest nodes is clear and within CLASS_SLACK (the polygons add up to
1/cos(pi/16) - 1 = 1.9 % along curved sides); a gap narrower than the polygons' excess over the solids
(0.02 rho for 16 sides) can hide a class, and V is then the best clear class's length. Tested:
extruded worlds against the exact 2-D value (level and climbing), a low wall, the arena's top, a
window and a ball against their closed forms, random worlds against a finer computation (twice the
sides, half the steps) and for clearance.

Cost: dominated by the node pairs (quadplan.kernels.solids.visible_pairs, O(nodes^2 x solids)):
benchmarks/optimal3d_speed.py.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csr_array
from scipy.sparse.csgraph import dijkstra

from quadplan.flight.airframe import QUAD_RADIUS
from quadplan.kernels import solids as kernels
from quadplan.worlds.scenario import Scenario

METHOD_3D = "visibility-graph-3d+shortening"
EPSILON = 0.005         # the stated bound: V <= (1 + EPSILON) opt (module docstring)
QUAD_HALF_HEIGHT = 0.04  # m: the quad's collision cylinder's vertical half-extent (World.quad_half_height)
POLYGON_SIDES = 16      # outward normals per full turn of a grown footprint (a multiple of 4)
SPHERE_BANDS = 3        # prisms stacked to enclose a sphere's inflated body
SIDE_STEP = 0.5         # m: rim nodes along a long polygon side
LEVEL_STEP = 1.0        # m: nodes on the vertical edges between the rims
NODE_OFFSET = 1e-6      # m: nodes sit this far outside the polyhedra
EPS = 1e-9              # m: a segment may touch an inflated solid, not enter it deeper
PASSES = 400            # shortening passes per round, at most
PASS_TOL = 1e-8         # m: a pass that shortens the path by less ends the round
SEGMENT_MIN = 0.02      # m: segments at a bend are halved until they are no longer than this
TURN_MIN = 1e-3         # rad: a vertex turning by less is no bend
ROUNDS = 10             # refinement rounds, at most
ROUGH_ROUNDS = 2        # rounds for each candidate route before the shortest is refined
CANDIDATES = 4          # graph routes pulled taut, at most (the shortest and others: _routes)
CLASS_SLACK = 0.05      # ... those no longer than this fraction over the shortest


def optimal_length_3d(scenario: Scenario, inflate: float = QUAD_RADIUS, **fineness) -> float:
    """Length of the shortest static path in 3-D (m); math.inf when the goal cannot be reached."""
    return _solve(scenario, inflate, **fineness)[0]


def optimal_path_3d(scenario: Scenario, inflate: float = QUAD_RADIUS, **fineness) -> np.ndarray | None:
    """That path as a polyline (K, 3) from start to goal; None when there is none."""
    return _solve(scenario, inflate, **fineness)[1]


def solid_rows(obstacles) -> np.ndarray:
    """The obstacles as the kernels' rows (quadplan.kernels.solids)."""
    rows = np.zeros((len(obstacles), kernels.SOLID_COLUMNS))
    for k, o in enumerate(obstacles):
        x, y, z = o.origin
        box = o.shape == "box"
        hx, hy = o.half_size if box else (0.0, 0.0)
        kind = kernels.BOX if box else kernels.BALL if o.shape == "sphere" else kernels.DISC
        bound = math.hypot(hx, hy) if box else o.radius
        rows[k] = (kind, x, y, z, o.radius, hx, hy, math.cos(o.yaw), math.sin(o.yaw), o.half_height, bound)
    return rows


def z_range(scenario: Scenario, ends: np.ndarray, h: float) -> tuple[float, float]:
    """Where the quad's centre may be: between the floor and the arena's height, widened to the ends."""
    top = math.inf if scenario.arena_height is None else scenario.arena_height - h
    return min(h, *ends[:, 2]), max(top, *ends[:, 2])


# ------------------------------------------------------------------------------------------------ nodes

def _polygon(centre, rho: float, first: float, count: int, sides: int) -> np.ndarray:
    """`count` corners of the polygon with `sides` outward normals per turn from angle `first` that
    encloses the circle (centre, rho): at rho / cos(pi / sides), midway between the normals."""
    step = 2.0 * math.pi / sides
    theta = first + step * (np.arange(count) + 0.5)
    return np.asarray(centre) + (rho / math.cos(step / 2) + NODE_OFFSET) * np.stack([np.cos(theta), np.sin(theta)], 1)


def _prisms(obstacles, R: float, h: float, sides: int):
    """Enclosing prisms of the inflated solids as (corners (V, 2) in order round, bottom, top): one per
    cylinder or box (its corners rounded by R: a quarter turn of normals each, the flat sides kept), a
    stack of SPHERE_BANDS per sphere (each band's radius the largest of the sum's profile in it,
    R + sqrt(r^2 - (|u| - h)^2) at height u from the centre)."""
    out = []
    for o in obstacles:
        x, y, z = o.origin
        bottom, top = z - o.half_height - h, z + o.half_height + h
        if o.shape == "box":
            c, s = math.cos(o.yaw), math.sin(o.yaw)
            hx, hy = o.half_size
            ring = [_polygon((x + c * sx * hx - s * sy * hy, y + s * sx * hx + c * sy * hy), R,
                             o.yaw + q * math.pi / 2, sides // 4, sides)
                    for q, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1)))]
            out.append((np.concatenate(ring), bottom, top))
        elif o.shape == "cylinder":
            out.append((_polygon((x, y), o.radius + R, 0.0, sides, sides), bottom, top))
        else:
            edges = np.linspace(-(h + o.radius), h + o.radius, SPHERE_BANDS + 1)
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                gap = max((0.0 if lo <= 0.0 <= hi else min(abs(lo), abs(hi))) - h, 0.0)
                rho = R + math.sqrt(max(o.radius ** 2 - gap ** 2, 0.0))
                out.append((_polygon((x, y), rho, 0.0, sides, sides), z + lo - NODE_OFFSET, z + hi + NODE_OFFSET))
    return out


def _densified(ring: np.ndarray, step: float) -> np.ndarray:
    """The closed polygon `ring` with points every `step` (at most) along its sides."""
    nxt = np.roll(ring, -1, axis=0)
    pieces = np.maximum(1, np.ceil(np.hypot(*(nxt - ring).T) / step)).astype(int)
    out = [a + (b - a) * (np.arange(n) / n)[:, None] for a, b, n in zip(ring, nxt, pieces, strict=True)]
    return np.concatenate(out)


def _nodes(prisms, ends: np.ndarray, zlo: float, zhi: float, side_step: float, level_step: float) -> np.ndarray:
    """Graph nodes just outside the enclosing prisms' edges (module docstring, step 1)."""
    pts = [ends]
    for ring, bottom, top in prisms:
        lo, hi = max(bottom, zlo), min(top, zhi)
        if lo > hi:
            continue
        levels = np.concatenate([[z for z in ends[:, 2] if lo <= z <= hi],
                                 np.linspace(lo, hi, max(2, math.ceil((hi - lo) / level_step) + 1))])
        pts.append(np.column_stack([np.repeat(ring, len(levels), axis=0), np.tile(levels, len(ring))]))
        # And where an even climb from start to goal would pass each corner (its progress along the line).
        line = ends[1, :2] - ends[0, :2]
        progress = np.clip((ring - ends[0, :2]) @ line / max(float(line @ line), 1e-12), 0.0, 1.0)
        ramp = ends[0, 2] + progress * (ends[1, 2] - ends[0, 2])
        inside = (ramp >= lo) & (ramp <= hi)
        pts.append(np.column_stack([ring[inside], ramp[inside]]))
        rim = _densified(ring, side_step)
        for z, inside in ((top + NODE_OFFSET, top < zhi), (bottom - NODE_OFFSET, bottom > zlo)):
            if inside:
                pts.append(np.column_stack([rim, np.full(len(rim), z)]))
    return np.concatenate(pts)


# ------------------------------------------------------------------------------------------------ solve

def _clear_scale(rows, ends, R: float, h: float) -> float:
    """The largest factor (<= 1) by which the quad's cylinder may be scaled with both ends clear (a
    hand-written file may put the start or goal nearer an obstacle than the quad's size: the value is
    then for a smaller quad, as in 2-D); 0 when an end is inside a solid."""
    def clear(scale):
        return not any(kernels.segment_blocked(rows, *p, *p, R * scale, h * scale, EPS) for p in ends)

    if clear(1.0):
        return 1.0
    lo, hi = 0.0, 1.0
    if not clear(1e-9):
        return 0.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if clear(mid) else (lo, mid)
    return lo * (1.0 - 1e-6)


def _length(path: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


def _turns(path: np.ndarray) -> np.ndarray:
    """The angle (rad) the polyline turns by at each vertex (0 at the ends)."""
    d = np.diff(path, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None]
    cos = np.clip(np.sum(d[:-1] * d[1:], axis=1), -1.0, 1.0)
    return np.concatenate([[0.0], np.arccos(cos), [0.0]])


def _taut(rows, path: np.ndarray, R: float, h: float, rounds: int = ROUNDS) -> np.ndarray:
    """The route pulled taut (module docstring, step 3)."""
    path = np.ascontiguousarray(path, dtype=float)
    for _ in range(rounds):
        kernels.shorten(rows, path, R, h, EPS, PASSES, PASS_TOL)
        keep = [0]
        for i in range(1, len(path) - 1):     # drop vertices whose neighbours see each other
            if kernels.segment_blocked(rows, *path[keep[-1]], *path[i + 1], R, h, EPS):
                keep.append(i)
        keep.append(len(path) - 1)
        path = path[keep]
        # New vertices either side of each bend, nearer than where its segments touch a curved side
        # (rho tan(turn / 2) from it, rho >= R), so that the bend can spread round that side.
        turns = _turns(path)
        lengths = np.linalg.norm(np.diff(path, axis=0), axis=1)
        bends = np.flatnonzero(turns > TURN_MIN)
        gap = np.minimum(0.5 * np.minimum(lengths[bends - 1], lengths[bends]), 0.5 * R * np.tan(turns[bends] / 2))
        bends, gap = bends[gap > SEGMENT_MIN / 2], gap[gap > SEGMENT_MIN / 2]
        if not len(bends):
            break
        before = path[bends] + (path[bends - 1] - path[bends]) * (gap / lengths[bends - 1])[:, None]
        after = path[bends] + (path[bends + 1] - path[bends]) * (gap / lengths[bends])[:, None]
        # Into segment k go the point after bend k, then the one before bend k + 1.
        at = np.concatenate([bends, bends - 1])
        order = np.lexsort((np.r_[np.zeros(len(bends)), np.ones(len(bends))], at))
        path = np.ascontiguousarray(np.insert(path, at[order] + 1, np.concatenate([after, before])[order], axis=0))
    return path


def _solve(scenario: Scenario, inflate: float, sides: int = POLYGON_SIDES, side_step: float = SIDE_STEP,
           level_step: float = LEVEL_STEP):
    R, h = float(inflate), QUAD_HALF_HEIGHT
    ends = np.array([(*scenario.start, scenario.start_altitude), scenario.goal3], dtype=float)
    statics = scenario.static_obstacles
    rows = solid_rows(statics)
    scale = _clear_scale(rows, ends, R, h)
    if scale == 0.0:
        return math.inf, None
    R, h = R * scale, h * scale
    if not kernels.segment_blocked(rows, *ends[0], *ends[1], R, h, EPS):
        return float(np.linalg.norm(ends[1] - ends[0])), ends
    zlo, zhi = z_range(scenario, ends, QUAD_HALF_HEIGHT)
    nodes = _nodes(_prisms(statics, R, h, sides), ends, zlo, zhi, side_step, level_step)
    sx, sy = scenario.arena
    keep = ((nodes[:, 0] >= 0.0) & (nodes[:, 0] <= sx) & (nodes[:, 1] >= 0.0) & (nodes[:, 1] <= sy)
            & (nodes[:, 2] >= zlo) & (nodes[:, 2] <= zhi))
    keep &= ~kernels.segments_blocked(rows, nodes, nodes, R, h, EPS)
    keep[:2] = True
    nodes = np.ascontiguousarray(nodes[keep])
    pairs, lengths = kernels.visible_pairs(rows, nodes, R, h, EPS)
    if not len(pairs):
        return math.inf, None
    graph = csr_array((np.maximum(lengths, 1e-12), (pairs[:, 0], pairs[:, 1])), shape=(len(nodes), len(nodes)))
    dist, pred = dijkstra(graph, directed=False, indices=[0, 1], return_predecessors=True)
    if not math.isfinite(dist[0, 1]):
        return math.inf, None
    # Each candidate route pulled roughly taut, the shortest of them to the end.
    rough = [_taut(rows, nodes[route], R, h, ROUGH_ROUNDS) for route in _routes(dist, pred)]
    best = _taut(rows, min(rough, key=_length), R, h)
    return _length(best), best


def _routes(dist: np.ndarray, pred: np.ndarray) -> list[np.ndarray]:
    """The graph's shortest route and up to CANDIDATES - 1 others through nodes off the routes taken so
    far, each the shortest through its node, within CLASS_SLACK of the shortest: routes that may pass
    the obstacles differently, one of which can be the optimum's class when the graph's discretisation
    makes it look a little longer than another."""
    def walk(tree, node):
        chain = [node]
        while pred[tree, chain[-1]] >= 0:
            chain.append(int(pred[tree, chain[-1]]))
        return chain

    through = dist[0] + dist[1]
    limit = (1.0 + CLASS_SLACK) * through[1]
    taken = np.zeros(len(through), dtype=bool)
    routes = []
    for node in np.argsort(through, kind="stable"):
        if through[node] > limit or len(routes) == CANDIDATES:
            break
        if taken[node]:
            continue
        route = np.array(walk(0, node)[::-1] + walk(1, node)[1:])
        taken[route] = True
        routes.append(route)
    return routes
