"""Kernels of `vo3d`'s tick: each candidate velocity's clearance over its horizon against solids moving at
their observed velocity, and the choice among the candidates.

A term is an obstacle row of quadplan.kernels.space (centre, velocity, solid: `space.ROW_WIDTH` columns),
then its acceleration (3), its horizon (s), its number of time samples, half the largest relative travel
between two samples, and the margin subtracted from its clearance. The obstacle is predicted at
c + u t + a t^2 / 2 (u its velocity, a its acceleration), and the clearance of candidate v against it is

    min over the samples t_i = i horizon / (n - 1) of space.clearance(row, p + v t_i - a t_i^2 / 2, t_i)
        - half step - margin

(the quad shifted by -a t^2 / 2 against the row moved on at u: the same relative position).
`space.clearance` is 1-Lipschitz in the quad's position (the excesses over the grown footprint and over
the vertical slab are each 1-Lipschitz in their own coordinates, and the corner formula joins them
as a Euclidean norm), so no time between two samples can be closer by more than half their relative
travel: the sampled value is a lower bound of the continuous one.
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import kernel
from quadplan.kernels.space import HH, HX, HY, KIND, PRISM_BOX, PX, PY, PZ, RADIUS, ROW_WIDTH, VX, VY, VZ, clearance

# Columns of a term after its row.
AX, AY, AZ, HORIZON, SAMPLES, HALF_STEP, MARGIN = range(ROW_WIDTH, ROW_WIDTH + 7)
TERM_WIDTH = ROW_WIDTH + 7


SAMPLE = 0.05      # m, the largest relative travel between two time samples of a term


@kernel
def near_terms(rows, moving, accel, x, y, z, quad_radius, quad_half_height, own, horizon, static_horizon, margin,
               static_margin, out):
    """The terms (module docstring) of the obstacle `rows` (n, ROW_WIDTH) that some candidate could come within
    its margin of within its horizon, into `out` (at least n, TERM_WIDTH): movers (`moving`) over `horizon` with
    `margin`, then the static ones over `static_horizon` with `static_margin`, each in row order; returns
    their number. A row is near when its centre lies within relative x horizon + bound + margin of the quad
    at (x, y, z), relative = own + its speed + |its acceleration| x horizon (a bound on the speed between
    them over the horizon; `own` the quad's) and bound the radius of a ball holding it grown by the quad's
    cylinder; its samples number max(2, ceil(relative x horizon / SAMPLE) + 1). Norms and hypots as numpy's
    (the squares summed in order, then the root)."""
    n = 0
    for movers in (True, False):
        for r in range(rows.shape[0]):
            if moving[r] != movers:
                continue
            h, m = (horizon, margin) if movers else (static_horizon, static_margin)
            row = rows[r]
            across = np.hypot(row[HX], row[HY]) if row[KIND] == PRISM_BOX else row[RADIUS]
            bound = np.hypot(across + quad_radius, row[HH] + quad_half_height)
            speed = math.sqrt(row[VX] * row[VX] + row[VY] * row[VY] + row[VZ] * row[VZ])
            a = math.sqrt(accel[r, 0] * accel[r, 0] + accel[r, 1] * accel[r, 1] + accel[r, 2] * accel[r, 2])
            relative = own + speed + a * h
            dx, dy, dz = row[PX] - x, row[PY] - y, row[PZ] - z
            if not math.sqrt(dx * dx + dy * dy + dz * dz) <= relative * h + bound + m:
                continue
            for c in range(ROW_WIDTH):
                out[n, c] = row[c]
            out[n, AX], out[n, AY], out[n, AZ] = accel[r, 0], accel[r, 1], accel[r, 2]
            samples = max(2.0, math.ceil(relative * h / SAMPLE) + 1.0)
            out[n, HORIZON], out[n, SAMPLES] = h, samples
            out[n, HALF_STEP], out[n, MARGIN] = 0.5 * relative * h / (samples - 1.0), m
            n += 1
    return n


@kernel(inline=True)
def _bound(term, quad_radius, quad_half_height):
    """Radius of a ball about the solid's centre holding the solid grown by the quad's cylinder."""
    across = math.sqrt(term[HX] * term[HX] + term[HY] * term[HY]) if term[KIND] == PRISM_BOX else term[RADIUS]
    return math.sqrt((across + quad_radius) ** 2 + (term[HH] + quad_half_height) ** 2)


@kernel(inline=True)
def _approach(term, x, y, z, vx, vy, vz):
    """A lower bound on the distance between the quad's centre flying at (vx, vy, vz) and the solid's centre
    over the term's horizon: the least without the acceleration, less the most the acceleration moves it."""
    wx, wy, wz = vx - term[VX], vy - term[VY], vz - term[VZ]
    rx, ry, rz = x - term[PX], y - term[PY], z - term[PZ]
    ww = wx * wx + wy * wy + wz * wz
    t = 0.0
    if ww > 0.0:
        t = -(rx * wx + ry * wy + rz * wz) / ww
        t = 0.0 if t < 0.0 else (term[HORIZON] if t > term[HORIZON] else t)
    ex, ey, ez = rx + wx * t, ry + wy * t, rz + wz * t
    a = math.sqrt(term[AX] * term[AX] + term[AY] * term[AY] + term[AZ] * term[AZ])
    return math.sqrt(ex * ex + ey * ey + ez * ez) - 0.5 * a * term[HORIZON] * term[HORIZON]


@kernel(inline=True)
def horizon_clearance(term, x, y, z, vx, vy, vz, quad_radius, quad_half_height):
    """One candidate's sampled clearance against one term (module docstring)."""
    n = int(term[SAMPLES])
    horizon = term[HORIZON]
    best = math.inf
    for i in range(n):
        t = horizon if i == n - 1 else i * (horizon / (n - 1))
        drop = 0.5 * t * t
        c = clearance(term, x + vx * t - term[AX] * drop, y + vy * t - term[AY] * drop, z + vz * t - term[AZ] * drop,
                      t, quad_radius, quad_half_height)
        if c < best:
            best = c
    return best - term[HALF_STEP] - term[MARGIN]


@kernel
def candidate_clearances(x, y, z, cand, terms, quad_radius, quad_half_height, floor, top, level_horizon,
                         level_margin, out):
    """out[m] = the least over the terms (K, TERM_WIDTH) of candidate m's (cand (M, 3)) clearance, and of
    its clearance to the floor at `floor` and a solid top at `top` (inf: none) over `level_horizon` s less
    `level_margin` (planes: the least is at an end). Terms whose bounding balls stay farther apart than
    the least so far cannot lower it and are skipped."""
    for m in range(cand.shape[0]):
        out[m] = candidate_clearance(x, y, z, cand[m, 0], cand[m, 1], cand[m, 2], terms, quad_radius,
                                     quad_half_height, floor, top, level_horizon, level_margin)


@kernel(inline=True)
def candidate_clearance(x, y, z, vx, vy, vz, terms, quad_radius, quad_half_height, floor, top, level_horizon,
                        level_margin):
    """One candidate velocity's clearance (`candidate_clearances`)."""
    z_end = z + vz * level_horizon
    low = z if z < z_end else z_end
    high = z if z > z_end else z_end
    best = min(low - quad_half_height - floor, top - high - quad_half_height) - level_margin
    for k in range(terms.shape[0]):
        term = terms[k]
        lower = (_approach(term, x, y, z, vx, vy, vz) - _bound(term, quad_radius, quad_half_height)
                 - term[HALF_STEP] - term[MARGIN])
        if lower >= best:
            continue
        c = horizon_clearance(term, x, y, z, vx, vy, vz, quad_radius, quad_half_height)
        if c < best:
            best = c
    return best


@kernel
def choose(cand, clearance_of, px, py, pz, has_previous, qx, qy, qz, smoothing):
    """Among the admissible candidates (clearance > 0) the first of least |v - preferred| + smoothing
    |v - previous|; with none admissible the first of largest clearance (hovering is a candidate: braking).
    Returns (index, number admissible)."""
    admissible = 0
    for m in range(cand.shape[0]):
        if clearance_of[m] > 0.0:
            admissible += 1
    best, least = 0, math.inf
    if admissible == 0:
        least = -math.inf
        for m in range(cand.shape[0]):
            if clearance_of[m] > least:
                best, least = m, clearance_of[m]
        return best, 0
    for m in range(cand.shape[0]):
        if not clearance_of[m] > 0.0:
            continue
        cost = _cost(cand, m, px, py, pz, has_previous, qx, qy, qz, smoothing)
        if cost < least:
            best, least = m, cost
    return best, admissible


@kernel(inline=True)
def _cost(cand, m, px, py, pz, has_previous, qx, qy, qz, smoothing):
    """|v - preferred| + smoothing |v - previous| of candidate m."""
    cost = math.sqrt((cand[m, 0] - px) ** 2 + (cand[m, 1] - py) ** 2 + (cand[m, 2] - pz) ** 2)
    if has_previous:
        cost += smoothing * math.sqrt((cand[m, 0] - qx) ** 2 + (cand[m, 1] - qy) ** 2 + (cand[m, 2] - qz) ** 2)
    return cost


@kernel
def select(x, y, z, cand, terms, quad_radius, quad_half_height, floor, top, level_horizon, level_margin,
           clearance_of, px, py, pz, has_previous, qx, qy, qz, smoothing):
    """`choose`'s choice on `candidate_clearances`, with as few clearances as it takes: the candidates in
    order of cost (ties by index, as `choose` breaks them) until the first admissible one, which is its
    choice; every candidate only when none is. clearance_of[m] holds the clearances evaluated, NaN for the
    others. Returns the chosen index. One call per tick."""
    n = cand.shape[0]
    costs = np.empty(n)
    for m in range(n):
        costs[m] = _cost(cand, m, px, py, pz, has_previous, qx, qy, qz, smoothing)
        clearance_of[m] = np.nan
    for m in np.argsort(costs, kind="mergesort"):
        clearance_of[m] = candidate_clearance(x, y, z, cand[m, 0], cand[m, 1], cand[m, 2], terms, quad_radius,
                                              quad_half_height, floor, top, level_horizon, level_margin)
        if clearance_of[m] > 0.0 and costs[m] == costs[m]:
            return m
    candidate_clearances(x, y, z, cand, terms, quad_radius, quad_half_height, floor, top, level_horizon,
                         level_margin, clearance_of)
    return choose(cand, clearance_of, px, py, pz, has_previous, qx, qy, qz, smoothing)[0]
