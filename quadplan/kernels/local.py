"""Kernels of the local planners' ticks: the footprint distance, VO's clearance and choice, the path
follower's projection and look-ahead point, APF's repulsion.

An obstacle reaches a kernel as one row of floats (quadplan.planners.packing): position, velocity, then its
footprint as (box, radius, hx, hy, cos, sin), box 1.0 for a yawed rectangle and 0.0 for a disc, the cos and
sin numpy's. Every kernel repeats the numpy arithmetic the planners were first written in, operation for
operation: `np.hypot` is libm's hypot in both backends (Python's `math.hypot` is not), comparisons are
written so that NaN propagates as numpy's minimum and argmin propagate it.
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import kernel

# Columns of an obstacle row.
PX, PY, VX, VY, BOX, RADIUS, HX, HY, COS, SIN = range(10)
# A VO term: an obstacle row, then its horizon (s), number of time samples, half the relative travel between
# two samples, and what is subtracted from its clearance: sub1, then sub2 when nsub is 2.
HORIZON, SAMPLES, HALF_STEP, SUB1, SUB2, NSUB = range(10, 16)
TERM_WIDTH = 16


@kernel
def footprint_distance(box, radius, hx, hy, c, s, dx, dy):
    """geometry.footprint_distance of the offset (dx, dy) from the centre: a disc's or a yawed rectangle's."""
    if box == 0.0:
        return np.hypot(dx, dy) - radius
    lx = abs(c * dx + s * dy) - hx
    ly = abs(-s * dx + c * dy) - hy
    outside = np.hypot(lx if lx > 0.0 or lx != lx else 0.0, ly if ly > 0.0 or ly != ly else 0.0)
    m = lx if lx > ly or lx != lx else ly                     # np.maximum, then np.minimum with 0
    return outside + (m if m < 0.0 or m != m else 0.0)


# -- vo ----------------------------------------------------------------------------------------------------

@kernel
def _sample_time(horizon, n, tstep, i):
    """Sample i of np.linspace(0.0, horizon, n): i * step + 0.0, the last exactly horizon."""
    if i == n - 1:
        return horizon
    if tstep == 0.0:                                          # linspace's underflow branch
        return (i / (n - 1)) * horizon
    return i * tstep + 0.0


@kernel
def _distance_at(term, x, y, cvx, cvy, t):
    """The footprint distance from the candidate's point at time t to the obstacle where it is then."""
    dx = (x + cvx * t) - (term[PX] + term[VX] * t)
    dy = (y + cvy * t) - (term[PY] + term[VY] * t)
    return footprint_distance(term[BOX], term[RADIUS], term[HX], term[HY], term[COS], term[SIN], dx, dy)


@kernel
def _least_distance(term, tstep, margin, walk, x, y, cvx, cvy):
    """numpy's min over the time samples of the distance (vo.py's docstring: the walk around the closest
    approach gives the same float as every sample; NaN propagates only in the exhaustive loop)."""
    horizon, n = term[HORIZON], int(term[SAMPLES])
    if not walk:
        best = _distance_at(term, x, y, cvx, cvy, _sample_time(horizon, n, tstep, 0))
        i = 1
        while i < n and best == best:
            d = _distance_at(term, x, y, cvx, cvy, _sample_time(horizon, n, tstep, i))
            if d < best or d != d:
                best = d
            i += 1
        return best
    if cvx == 0.0 and cvy == 0.0 and term[VX] == 0.0 and term[VY] == 0.0:
        return _distance_at(term, x, y, cvx, cvy, 0.0)        # every sample is the same point
    start = 0
    wx, wy = cvx - term[VX], cvy - term[VY]
    rx, ry = x - term[PX], y - term[PY]
    ww = wx * wx + wy * wy
    if ww > 0.0:
        ts = -(rx * wx + ry * wy) / ww
        if ts > 0.0:
            f = float(n - 1) if ts >= horizon else ts / horizon * float(n - 1) + 0.5
            start = n - 1 if f >= float(n - 1) else int(f)
    best = _distance_at(term, x, y, cvx, cvy, _sample_time(horizon, n, tstep, start))
    for i in range(start + 1, n):
        d = _distance_at(term, x, y, cvx, cvy, _sample_time(horizon, n, tstep, i))
        if d < best:
            best = d
        elif d > best + margin:
            break
    for i in range(start - 1, -1, -1):
        d = _distance_at(term, x, y, cvx, cvy, _sample_time(horizon, n, tstep, i))
        if d < best:
            best = d
        elif d > best + margin:
            break
    return best


@kernel
def _prepare(term, x, y, cand):
    """What a term's clearance needs once per tick: (time step, the walk's margin, its bounding radius,
    whether the walk is safe: finite inputs of sane size)."""
    vmax = 0.0
    for m in range(cand.shape[0]):
        a = abs(cand[m, 0]) + abs(cand[m, 1])
        if not a <= vmax:                                     # NaN sticks
            vmax = a
    scale = (abs(x) + abs(y) + abs(term[PX]) + abs(term[PY])
             + (vmax + abs(term[VX]) + abs(term[VY])) * term[HORIZON] + term[RADIUS] + term[HX] + term[HY]
             + abs(term[COS]) + abs(term[SIN]) + abs(term[SUB1]) + abs(term[SUB2]) + term[HALF_STEP])
    tstep = term[HORIZON] / (term[SAMPLES] - 1.0)
    margin = 1e-9 * (1.0 + scale)
    bound = np.hypot(term[HX], term[HY]) if term[BOX] != 0.0 else term[RADIUS]
    walk = math.isfinite(scale) and scale <= 1e100 and math.isfinite(tstep)
    return tstep, margin, bound, walk


@kernel
def _lower_bound(term, bound, margin, x, y, cvx, cvy):
    """A lower bound on a term's clearance: the closest approach over [0, horizon] of the footprint's bounding
    disc (every sample time lies in it), less the rounding margin. NaN for non-finite inputs."""
    wx, wy = cvx - term[VX], cvy - term[VY]
    rx, ry = x - term[PX], y - term[PY]
    ww = wx * wx + wy * wy
    t = 0.0
    if ww > 0.0:
        t = -(rx * wx + ry * wy) / ww
        t = 0.0 if t < 0.0 else (term[HORIZON] if t > term[HORIZON] else t)
    ex, ey = rx + wx * t, ry + wy * t
    lb = math.sqrt(ex * ex + ey * ey) - bound - term[HALF_STEP] - term[SUB1] - margin
    return lb - term[SUB2] if term[NSUB] == 2.0 else lb


@kernel
def horizon_clearance(x, y, cand, term, out, walk):
    """vo.py's horizon clearance of every candidate velocity cand (M, 2) against one term: the least footprint
    distance over the time samples, less half their spacing, into out (M,). walk False: every sample."""
    tstep, margin, _, safe = _prepare(term, x, y, cand)
    for m in range(cand.shape[0]):
        out[m] = _least_distance(term, tstep, margin, walk and safe, x, y, cand[m, 0], cand[m, 1]) - term[HALF_STEP]


@kernel
def vo_clearance(x, y, cand, terms, out):
    """out[m] = min over the terms (K, TERM_WIDTH) of horizon_clearance - sub1 [- sub2], inf with no term.

    The minimum does not depend on the order of the terms (NaN propagates whatever the order), so each
    candidate takes them by increasing lower bound and stops at the first whose bound exceeds the minimum so
    far: none of the rest can lower it."""
    k_count = terms.shape[0]
    prep = np.empty((k_count, 3))
    walks = np.empty(k_count, dtype=np.bool_)
    for k in range(k_count):
        tstep, margin, bound, walk = _prepare(terms[k], x, y, cand)
        prep[k, 0], prep[k, 1], prep[k, 2], walks[k] = tstep, margin, bound, walk
    lb = np.empty(k_count)
    order = np.empty(k_count, dtype=np.int64)
    for m in range(cand.shape[0]):
        cvx, cvy = cand[m, 0], cand[m, 1]
        for k in range(k_count):                              # insertion sort: a few terms
            b = _lower_bound(terms[k], prep[k, 2], prep[k, 1], x, y, cvx, cvy) if walks[k] else -math.inf
            b = -math.inf if b != b else b                    # NaN: always evaluated
            j = k
            while j > 0 and lb[j - 1] > b:
                lb[j] = lb[j - 1]
                order[j] = order[j - 1]
                j -= 1
            lb[j] = b
            order[j] = k
        c_min = math.inf
        for j in range(k_count):
            if lb[j] > c_min:                                 # false while c_min is NaN
                break
            k = order[j]
            term = terms[k]
            c = _least_distance(term, prep[k, 0], prep[k, 1], walks[k], x, y, cvx, cvy) - term[HALF_STEP]
            c = c - term[SUB1]
            if term[NSUB] == 2.0:
                c = c - term[SUB2]
            if (c < c_min or c != c) and c_min == c_min:      # np.minimum: NaN propagates
                c_min = c
        out[m] = c_min


@kernel
def vo_choose(cand, clearance, px, py, has_previous, qx, qy, smoothing):
    """The choice of VelocityObstacle.plan: among the admissible candidates (clearance > 0) the first of least
    |v - preferred| + smoothing |v - previous| (np.argmin), else the first of largest clearance (np.argmax,
    hover among them: braking). Returns (index, number admissible)."""
    admissible = 0
    for m in range(cand.shape[0]):
        if clearance[m] > 0.0:
            admissible += 1
    best = -1
    if admissible > 0:
        least = 0.0
        for m in range(cand.shape[0]):
            cost = math.inf
            if clearance[m] > 0.0:
                cost = np.hypot(cand[m, 0] - px, cand[m, 1] - py)
                if has_previous:
                    cost = cost + smoothing * np.hypot(cand[m, 0] - qx, cand[m, 1] - qy)
            if best < 0 or cost < least or (cost != cost and least == least):
                best, least = m, cost
            if least != least:
                break
    else:
        most = 0.0
        for m in range(cand.shape[0]):
            c = clearance[m]
            if best < 0 or c > most or (c != c and most == most):
                best, most = m, c
            if most != most:
                break
    return best, admissible


@kernel
def vo_select(x, y, cand, terms, clearance, px, py, has_previous, qx, qy, smoothing):
    """vo_clearance into `clearance`, then vo_choose: one call per tick."""
    vo_clearance(x, y, cand, terms, clearance)
    return vo_choose(cand, clearance, px, py, has_previous, qx, qy, smoothing)


# -- the path follower -------------------------------------------------------------------------------------

@kernel
def _search_right(arc, v):
    """np.searchsorted(arc, v, side="right"): the first index whose value is > v."""
    lo, hi = 0, arc.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if v < arc[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@kernel
def follow_project(path, arc, segment, progress, lookahead, x, y):
    """PathFollower's projection: (segment, progress) of the closest point to (x, y) on the segments within
    2 x lookahead ahead of `progress`, kept only if it is not behind it."""
    n = path.shape[0]
    end = max(_search_right(arc, progress + 2.0 * lookahead), segment + 1)
    end = min(end, n - 1)
    k = -1
    best, tk, l2k = 0.0, 0.0, 0.0
    for i in range(segment, end):
        ax, ay = path[i, 0], path[i, 1]
        dx, dy = path[i + 1, 0] - ax, path[i + 1, 1] - ay
        l2 = dx * dx + dy * dy
        t = ((x - ax) * dx + (y - ay) * dy) / (l2 if l2 > 0.0 else 1.0)
        t = 0.0 if t < 0.0 else t                             # np.clip(t, 0, 1)
        t = 1.0 if t > 1.0 else t
        fx, fy = ax + t * dx - x, ay + t * dy - y
        e = fx * fx + fy * fy
        if k < 0 or e < best or (e != e and best == best):    # np.argmin: the first least
            k, best, tk, l2k = i, e, t, l2
    s = arc[k] + tk * math.sqrt(l2k)
    if s >= progress:
        return k, s
    return segment, progress


@kernel
def follow_point(path, arc, s):
    """PathFollower.point_at: the point at arc length s along the path, clipped to its ends."""
    n = path.shape[0]
    s = 0.0 if s < 0.0 else s                                 # min(max(s, 0.0), arc[-1])
    s = arc[n - 1] if arc[n - 1] < s else s
    k = min(_search_right(arc, s) - 1, n - 2)
    length = arc[k + 1] - arc[k]
    t = 0.0 if length <= 0.0 else (s - arc[k]) / length
    return path[k, 0] + t * (path[k + 1, 0] - path[k, 0]), path[k, 1] + t * (path[k + 1, 1] - path[k, 1])


@kernel
def arc_lengths(path, out):
    """out[k] = the length of the polyline `path` (N, 2) up to its waypoint k: np.cumsum of the legs'
    np.hypot after a 0, the same floats (numpy's cumsum adds in order)."""
    total = 0.0
    out[0] = total
    for k in range(1, path.shape[0]):
        total += np.hypot(path[k, 0] - path[k - 1, 0], path[k, 1] - path[k - 1, 1])
        out[k] = total


@kernel
def follow(path, arc, segment, progress, lookahead, x, y):
    """One tick of the follower: the projection, then the carrot `lookahead` ahead of it.
    Returns (segment, progress, carrot x, carrot y)."""
    segment, progress = follow_project(path, arc, segment, progress, lookahead, x, y)
    cx, cy = follow_point(path, arc, progress + lookahead)
    return segment, progress, cx, cy


@kernel
def follow3d(path, legs, lengths, arc, segment, progress, lookahead, x, y, z):
    """PathFollower3D's tick on a 3-D polyline (legs = its differences, lengths = their norms, arc = the
    arc length at each point): the projection (the closest point on the legs from `segment` on that begin
    within 2 x lookahead of `progress`, never behind it) and the carrot `lookahead` ahead of it.
    Returns (segment, progress, carrot x, y, z)."""
    best, best_s, best_k = math.inf, progress, segment
    for k in range(segment, lengths.shape[0]):
        if arc[k] > progress + 2.0 * lookahead:
            break
        length = lengths[k]
        ax, ay, az = path[k, 0], path[k, 1], path[k, 2]
        lx, ly, lz = legs[k, 0], legs[k, 1], legs[k, 2]
        u = 0.0
        if length != 0.0:
            u = ((x - ax) * lx + (y - ay) * ly + (z - az) * lz) / (length * length)
            u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
        s = arc[k] + u * length
        if s < progress:
            s = progress
            u = (progress - arc[k]) / length if length != 0.0 else 0.0
        ex, ey, ez = ax + u * lx - x, ay + u * ly - y, az + u * lz - z
        d = math.sqrt(ex * ex + ey * ey + ez * ez)
        if d < best:
            best, best_s, best_k = d, s, k
    cx, cy, cz = follow_point3d(path, legs, lengths, arc, best_s + lookahead)
    return best_k, best_s, cx, cy, cz


@kernel
def follow_point3d(path, legs, lengths, arc, s):
    """PathFollower3D.point_at: the point at arc length s along the polyline, clipped to its ends."""
    m = lengths.shape[0]
    s = 0.0 if s < 0.0 else s
    s = arc[m] if arc[m] < s else s
    k = min(_search_right(arc, s) - 1, m - 1)
    if lengths[k] == 0.0:
        return path[k, 0], path[k, 1], path[k, 2]
    t = (s - arc[k]) / lengths[k]
    return path[k, 0] + t * legs[k, 0], path[k, 1] + t * legs[k, 1], path[k, 2] + t * legs[k, 2]


# -- apf ---------------------------------------------------------------------------------------------------

@kernel
def apf_repulsion(x, y, obstacles, quad_radius, rho0, eta, eps, min_rho, power):
    """APF's repulsion: the sum over the obstacles (rows) within rho0 of eta (1/rho - 1/rho0) / rho**power x
    the footprint's outward normal by central differences. `power` is 2.0, passed in so that the compiled
    code calls libm's pow as Python's ** does (a constant 2 would become rho * rho, which rounds otherwise
    in about one case in a thousand)."""
    rx, ry, twice = 0.0, 0.0, 2.0 * eps
    for k in range(obstacles.shape[0]):
        o = obstacles[k]
        box, radius, hx, hy, c, s = o[BOX], o[RADIUS], o[HX], o[HY], o[COS], o[SIN]
        dx, dy = x - o[PX], y - o[PY]
        rho = footprint_distance(box, radius, hx, hy, c, s, dx, dy) - quad_radius
        if rho > rho0:
            continue
        # the probes xy + [[eps, 0], [-eps, 0], [0, eps], [0, -eps]], each less the centre
        nx = (footprint_distance(box, radius, hx, hy, c, s, (x + eps) - o[PX], (y + 0.0) - o[PY])
              - footprint_distance(box, radius, hx, hy, c, s, (x + -eps) - o[PX], (y + 0.0) - o[PY])) / twice
        ny = (footprint_distance(box, radius, hx, hy, c, s, (x + 0.0) - o[PX], (y + eps) - o[PY])
              - footprint_distance(box, radius, hx, hy, c, s, (x + 0.0) - o[PX], (y + -eps) - o[PY])) / twice
        rho = min_rho if min_rho > rho else rho               # max(rho, min_rho)
        coef = eta * (1.0 / rho - 1.0 / rho0) / rho ** power
        rx = rx + coef * nx
        ry = ry + coef * ny
    return rx, ry
