"""Kernels in space: the flat quad's clearance to 3-D obstacles, and MPPI's roll-outs over them.

An obstacle reaches these kernels as one row of floats (`quadplan.planners.packing.rows3d`): its centre
and velocity in 3-D, then its solid as (kind, radius, hx, hy, cos, sin, half_height), kind 0.0 for a
vertical cylinder, 1.0 for a yawed box, 2.0 for a ball.

The quad is a flat cylinder (radius R, half-height h), so its configuration-space obstacle is the solid's
Minkowski sum with that cylinder, not with a ball: for a prism (cylinder, box) the footprint grows by R
and the vertical extent by h; for a ball of radius r it is the set of points within r of the quad's
cylinder about them. `clearance` is the signed distance to that sum (exact outside it, a lower bound
of the depth inside).
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import kernel
from quadplan.kernels.local import footprint_distance
from quadplan.kernels.voxel_search import cost_to_go

# Columns of a 3-D obstacle row.
PX, PY, PZ, VX, VY, VZ, KIND, RADIUS, HX, HY, COS, SIN, HH = range(13)
ROW_WIDTH = 13
PRISM_DISC, PRISM_BOX, BALL = 0.0, 1.0, 2.0
SLACK = 1e-9        # m: far wider than the rounding of a clearance, so a row skipped is clear beyond doubt


@kernel(inline=True)
def _corner(a, b):
    """Signed distance from a point whose excesses over two slabs are a and b to their intersection."""
    outside = math.sqrt((a if a > 0.0 else 0.0) ** 2 + (b if b > 0.0 else 0.0) ** 2)
    m = a if a > b else b
    return outside + (m if m < 0.0 else 0.0)


@kernel(inline=True)
def clearance(row, x, y, z, t, quad_radius, quad_half_height):
    """Signed clearance between the quad centred at (x, y, z) and obstacle `row` at time t (its centre
    moved on at its velocity)."""
    dx = x - (row[PX] + row[VX] * t)
    dy = y - (row[PY] + row[VY] * t)
    dz = abs(z - (row[PZ] + row[VZ] * t))
    if row[KIND] == BALL:
        return _corner(math.sqrt(dx * dx + dy * dy) - quad_radius, dz - quad_half_height) - row[RADIUS]
    box = 1.0 if row[KIND] == PRISM_BOX else 0.0
    across = footprint_distance(box, row[RADIUS], row[HX], row[HY], row[COS], row[SIN], dx, dy) - quad_radius
    return _corner(across, dz - row[HH] - quad_half_height)


@kernel
def reaches(rows, quad_radius, quad_half_height, margin):
    """Per row, how near (horizontally, vertically) the quad's centre must come to the obstacle's centre for
    their clearance to be below `margin` (`near_clearance`), (n, 2): the bounding radius (a box's half
    diagonal), and the half-height (a ball's radius), grown by the quad and the margin, plus SLACK."""
    out = np.empty((rows.shape[0], 2))
    for k in range(rows.shape[0]):
        row = rows[k]
        if row[KIND] == PRISM_BOX:
            bound, up = math.sqrt(row[HX] * row[HX] + row[HY] * row[HY]), row[HH]
        elif row[KIND] == BALL:
            bound, up = row[RADIUS], row[RADIUS]
        else:
            bound, up = row[RADIUS], row[HH]
        out[k, 0] = bound + quad_radius + margin + SLACK
        out[k, 1] = up + quad_half_height + margin + SLACK
    return out


@kernel(inline=True)
def near_clearance(rows, reach, x, y, z, t, quad_radius, quad_half_height):
    """The smallest clearance at time t to the rows that can be nearer than the margin of `reach` (`reaches`),
    inf when no row can. A row skipped is at least that margin clear: its footprint (or ball) lies within its bounding
    radius of its centre and its solid within its half-height, and `clearance` is at least the horizontal
    and the vertical gap (`_corner` is at least the larger of its two excesses), so the smallest clearance
    is the same whenever it is below the margin, the only case in which MPPI's cost reads it."""
    best = math.inf
    for k in range(rows.shape[0]):
        row = rows[k]
        dx = x - (row[PX] + row[VX] * t)
        dy = y - (row[PY] + row[VY] * t)
        dz = abs(z - (row[PZ] + row[VZ] * t))
        if dx * dx + dy * dy > reach[k, 0] * reach[k, 0] or dz > reach[k, 1]:
            continue
        c = clearance(row, x, y, z, t, quad_radius, quad_half_height)
        if c < best:
            best = c
    return best


@kernel(inline=True)
def _straight(goal, x, y, z):
    return math.sqrt((x - goal[0]) ** 2 + (y - goal[1]) ** 2 + (z - goal[2]) ** 2)


@kernel(inline=True)
def _cost_to_go(origin, resolution, goal, rblocked, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn, complete, x,
                y, z):
    """The cost-to-go (m) at (x, y, z): the static map's exact one at its voxel (`voxel_search.cost_to_go`,
    the reverse search resumed as needed; `complete`, a search run to its end, whose heap is empty: one read,
    inf where it never reached), or the straight line to the goal without a map (an empty reverse search); in
    a blocked or unreachable voxel, or off the map, 1 km plus the straight line."""
    if rg.shape[0] == 0:
        return _straight(goal, x, y, z)
    nx, ny, nz = rblocked.shape
    i = int(math.floor((x - origin[0]) / resolution))
    j = int(math.floor((y - origin[1]) / resolution))
    k = int(math.floor((z - origin[2]) / resolution)) if nz > 1 else 0
    if not (0 <= i < nx and 0 <= j < ny and 0 <= k < nz) or rblocked[i, j, k]:
        return 1e3 + _straight(goal, x, y, z)
    v = (i * ny + j) * nz + k
    h = rg[v] if complete else cost_to_go(rblocked, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn, v)
    return 1e3 + _straight(goal, x, y, z) if h == math.inf else h * resolution


@kernel
def mppi_rollouts(state, nominal, noise, rows, dt, a_max, az_max, v_max, vz_max, quad_radius, quad_half_height,
                  margin, bounds, origin, resolution, reverse, goal, weights, planar, costs, controls):
    """Roll every sample out on the double integrator and score it (MPPI's inner loop).

    state (6,): position and velocity now; nominal (H, 3): the mean accelerations; noise (K, H, 3): the
    samples' perturbations; rows: obstacles (predicted at their observed velocity); bounds (6,): x, y, z
    ranges the centre must stay in; reverse: the static cost-to-go's reverse search (`_cost_to_go`) on a grid
    at `origin` and `resolution`; weights (5,): goal progress, terminal cost-to-go, control effort,
    proximity, collision. Each sample's acceleration is clipped (horizontally to a_max, vertically to
    az_max; none vertically when `planar`) and its velocity capped (v_max, vz_max); the clipped
    accelerations go to controls (K, H, 3) and the costs to costs (K,)."""
    rn = reverse[8]
    if rn[0] == 0:      # the reverse search has run to its end (MPPI's map): one read per cost-to-go
        _rollouts(state, nominal, noise, rows, dt, a_max, az_max, v_max, vz_max, quad_radius, quad_half_height,
                  margin, bounds, origin, resolution, reverse, goal, weights, planar, costs, controls, True)
    else:
        _rollouts(state, nominal, noise, rows, dt, a_max, az_max, v_max, vz_max, quad_radius, quad_half_height,
                  margin, bounds, origin, resolution, reverse, goal, weights, planar, costs, controls, False)


@kernel(inline=True)
def _rollouts(state, nominal, noise, rows, dt, a_max, az_max, v_max, vz_max, quad_radius, quad_half_height, margin,
              bounds, origin, resolution, reverse, goal, weights, planar, costs, controls, complete):
    """mppi_rollouts, with `complete` a constant in each of its two uses: the loop without the search's resumption
    is compiled apart (with it the loop ran 1.5-1.6x slower, even where it was never taken)."""
    n_samples, horizon = noise.shape[0], noise.shape[1]
    rblocked, first, rcolumns, rg, rclosed, rkeys, rverts, rpos, rn = reverse
    w_goal, w_term, w_effort, w_near, w_hit = weights[0], weights[1], weights[2], weights[3], weights[4]
    reach = reaches(rows, quad_radius, quad_half_height, margin)
    for s in range(n_samples):
        x, y, z, vx, vy, vz = state[0], state[1], state[2], state[3], state[4], state[5]
        cost = 0.0
        for t in range(horizon):
            ax = nominal[t, 0] + noise[s, t, 0]
            ay = nominal[t, 1] + noise[s, t, 1]
            az = 0.0 if planar else nominal[t, 2] + noise[s, t, 2]
            n = math.sqrt(ax * ax + ay * ay)
            if n > a_max:
                ax, ay = ax * a_max / n, ay * a_max / n
            az = min(max(az, -az_max), az_max)
            controls[s, t, 0], controls[s, t, 1], controls[s, t, 2] = ax, ay, az
            vx, vy, vz = vx + ax * dt, vy + ay * dt, vz + az * dt
            n = math.sqrt(vx * vx + vy * vy)
            if n > v_max:
                vx, vy = vx * v_max / n, vy * v_max / n
            vz = min(max(vz, -vz_max), vz_max)
            x, y, z = x + vx * dt, y + vy * dt, z + vz * dt
            cost += (w_goal * _cost_to_go(origin, resolution, goal, rblocked, first, rcolumns, rg, rclosed, rkeys,
                                          rverts, rpos, rn, complete, x, y, z)
                     + w_effort * (ax * ax + ay * ay + az * az)) * dt
            if not (bounds[0] <= x <= bounds[1] and bounds[2] <= y <= bounds[3] and bounds[4] <= z <= bounds[5]):
                cost += w_hit
            if rows.shape[0] == 0:          # no obstacle in reach (near_clearance: inf)
                continue
            c = near_clearance(rows, reach, x, y, z, (t + 1) * dt, quad_radius, quad_half_height)
            if c < 0.0:
                cost += w_hit
            elif c < margin:
                cost += w_near * (margin - c) * (margin - c) / (margin * margin)
        costs[s] = cost + w_term * _cost_to_go(origin, resolution, goal, rblocked, first, rcolumns, rg, rclosed,
                                               rkeys, rverts, rpos, rn, complete, x, y, z)


@kernel
def integrate(state, controls, dt, v_max, vz_max):
    """The positions (H + 1, 3) of one control sequence from `state`, capped as in `mppi_rollouts`."""
    horizon = controls.shape[0]
    out = np.empty((horizon + 1, 3))
    x, y, z, vx, vy, vz = state[0], state[1], state[2], state[3], state[4], state[5]
    out[0, 0], out[0, 1], out[0, 2] = x, y, z
    for t in range(horizon):
        vx, vy, vz = vx + controls[t, 0] * dt, vy + controls[t, 1] * dt, vz + controls[t, 2] * dt
        n = math.sqrt(vx * vx + vy * vy)
        if n > v_max:
            vx, vy = vx * v_max / n, vy * v_max / n
        vz = min(max(vz, -vz_max), vz_max)
        x, y, z = x + vx * dt, y + vy * dt, z + vz * dt
        out[t + 1, 0], out[t + 1, 1], out[t + 1, 2] = x, y, z
    return out


@kernel
def apf_repulsion(x, y, z, rows, quad_radius, quad_half_height, rho0, eta, eps, min_rho, power, floor, top):
    """A potential field's repulsion in 3-D: the sum over the rows, the floor (at `floor`) and a solid
    top (at `top`; inf for none) within rho0 of eta (1/rho - 1/rho0) / rho**power x the clearance's
    gradient (central differences, step eps), rho floored at min_rho so that a penetration still pushes."""
    rx, ry, rz, twice = 0.0, 0.0, 0.0, 2.0 * eps
    for k in range(rows.shape[0] + 2):
        if k < rows.shape[0]:
            row = rows[k]
            rho = clearance(row, x, y, z, 0.0, quad_radius, quad_half_height)
            if rho > rho0:
                continue
            gx = (clearance(row, x + eps, y, z, 0.0, quad_radius, quad_half_height)
                  - clearance(row, x - eps, y, z, 0.0, quad_radius, quad_half_height)) / twice
            gy = (clearance(row, x, y + eps, z, 0.0, quad_radius, quad_half_height)
                  - clearance(row, x, y - eps, z, 0.0, quad_radius, quad_half_height)) / twice
            gz = (clearance(row, x, y, z + eps, 0.0, quad_radius, quad_half_height)
                  - clearance(row, x, y, z - eps, 0.0, quad_radius, quad_half_height)) / twice
        elif k == rows.shape[0]:                      # the floor pushes up
            rho, gx, gy, gz = z - quad_half_height - floor, 0.0, 0.0, 1.0
        else:                                         # a solid top pushes down
            rho, gx, gy, gz = top - z - quad_half_height, 0.0, 0.0, -1.0
        if rho > rho0:
            continue
        rho = min_rho if min_rho > rho else rho
        coef = eta * (1.0 / rho - 1.0 / rho0) / rho ** power
        rx, ry, rz = rx + coef * gx, ry + coef * gy, rz + coef * gz
    return rx, ry, rz
