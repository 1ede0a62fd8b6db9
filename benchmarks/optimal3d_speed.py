"""Time of the 3-D `optimal_length` (quadplan.worlds.optimal3d) per world, once compiled.

Worlds: the example 3-D file's kind (a wall with a window, a beam; /tmp/w3/win.toml when present), the
test suite's random worlds (pillars, blocks, floating yawed boxes, beams, balls, floating cylinders under
a ceiling) with 10 and 30 obstacles, and the 2-D families extruded floor to ceiling, climbing from 0.6 to
2.6 m (the last column: the ratio to the exact 2-D value's time on the flat world, measured alongside).
Run: PYTHONPATH=$PWD python benchmarks/optimal3d_speed.py [seeds]
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from quadplan.flight.airframe import QUAD_RADIUS
from quadplan.worlds.families import generate
from quadplan.worlds.optimal import _solve as exact_2d
from quadplan.worlds.optimal3d import optimal_length_3d
from quadplan.worlds.scenario import load_scenario
from tests.test_optimal3d import extruded, random_world, window_wall, world


def timed(fn, *args) -> tuple[float, float]:
    t = time.perf_counter()
    value = fn(*args)
    return value, time.perf_counter() - t


def main(seeds: int = 10) -> None:
    optimal_length_3d(random_world(0, n=4))    # compile the kernels
    rows = []
    examples = [("window", world(window_wall(), (2.0, 5.0, 3.0), (8.0, 5.0, 2.0)))]
    if os.path.exists("/tmp/w3/win.toml"):
        examples.append(("win.toml", load_scenario("/tmp/w3/win.toml")))
    for name, s in examples:
        value, dt = timed(optimal_length_3d, s)
        rows.append((name, len(s.static_obstacles), dt, value))
    for n in (10, 30):
        times = [timed(optimal_length_3d, random_world(seed, n=n))[1] for seed in range(seeds)]
        rows.append((f"random n={n} (median, max of {seeds})", n, float(np.median(times)), max(times)))
    for family in ("sparse", "dense"):
        t3, t2 = [], []
        for seed in range(seeds):
            flat = generate(family, seed)
            t3.append(timed(optimal_length_3d, extruded(flat, 0.6, 2.6))[1])
            t2.append(timed(exact_2d, flat, QUAD_RADIUS, False)[1])
        rows.append((f"{family} extruded, 3-D / 2-D median", len(flat.static_obstacles), float(np.median(t3)),
                     float(np.median(t3) / np.median(t2))))
    for name, n, dt, extra in rows:
        print(f"{name:42s} {n:3d} obstacles  {dt * 1000:8.1f} ms   {extra:.4g}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)
