"""A world's difficulty figures (quadplan.worlds.difficulty) against hand computations, and in the records."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from quadplan.cli import main
from quadplan.flight.airframe import QUAD_RADIUS as R
from quadplan.worlds.difficulty import density, difficulty, mean_free_distance
from quadplan.worlds.model import Obstacle, Scenario
from quadplan.worlds.optimal3d import EPSILON
from quadplan.worlds.optimal3d import QUAD_HALF_HEIGHT as H
from quadplan.worlds.scenario import load_scenario_file


def world(obstacles, start, goal, dims=2, height=None) -> Scenario:
    three = dims == 3
    return Scenario(name="t", description="", time_limit=30.0, altitude=1.0, arena=(10.0, 10.0), start=start[:2],
                    start_heading=0.0, goal=goal[:2], goal_tolerance=0.3, obstacles=tuple(obstacles), dims=dims,
                    arena_height=height, ceiling=height is not None, start_z=start[2] if three else None,
                    goal_z=goal[2] if three else None)


def root_integral(u: float, a: float) -> float:
    """An antiderivative of sqrt(u^2 + a^2)."""
    return (u * math.sqrt(u * u + a * a) + a * a * math.asinh(u / a)) / 2


def test_one_cylinder_across_the_line():
    # A cylinder of radius 0.5 centred 0.2 m off the line y = 5 from x = 1 to 9: the line runs through it.
    r, a = 0.5, 0.2
    s = world([Obstacle("c", "cylinder", (5.0, 5.0 + a), radius=r)], (1.0, 5.0), (9.0, 5.0))
    fig = difficulty(s, R)
    assert fig["density"] == pytest.approx(math.pi * r * r / 100.0, rel=1e-12)
    # Distance sqrt(u^2 + a^2) - r at u from the foot, 0 inside (|u| < u0), averaged over u in [-4, 4].
    u0 = math.sqrt(r * r - a * a)
    mean = 2 * (root_integral(4.0, a) - root_integral(u0, a) - r * (4.0 - u0)) / 8.0
    assert fig["mean_free_distance"] == pytest.approx(mean, abs=1e-5)
    # Round the inflated disc, below it: two tangents and the arc between their touching points.
    rho, d = r + R, math.hypot(4.0, a)
    arc = math.pi - 2 * math.atan(a / 4.0) - 2 * math.acos(rho / d)
    assert fig["optimal_ratio"] == pytest.approx((2 * math.sqrt(d * d - rho * rho) + rho * arc) / 8.0, rel=1e-9)


def test_one_box_in_two_dimensions():
    s = world([Obstacle("b", "box", (5.0, 8.0), size=(2.0, 1.0), yaw=0.3)], (1.0, 5.0), (9.0, 5.0))
    fig = difficulty(s, R)
    assert fig["density"] == pytest.approx(2.0 / 100.0, rel=1e-12)
    assert fig["optimal_ratio"] == 1.0      # the line keeps well clear


def test_one_floating_box_in_three_dimensions():
    # A box 2 x 1 x 1 centred at (5, 5, 2); the line at z = 1.8 from x = 1 to 9 runs through it.
    box = Obstacle("b", "box", (5.0, 5.0), size=(2.0, 1.0), height=1.0, z=2.0)
    s = world([box], (1.0, 5.0, 1.8), (9.0, 5.0, 1.8), dims=3, height=4.0)
    fig = difficulty(s, R)
    assert fig["density"] == pytest.approx(2.0 / (100.0 * 4.0), rel=1e-12)
    # Inside for |u| < 1, then the horizontal distance |u| - 1 (the line is within the box's y and z).
    assert fig["mean_free_distance"] == pytest.approx(2 * (3.0 ** 2 / 2) / 8.0, abs=1e-5)
    # Under it: the inflated box's bottom is at 1.5 - h, its flat part x in [4 - R, 6 + R].
    under = 2 * math.hypot(3.0 - R, 1.8 - (1.5 - H)) + 2.0 + 2 * R
    assert under / 8.0 <= fig["optimal_ratio"] <= (1 + EPSILON) * under / 8.0


def test_three_dimensional_density_up_to_the_highest_top_without_a_height():
    ball = Obstacle("s", "sphere", (3.0, 3.0), radius=0.5, height=1.0, z=1.0)
    pillar = Obstacle("p", "cylinder", (7.0, 7.0), radius=0.4, height=3.0)
    s = world([ball, pillar], (1.0, 5.0, 1.0), (9.0, 5.0, 1.0), dims=3)
    assert density(s) == pytest.approx((4 / 3 * math.pi * 0.125 + math.pi * 0.16 * 3.0) / (100.0 * 3.0), rel=1e-12)
    # Under a lower ceiling the ball is cut: its cap above z = 1.2 (u from 0.2 to 0.5) is outside.
    low = world([ball], (1.0, 5.0, 1.0), (9.0, 5.0, 1.0), dims=3, height=1.2)
    kept = math.pi * (0.25 * 0.7 - (0.2 ** 3 + 0.5 ** 3) / 3)
    assert density(low) == pytest.approx(kept / (100.0 * 1.2), rel=1e-12)


def test_mean_free_distance_is_three_dimensional_in_3d_worlds():
    # A ball straight above the line: in the plane its footprint covers the line, in space it is 1 m up.
    ball = Obstacle("s", "sphere", (5.0, 5.0), radius=0.5, height=1.0, z=2.5)
    s3 = world([ball], (1.0, 5.0, 1.0), (9.0, 5.0, 1.0), dims=3, height=4.0)
    mean = 2 * (root_integral(4.0, 1.5) - 0.5 * 4.0) / 8.0
    assert mean_free_distance(s3) == pytest.approx(mean, abs=1e-5)
    assert difficulty(s3, R)["optimal_ratio"] == 1.0


def test_no_obstacles_and_no_path():
    empty = world([], (1.0, 5.0), (9.0, 5.0))
    assert difficulty(empty, R) == {"density": 0.0, "optimal_ratio": 1.0, "mean_free_distance": None}
    wall = Obstacle("w", "box", (5.0, 5.0), size=(0.2, 10.0), height=4.0)
    closed = world([wall], (1.0, 5.0, 1.0), (9.0, 5.0, 1.0), dims=3, height=4.0)
    assert difficulty(closed, R)["optimal_ratio"] is None


def test_cached_per_scenario():
    s = world([Obstacle("c", "cylinder", (5.0, 5.2), radius=0.5)], (1.0, 5.0), (9.0, 5.0))
    assert difficulty(s, R) is difficulty(s, R)


def test_episodes_csv_has_the_difficulty_columns(tmp_path):
    path = tmp_path / "one-pillar.toml"
    path.write_text('name = "one-pillar"\ntime_limit = 3.0\n[arena]\nsize = [6.0, 6.0]\n'
                    '[start]\nposition = [1.0, 3.0]\n[goal]\nposition = [5.0, 3.0]\n'
                    '[[obstacles]]\nshape = "cylinder"\nposition = [3.0, 4.5]\nradius = 0.4\n')
    out = tmp_path / "res"
    assert main(["bench", "--planners", "straight", "--scenarios", str(path), "--seeds", "0", "--workers", "1",
                 "--out", str(out), "--quiet"]) == 0
    row = pd.read_csv(out / "episodes.csv").iloc[0]
    expected = difficulty(load_scenario_file(path), R)
    for key, value in expected.items():
        assert row[f"difficulty_{key}"] == pytest.approx(value, rel=1e-12), key
