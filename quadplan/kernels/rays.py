"""Kernels of the ray sensors (quadplan/perception/rays.py): a cast's sensor models, its rays' ends and the
returns perception keeps, one pass over the rays each (numpy took a pass per operation, about ten over a
scan's 3,072 rays).

The arithmetic is numpy's, in its order: the same scans to the bit (tests/test_perception_rays.py).
"""

from __future__ import annotations

import math

import numpy as np

from quadplan.kernels import kernel


@kernel
def returns(geoms, distances, normals, uniforms, reach, noise, dropout, quantum, hit):
    """The sensor models on one cast (perception/rays.py's module doc), in place. Per ray: a return (`hit`)
    when a geom came back (>= 0) within `reach` and its uniform is at least `dropout`; its distance then
    d + noise d z (z its normal), rounded to a multiple of `quantum` when that is > 0, clipped to [0, reach];
    without a return the distance is inf and the geom -1."""
    for r in range(distances.shape[0]):
        d = distances[r]
        hit[r] = geoms[r] >= 0 and d <= reach and uniforms[r] >= dropout
        if hit[r]:
            d = d + noise * d * normals[r]
            if quantum > 0:
                d = np.round(d / quantum) * quantum
            distances[r] = min(max(d, 0.0), reach)
        else:
            distances[r] = math.inf
            geoms[r] = -1


@kernel
def ends(origin, directions, distances, hit, reach, out):
    """out (N, 3): per ray origin + its distance x its direction when it returned, else its point at `reach`."""
    for r in range(directions.shape[0]):
        d = distances[r] if hit[r] else reach
        for a in range(3):
            out[r, a] = origin[a] + d * directions[r, a]


@kernel
def kept_returns(origin, directions, distances, hit, reach, floor, top, out, rays, points):
    """`ends` into out (N, 3); the returns whose height is within [floor, top], in ray order: their rays'
    indices into `rays` (N,) and their points into `points` (N, 3). Returns their number."""
    ends(origin, directions, distances, hit, reach, out)
    n = 0
    for r in range(directions.shape[0]):
        if hit[r] and floor <= out[r, 2] <= top:
            rays[n] = r
            for a in range(3):
                points[n, a] = out[r, a]
            n += 1
    return n
