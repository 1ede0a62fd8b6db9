"""A world's difficulty figures (the record's `difficulty`, SPEC §7), so results can be plotted against them.

Every record carries them, 2-D worlds too (CSV columns `difficulty_density`, ...). Static obstacles
only, as for `optimal_length`:

- `density`: the fraction of the arena the static obstacles occupy. In a 2-D world the footprints'
  area (a cylinder's or sphere's disc, a box's rectangle) over the arena's area; in a 3-D world the
  solids' volume between the floor and the arena's height over the arena's volume up to that height
  (a world with no height: up to the highest of its static obstacles' tops and its start and goal
  altitudes). Obstacles are summed: overlaps count twice, parts past the arena's walls count.
- `optimal_ratio`: `optimal_length` (inflated by the quad, quadplan.worlds.optimal) over the straight
  start-goal distance (horizontal in 2-D; in 3-D from the start at its take-off altitude to `goal3`);
  null when there is no path (or start and goal coincide).
- `mean_free_distance`: the mean, along the straight start-goal segment, of the distance from its
  points to the nearest static obstacle's surface (the bare obstacle, not inflated; 0 inside one):
  2-D distance to the footprints in a 2-D world, 3-D distance to the solids in a 3-D world. The mean is
  the midpoint rule over FREE_PIECES equal pieces of the segment: the distance is 1-Lipschitz, so it
  is within length / (4 FREE_PIECES) of the integral mean (2.5 mm for a 10 m line). Null without
  static obstacles.

Cached per scenario and quad radius: the episode loop asks for every record.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from quadplan.worlds.model import Obstacle, Scenario
from quadplan.worlds.optimal import optimal_length

FREE_PIECES = 1000


@functools.lru_cache(maxsize=256)
def difficulty(scenario: Scenario, quad_radius: float) -> dict:
    """{density, optimal_ratio, mean_free_distance} of the world (module docstring)."""
    start, goal = _ends(scenario)
    straight = float(np.linalg.norm(goal - start))
    optimal = optimal_length(scenario, quad_radius)
    ratio = optimal / straight if math.isfinite(optimal) and straight > 0.0 else None
    return {"density": density(scenario), "optimal_ratio": ratio,
            "mean_free_distance": mean_free_distance(scenario)}


def _ends(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    if scenario.dims == 3:
        return (np.array([*scenario.start, scenario.start_altitude], dtype=float),
                np.array(scenario.goal3, dtype=float))
    return np.array(scenario.start, dtype=float), np.array(scenario.goal, dtype=float)


def _footprint_area(o: Obstacle) -> float:
    return o.size[0] * o.size[1] if o.shape == "box" else math.pi * o.radius ** 2


def _volume_between(o: Obstacle, lo: float, hi: float) -> float:
    """The solid's volume between heights lo and hi."""
    bottom, top = max(o.center_z - o.half_height, lo), min(o.center_z + o.half_height, hi)
    if top <= bottom:
        return 0.0
    if o.shape != "sphere":
        return _footprint_area(o) * (top - bottom)
    # A ball's slices: pi (r^2 - u^2) at height u from its centre.
    u0, u1 = bottom - o.center_z, top - o.center_z
    return math.pi * (o.radius ** 2 * (u1 - u0) - (u1 ** 3 - u0 ** 3) / 3.0)


def density(scenario: Scenario) -> float:
    """The fraction of the arena the static obstacles occupy (module docstring)."""
    statics = scenario.static_obstacles
    area = scenario.arena[0] * scenario.arena[1]
    if scenario.dims != 3:
        return sum(_footprint_area(o) for o in statics) / area
    height = scenario.arena_height
    if height is None:
        height = max([scenario.start_altitude, scenario.goal3[2]] + [o.center_z + o.half_height for o in statics])
    return sum(_volume_between(o, 0.0, height) for o in statics) / (area * height)


def mean_free_distance(scenario: Scenario) -> float | None:
    """The mean distance from the straight start-goal segment to the nearest static obstacle (m)."""
    statics = scenario.static_obstacles
    if not statics:
        return None
    start, goal = _ends(scenario)
    u = (np.arange(FREE_PIECES) + 0.5) / FREE_PIECES
    points = start + u[:, None] * (goal - start)
    if scenario.dims == 3:
        nearest = np.min([o.distance3(points) for o in statics], axis=0)
    else:
        nearest = np.min([o.distance(points) for o in statics], axis=0)
    return float(np.mean(np.maximum(nearest, 0.0)))
