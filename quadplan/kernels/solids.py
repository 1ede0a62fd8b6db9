"""Kernels of the 3-D shortest path (quadplan/worlds/optimal3d.py): segments against inflated solids.

The quad is a flat vertical cylinder (radius R, half-height h), so the configuration-space obstacle of a
solid is its Minkowski sum with that cylinder. For a prism (cylinder or yawed box: a footprint F over a
vertical interval I) that sum is (F grown by R) x (I grown by h), and a segment meets it exactly when its
part inside the grown slab comes closer than R to F: a 2-D segment distance. For a ball (radius r,
centre c) the sum is {p : dist(c - p, C) < r} with C the quad's cylinder at the origin; along a segment
that distance is a convex function of the parameter, minimised by golden-section search.

Solids arrive as rows (n, SOLID_COLUMNS): kind (0 prism with a disc footprint, 1 prism with a box
footprint, 2 ball), centre x, y, z, radius, box half sizes hx, hy, cos and sin of the yaw, half-height,
horizontal bounding radius. "Blocked" means closer than eps inside the obstacle: touching is free (a
shortest path runs along the boundary).
"""

from __future__ import annotations

import numpy as np

from quadplan.kernels import kernel

SOLID_COLUMNS = 11
DISC, BOX, BALL = 0.0, 1.0, 2.0
GOLDEN = 0.6180339887498949
BALL_ITERATIONS = 64     # golden-section steps: the interval shrinks to 0.618^64 ~ 4e-14 of the segment


@kernel(inline=True)
def _point_segment(px, py, ax, ay, bx, by):
    """Distance from (px, py) to the segment a-b in the plane."""
    dx, dy = bx - ax, by - ay
    qx, qy = px - ax, py - ay
    n = dx * dx + dy * dy
    u = 0.0 if n <= 0.0 else (qx * dx + qy * dy) / n
    u = min(max(u, 0.0), 1.0)
    return np.hypot(qx - u * dx, qy - u * dy)


@kernel(inline=True)
def _rect_point(px, py, hx, hy):
    """Signed distance from (px, py) to the rectangle |x| <= hx, |y| <= hy."""
    lx, ly = abs(px) - hx, abs(py) - hy
    return np.hypot(max(lx, 0.0), max(ly, 0.0)) + min(max(lx, ly), 0.0)


@kernel(inline=True)
def _clip(t0, t1, a, d, half):
    """The parameters [t0, t1] of a + t d (one coordinate) narrowed to |a + t d| <= half (empty: t0 > t1)."""
    if d == 0.0:
        return (t0, t1) if abs(a) <= half else (1.0, 0.0)
    u, v = (-half - a) / d, (half - a) / d
    return max(t0, min(u, v)), min(t1, max(u, v))


@kernel(inline=True)
def _rect_segment(ax, ay, bx, by, hx, hy):
    """Distance from the segment a-b to the rectangle |x| <= hx, |y| <= hy (0 when they meet)."""
    t0, t1 = _clip(0.0, 1.0, ax, bx - ax, hx)
    t0, t1 = _clip(t0, t1, ay, by - ay, hy)
    if t0 <= t1:
        return 0.0
    # Disjoint convex sets: the distance is attained at a vertex of one of them.
    dist = min(_rect_point(ax, ay, hx, hy), _rect_point(bx, by, hx, hy))
    dist = min(dist, _point_segment(hx, hy, ax, ay, bx, by), _point_segment(-hx, hy, ax, ay, bx, by))
    return min(dist, _point_segment(-hx, -hy, ax, ay, bx, by), _point_segment(hx, -hy, ax, ay, bx, by))


@kernel(inline=True)
def _ball_gap(cx, cy, cz, r, px, py, pz, R, h):
    """Distance from the ball's centre to the quad's cylinder at p, less the ball's radius."""
    across = max(np.hypot(cx - px, cy - py) - R, 0.0)
    up = max(abs(cz - pz) - h, 0.0)
    return np.hypot(across, up) - r


@kernel(inline=True)
def _blocked_by(row, ax, ay, az, bx, by, bz, R, h, eps):
    """Whether the segment a-b enters the inflated solid `row` deeper than eps."""
    kind, cx, cy, cz = row[0], row[1], row[2], row[3]
    reach = row[10] + R
    if (max(ax, bx) < cx - reach or min(ax, bx) > cx + reach or max(ay, by) < cy - reach
            or min(ay, by) > cy + reach or max(az, bz) < cz - row[9] - h or min(az, bz) > cz + row[9] + h):
        return False
    if kind == BALL:
        dx, dy, dz = bx - ax, by - ay, bz - az
        # The quad's cylinder holds its centre and lies within hypot(R, h) of it: decide by the
        # segment's distance to the ball's centre where that settles it.
        n = dx * dx + dy * dy + dz * dz
        u = 0.0 if n <= 0.0 else ((cx - ax) * dx + (cy - ay) * dy + (cz - az) * dz) / n
        u = min(max(u, 0.0), 1.0)
        near = np.sqrt((ax + u * dx - cx) ** 2 + (ay + u * dy - cy) ** 2 + (az + u * dz - cz) ** 2)
        if near >= row[4] + np.hypot(R, h):
            return False
        if near < row[4] - eps:
            return True
        lo, hi = 0.0, 1.0
        for _ in range(BALL_ITERATIONS):
            u = hi - GOLDEN * (hi - lo)
            v = lo + GOLDEN * (hi - lo)
            fu = _ball_gap(cx, cy, cz, row[4], ax + u * dx, ay + u * dy, az + u * dz, R, h)
            fv = _ball_gap(cx, cy, cz, row[4], ax + v * dx, ay + v * dy, az + v * dz, R, h)
            if fu < -eps or fv < -eps:
                return True
            if fu <= fv:
                hi = v
            else:
                lo = u
        return False
    # The part of the segment inside the slab grown by h (shrunk by eps: running along a face is free).
    lo_z, hi_z = cz - row[9] - h + eps, cz + row[9] + h - eps
    t0, t1 = 0.0, 1.0
    dz = bz - az
    if dz == 0.0:
        if not lo_z < az < hi_z:
            return False
    else:
        u, v = (lo_z - az) / dz, (hi_z - az) / dz
        t0, t1 = max(t0, min(u, v)), min(t1, max(u, v))
        if t0 >= t1:
            return False
    px, py = ax + t0 * (bx - ax) - cx, ay + t0 * (by - ay) - cy
    qx, qy = ax + t1 * (bx - ax) - cx, ay + t1 * (by - ay) - cy
    if kind == DISC:
        return _point_segment(0.0, 0.0, px, py, qx, qy) < row[4] + R - eps
    c, s = row[7], row[8]
    return _rect_segment(c * px + s * py, -s * px + c * py, c * qx + s * qy, -s * qx + c * qy,
                         row[5], row[6]) < R - eps


@kernel
def segment_blocked(solids, ax, ay, az, bx, by, bz, R, h, eps):
    """Whether the segment a-b enters any inflated solid deeper than eps."""
    for k in range(solids.shape[0]):   # noqa: SIM110 (numba compiles no generator for any())
        if _blocked_by(solids[k], ax, ay, az, bx, by, bz, R, h, eps):
            return True
    return False


@kernel
def segments_blocked(solids, a, b, R, h, eps):
    """segment_blocked for the segments a[i]-b[i] (both (m, 3))."""
    out = np.zeros(a.shape[0], dtype=np.bool_)
    for i in range(a.shape[0]):
        out[i] = segment_blocked(solids, a[i, 0], a[i, 1], a[i, 2], b[i, 0], b[i, 1], b[i, 2], R, h, eps)
    return out


@kernel
def visible_pairs(solids, nodes, R, h, eps):
    """Every pair i < j of nodes (n, 3) whose segment is clear, as (pairs (m, 2), lengths (m,)).

    The solid that blocked the last segment is tried first: neighbouring segments from one node are
    mostly blocked by the same solid."""
    n = nodes.shape[0]
    pairs = np.empty((n * (n - 1) // 2, 2), dtype=np.int64)
    m = 0
    last = 0
    for i in range(n):
        ax, ay, az = nodes[i, 0], nodes[i, 1], nodes[i, 2]
        for j in range(i + 1, n):
            bx, by, bz = nodes[j, 0], nodes[j, 1], nodes[j, 2]
            if solids.shape[0] and _blocked_by(solids[last], ax, ay, az, bx, by, bz, R, h, eps):
                continue
            blocked = False
            for k in range(solids.shape[0]):
                if k != last and _blocked_by(solids[k], ax, ay, az, bx, by, bz, R, h, eps):
                    blocked = True
                    last = k
                    break
            if not blocked:
                pairs[m, 0], pairs[m, 1] = i, j
                m += 1
    lengths = np.empty(m)
    for k in range(m):
        i, j = pairs[k, 0], pairs[k, 1]
        lengths[k] = np.sqrt((nodes[i, 0] - nodes[j, 0]) ** 2 + (nodes[i, 1] - nodes[j, 1]) ** 2
                             + (nodes[i, 2] - nodes[j, 2]) ** 2)
    return pairs[:m].copy(), lengths


@kernel(inline=True)
def _bend(ax, ay, az, px, py, pz, bx, by, bz):
    """|a - p| + |p - b|: the length of the two segments at vertex p."""
    return (np.sqrt((ax - px) ** 2 + (ay - py) ** 2 + (az - pz) ** 2)
            + np.sqrt((bx - px) ** 2 + (by - py) ** 2 + (bz - pz) ** 2))


@kernel
def _try_move(solids, path, i, dx, dy, dz, reach, R, h, eps):
    """Where vertex i may go along (dx, dy, dz): the place within `reach` times the direction where its
    two segments are shortest (golden section: their length is convex along a line), or the largest of
    1/2, 1/4, ... 1/2^20 of that move that keeps them clear. Returns (the length saved: 0 for none, x,
    y, z)."""
    ax, ay, az = path[i - 1, 0], path[i - 1, 1], path[i - 1, 2]
    bx, by, bz = path[i + 1, 0], path[i + 1, 1], path[i + 1, 2]
    px, py, pz = path[i, 0], path[i, 1], path[i, 2]
    lo, hi = 0.0, reach
    for _ in range(48):
        u = hi - GOLDEN * (hi - lo)
        v = lo + GOLDEN * (hi - lo)
        if (_bend(ax, ay, az, px + u * dx, py + u * dy, pz + u * dz, bx, by, bz)
                <= _bend(ax, ay, az, px + v * dx, py + v * dy, pz + v * dz, bx, by, bz)):
            hi = v
        else:
            lo = u
    step = 0.5 * (lo + hi)
    here = _bend(ax, ay, az, px, py, pz, bx, by, bz)
    for _ in range(21):
        qx, qy, qz = px + step * dx, py + step * dy, pz + step * dz
        saved = here - _bend(ax, ay, az, qx, qy, qz, bx, by, bz)
        if saved <= 0.0:
            break
        if (not segment_blocked(solids, ax, ay, az, qx, qy, qz, R, h, eps)
                and not segment_blocked(solids, qx, qy, qz, bx, by, bz, R, h, eps)):
            return saved, qx, qy, qz
        step *= 0.5
    return 0.0, px, py, pz


@kernel
def _slide(solids, path, i, R, h, eps):
    """Move vertex i along a face or an edge of the solids next to it: of the steepest descent of its
    two segments' length projected on the lines and planes those faces and edges lie in (the vertical
    and the horizontal, a box's sides, a round body's tangent and radius), the move that saves most.
    Returns the distance moved (0: none saves)."""
    ax, ay, az = path[i - 1, 0], path[i - 1, 1], path[i - 1, 2]
    bx, by, bz = path[i + 1, 0], path[i + 1, 1], path[i + 1, 2]
    px, py, pz = path[i, 0], path[i, 1], path[i, 2]
    na = np.sqrt((ax - px) ** 2 + (ay - py) ** 2 + (az - pz) ** 2)
    nb = np.sqrt((bx - px) ** 2 + (by - py) ** 2 + (bz - pz) ** 2)
    if na <= 0.0 or nb <= 0.0:
        return 0.0
    gx, gy, gz = (ax - px) / na + (bx - px) / nb, (ay - py) / na + (by - py) / nb, (az - pz) / na + (bz - pz) / nb
    reach = na + nb
    best, bx_, by_, bz_ = 0.0, px, py, pz
    # The vertical line and the horizontal plane.
    for dx, dy, dz in ((0.0, 0.0, gz), (gx, gy, 0.0)):
        saved, qx, qy, qz = _try_move(solids, path, i, dx, dy, dz, reach, R, h, eps)
        if saved > best:
            best, bx_, by_, bz_ = saved, qx, qy, qz
    for k in range(solids.shape[0]):
        row = solids[k]
        near = row[10] + R + 0.01
        if abs(px - row[1]) > near or abs(py - row[2]) > near or abs(pz - row[3]) > row[9] + h + 0.01:
            continue
        if row[0] == BOX:
            e1x, e1y, e2x, e2y = row[7], row[8], -row[8], row[7]
        else:
            rx, ry = px - row[1], py - row[2]
            n = np.hypot(rx, ry)
            if n <= 0.0:
                continue
            e1x, e1y, e2x, e2y = -ry / n, rx / n, rx / n, ry / n
        for j in range(2):
            ex, ey = (e1x, e1y) if j == 0 else (e2x, e2y)
            along = gx * ex + gy * ey
            # Along the horizontal line (an edge), and in the vertical plane across it (a face).
            for dx, dy, dz in ((along * ex, along * ey, 0.0), (gx - along * ex, gy - along * ey, gz)):
                saved, qx, qy, qz = _try_move(solids, path, i, dx, dy, dz, reach, R, h, eps)
                if saved > best:
                    best, bx_, by_, bz_ = saved, qx, qy, qz
    moved = np.sqrt((bx_ - px) ** 2 + (by_ - py) ** 2 + (bz_ - pz) ** 2)
    path[i, 0], path[i, 1], path[i, 2] = bx_, by_, bz_
    return moved


@kernel
def shorten(solids, path, R, h, eps, passes, tol):
    """Pull the polyline `path` (k, 3) taut in place, its ends fixed, every segment kept clear; returns the
    passes made.

    Each pass moves every inner vertex in turn: toward the nearest point of the chord between its
    neighbours (where its two segments would be one straight line), by the largest of the steps 1, 1/2,
    ... 1/2^20 of the way that keeps both of them clear; when a solid holds it back, then also along the
    faces and edges next to it (`_slide`). Stops after `passes`, or after a pass that shortened the
    path by less than `tol` (m). The length never grows: every move shortens."""
    k = path.shape[0]
    done = 0
    for _ in range(passes):
        done += 1
        before = 0.0
        for i in range(1, k):
            before += np.sqrt((path[i, 0] - path[i - 1, 0]) ** 2 + (path[i, 1] - path[i - 1, 1]) ** 2
                              + (path[i, 2] - path[i - 1, 2]) ** 2)
        for i in range(1, k - 1):
            ax, ay, az = path[i - 1, 0], path[i - 1, 1], path[i - 1, 2]
            bx, by, bz = path[i + 1, 0], path[i + 1, 1], path[i + 1, 2]
            px, py, pz = path[i, 0], path[i, 1], path[i, 2]
            dx, dy, dz = bx - ax, by - ay, bz - az
            n = dx * dx + dy * dy + dz * dz
            u = 0.0 if n <= 0.0 else ((px - ax) * dx + (py - ay) * dy + (pz - az) * dz) / n
            u = min(max(u, 0.0), 1.0)
            tx, ty, tz = ax + u * dx - px, ay + u * dy - py, az + u * dz - pz
            step = 1.0
            for _ in range(21):
                qx, qy, qz = px + step * tx, py + step * ty, pz + step * tz
                if (not segment_blocked(solids, ax, ay, az, qx, qy, qz, R, h, eps)
                        and not segment_blocked(solids, qx, qy, qz, bx, by, bz, R, h, eps)):
                    path[i, 0], path[i, 1], path[i, 2] = qx, qy, qz
                    break
                step *= 0.5
            if step < 1.0:    # held back by a solid: slide along it too
                _slide(solids, path, i, R, h, eps)
        after = 0.0
        for i in range(1, k):
            after += np.sqrt((path[i, 0] - path[i - 1, 0]) ** 2 + (path[i, 1] - path[i - 1, 1]) ** 2
                             + (path[i, 2] - path[i - 1, 2]) ** 2)
        if before - after < tol:
            break
    return done
