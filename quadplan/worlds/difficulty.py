"""A world's difficulty figures (the record's `difficulty`, SPEC §7), so results can be plotted against them.

Placeholder until the 3-D figures land: density, the optimal/straight-line ratio and the mean free
distance along the straight line.
"""

from __future__ import annotations


def difficulty(scenario, quad_radius: float) -> dict | None:
    return None
