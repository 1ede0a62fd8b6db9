"""optimal_length in 3-D worlds (quadplan.worlds.optimal3d): exact where the optimum is known in closed form
or in 2-D, never below the optimum (its path is clear), within its stated bound of a finer computation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quadplan.flight.airframe import QUAD_RADIUS as R
from quadplan.kernels import interpreted
from quadplan.kernels import solids as kernels
from quadplan.worlds.families import generate
from quadplan.worlds.geometry import footprint_distance
from quadplan.worlds.model import Obstacle, Scenario
from quadplan.worlds.optimal import METHOD_2D, optimal_length, optimal_length_method
from quadplan.worlds.optimal3d import EPSILON, METHOD_3D, optimal_length_3d, optimal_path_3d, solid_rows
from quadplan.worlds.optimal3d import QUAD_HALF_HEIGHT as H

ARENA_HEIGHT = 4.0


def world(obstacles, start, goal, height=ARENA_HEIGHT, ceiling=True) -> Scenario:
    return Scenario(name="t", description="", time_limit=30.0, altitude=1.0, arena=(10.0, 10.0), start=start[:2],
                    start_heading=0.0, goal=goal[:2], goal_tolerance=0.3, obstacles=tuple(obstacles), dims=3,
                    arena_height=height, ceiling=ceiling, start_z=start[2], goal_z=goal[2])


def random_world(seed: int, n: int = 8) -> Scenario:
    """Pillars, blocks, floating yawed boxes, beams, balls and floating cylinders under a ceiling, start
    and goal at random altitudes on opposite sides."""
    rng = np.random.default_rng(seed)
    start = (0.8, rng.uniform(1.0, 9.0), rng.uniform(0.5, 3.0))
    goal = (9.2, rng.uniform(1.0, 9.0), rng.uniform(0.5, 3.0))
    obstacles = []
    while len(obstacles) < n:
        x, y, yaw = rng.uniform(2.0, 8.0), rng.uniform(0.5, 9.5), rng.uniform(0.0, math.pi)
        kind = rng.choice(["pillar", "block", "floating", "beam", "ball", "overhang"])
        name = f"o{len(obstacles)}"
        if kind == "pillar":
            o = Obstacle(name, "cylinder", (x, y), radius=rng.uniform(0.2, 0.6), height=rng.uniform(1.0, ARENA_HEIGHT))
        elif kind == "block":
            o = Obstacle(name, "box", (x, y), size=tuple(rng.uniform(0.3, 1.5, 2)), yaw=yaw,
                         height=rng.uniform(0.5, 3.0))
        elif kind == "floating":
            height = rng.uniform(0.3, 1.0)
            o = Obstacle(name, "box", (x, y), size=tuple(rng.uniform(0.3, 1.5, 2)), yaw=yaw, height=height,
                         z=rng.uniform(height / 2, ARENA_HEIGHT - height / 2))
        elif kind == "beam":
            o = Obstacle(name, "box", (x, y), size=(rng.uniform(0.2, 0.4), rng.uniform(3.0, 8.0)), yaw=yaw,
                         height=0.3, z=rng.uniform(0.8, 3.2))
        elif kind == "overhang":    # a cylinder in the air
            height = rng.uniform(0.2, 1.0)
            o = Obstacle(name, "cylinder", (x, y), radius=rng.uniform(0.3, 1.0), height=height,
                         z=rng.uniform(height / 2, ARENA_HEIGHT - height / 2))
        else:
            r = rng.uniform(0.2, 0.6)
            o = Obstacle(name, "sphere", (x, y), radius=r, height=2 * r, z=rng.uniform(r, ARENA_HEIGHT - r))
        rows = solid_rows([o])
        if not any(kernels.segment_blocked(rows, *p, *p, R + 0.05, H + 0.05, 0.0) for p in (start, goal)):
            obstacles.append(o)
    return world(obstacles, start, goal)


def extruded(scenario: Scenario, z0: float, z1: float) -> Scenario:
    """A 2-D world's obstacles floor to ceiling, start and goal at the given altitudes."""
    tall = tuple(dataclasses.replace(o, height=ARENA_HEIGHT, z=None) for o in scenario.obstacles)
    return dataclasses.replace(scenario, obstacles=tall, dims=3, arena_height=ARENA_HEIGHT, ceiling=True,
                               start_z=z0, goal_z=z1)


def within_bound(value: float, optimum: float) -> bool:
    """The stated bound: optimum <= value <= (1 + EPSILON) optimum (to 1e-7 m for rounding)."""
    return optimum - 1e-7 <= value <= (1.0 + EPSILON) * optimum + 1e-7


WORLDS_2D = [(family, seed) for family in ("sparse", "dense", "trap", "crossing") for seed in range(3)]


@pytest.mark.parametrize("family, seed", WORLDS_2D)
def test_extruded_world_equals_the_exact_2d_value(family, seed):
    flat = generate(family, seed)
    value = optimal_length_3d(extruded(flat, 1.0, 1.0))
    assert within_bound(value, optimal_length(flat, R))


@pytest.mark.parametrize("family, seed", WORLDS_2D[::3])
def test_extruded_world_climbing_unrolls_to_the_2d_path(family, seed):
    # The free space does not change with height: the shortest path climbs evenly along the 2-D one.
    flat = generate(family, seed)
    value = optimal_length_3d(extruded(flat, 0.6, 2.6))
    assert within_bound(value, math.hypot(optimal_length(flat, R), 2.0))


WALL = Obstacle("wall", "box", (5.0, 5.0), size=(0.2, 10.0), height=1.0)   # across the arena, 1 m high


def over_the_wall(x0, z0, x1, z1, top=1.0 + H, near=4.9 - R, far=5.1 + R) -> float:
    """The shortest path over a flat-topped ridge in its cross-section: to its near top edge, across, down."""
    return math.hypot(near - x0, top - z0) + (far - near) + math.hypot(x1 - far, top - z1)


def test_low_wall_over_the_top():
    value = optimal_length_3d(world([WALL], (2.0, 5.0, 0.5), (8.0, 5.0, 0.5)))
    assert within_bound(value, over_the_wall(2.0, 0.5, 8.0, 0.5))
    assert value == pytest.approx(over_the_wall(2.0, 0.5, 8.0, 0.5), rel=1e-6)   # flat faces: no arcs


def test_low_wall_crossed_obliquely():
    # The wall does not change along y: the path's y grows evenly with its length in the (x, z) plane.
    value = optimal_length_3d(world([WALL], (2.0, 3.0, 0.5), (8.0, 6.0, 0.8)))
    assert within_bound(value, math.hypot(over_the_wall(2.0, 0.5, 8.0, 0.8), 3.0))


def test_wall_below_the_arena_top_leaves_no_room_for_the_quad():
    # Open above, but the centre stays below height - h: a 5 cm gap is narrower than the quad's 8 cm.
    tall = dataclasses.replace(WALL, height=ARENA_HEIGHT - 0.05)
    assert optimal_length_3d(world([tall], (2.0, 5.0, 1.0), (8.0, 5.0, 1.0), ceiling=False)) == math.inf
    lower = dataclasses.replace(WALL, height=ARENA_HEIGHT - 0.1)
    value = optimal_length_3d(world([lower], (2.0, 5.0, 1.0), (8.0, 5.0, 1.0), ceiling=False))
    assert within_bound(value, over_the_wall(2.0, 1.0, 8.0, 1.0, top=ARENA_HEIGHT - 0.1 + H))


def window_wall(bottom=1.0, top=2.0):
    """A wall across the arena at x = 5 with an opening y in [4, 6], z in [bottom, top]."""
    return [Obstacle("left", "box", (5.0, 2.0), size=(0.2, 4.0), height=ARENA_HEIGHT),
            Obstacle("right", "box", (5.0, 8.0), size=(0.2, 4.0), height=ARENA_HEIGHT),
            Obstacle("sill", "box", (5.0, 5.0), size=(0.2, 2.0), height=bottom),
            Obstacle("lintel", "box", (5.0, 5.0), size=(0.2, 2.0), height=ARENA_HEIGHT - top,
                     z=(top + ARENA_HEIGHT) / 2)]


def test_window_from_above_passes_under_its_lintel():
    # From above the opening to just above its top: down to the lintel's near lower edge, along under it, up.
    value = optimal_length_3d(world(window_wall(), (2.0, 5.0, 3.0), (8.0, 5.0, 2.0)))
    lintel = 2.0 - H
    expected = math.hypot(4.9 - R - 2.0, 3.0 - lintel) + 0.2 + 2 * R + math.hypot(8.0 - 5.1 - R, 2.0 - lintel)
    assert within_bound(value, expected)


def test_window_at_its_height_is_the_2d_gap():
    # Start and goal within the opening's height band: only the jambs matter, as in the plane.
    value = optimal_length_3d(world(window_wall(), (2.0, 1.5, 1.5), (8.0, 2.5, 1.5)))
    jambs = window_wall()[:2]
    flat = Scenario(name="t", description="", time_limit=30.0, altitude=1.5, arena=(10.0, 10.0), start=(2.0, 1.5),
                    start_heading=0.0, goal=(8.0, 2.5), goal_tolerance=0.3, obstacles=tuple(jambs))
    assert within_bound(value, optimal_length(flat, R))
    assert value > math.hypot(6.0, 1.0) + 0.5   # it does go round through the opening


def test_ball_is_inflated_by_the_flat_cylinder():
    # Over a ball: in the vertical plane its obstacle is a rectangle 2R x 2h grown by r (not a disc of
    # r + R): tangent to the corner circle, along it, across the flat top 2R long, and down alike.
    r = 0.8
    ball = Obstacle("ball", "sphere", (5.0, 5.0), radius=r, height=2 * r, z=1.5)
    value = optimal_length_3d(world([ball], (2.0, 5.0, 1.5), (8.0, 5.0, 1.5), height=None, ceiling=False))
    d = math.hypot(3.0 - R, H)                                # start to the corner circle's centre
    leave = math.atan2(-H, -(3.0 - R)) % (2 * math.pi) - math.acos(r / d)
    expected = 2 * (math.sqrt(d * d - r * r) + r * (leave - math.pi / 2)) + 2 * R
    assert within_bound(value, expected)


def test_no_path_gives_inf_and_the_record_null():
    from quadplan.flight.sim import EpisodeConfig, run_episode

    closed = dataclasses.replace(WALL, height=ARENA_HEIGHT)
    s = world([closed], (2.0, 5.0, 1.0), (8.0, 5.0, 1.0))
    assert optimal_length(s, R) == math.inf
    assert optimal_path_3d(s) is None
    rec = run_episode(dataclasses.replace(s, time_limit=1.0), "straight", config=EpisodeConfig()).record
    assert rec["optimal_length"] is None
    assert rec["optimal_length_method"] == METHOD_3D
    assert rec["difficulty"]["optimal_ratio"] is None


def test_method_names_and_dispatch():
    s = random_world(0)
    assert optimal_length_method(s) == METHOD_3D
    assert optimal_length_method(generate("sparse", 0)) == METHOD_2D
    assert optimal_length(s, R) == optimal_length_3d(s, R)


def _penetration(path: np.ndarray, s: Scenario, step: float = 0.002) -> float:
    """How deep points every `step` along the path enter any inflated solid (independent of the kernels)."""
    pieces = [a + (b - a) * np.linspace(0.0, 1.0, max(2, int(np.linalg.norm(b - a) / step) + 1))[:, None]
              for a, b in zip(path[:-1], path[1:], strict=True)]
    p = np.concatenate(pieces)
    worst = 0.0
    for o in s.static_obstacles:
        x, y, z = o.origin
        if o.shape == "sphere":
            across = np.maximum(np.hypot(p[:, 0] - x, p[:, 1] - y) - R, 0.0)
            depth = o.radius - np.hypot(across, np.maximum(np.abs(p[:, 2] - z) - H, 0.0))
        else:
            across = R - footprint_distance(p[:, :2], o.shape, (x, y), o.radius, o.half_size, o.yaw)
            depth = np.minimum(across, o.half_height + H - np.abs(p[:, 2] - z))
        worst = max(worst, float(depth.max()))
    return worst


@pytest.mark.parametrize("seed", range(6))
def test_random_world_path_is_clear_so_never_below_the_optimum(seed):
    s = random_world(seed, n=10)
    path = optimal_path_3d(s)
    assert path is not None
    assert np.allclose(path[0], (*s.start, s.start_altitude)) and np.allclose(path[-1], s.goal3)
    assert _penetration(path, s) < 1e-6
    assert path[:, :2].min() >= 0.0 and path[:, :2].max() <= 10.0
    assert path[:, 2].min() >= H - 1e-9 and path[:, 2].max() <= ARENA_HEIGHT - H + 1e-9
    assert float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))) == pytest.approx(optimal_length_3d(s))


@pytest.mark.parametrize("seed", range(4))
def test_random_world_within_the_bound_of_a_finer_computation(seed):
    # Twice the polygon sides, half the steps: a finer graph that may find a shorter class.
    s = random_world(100 + seed)
    value = optimal_length_3d(s)
    finer = optimal_length_3d(s, R, sides=32, side_step=0.25, level_step=0.5)
    assert math.isfinite(value)
    assert value <= (1.0 + EPSILON) * finer and finer <= (1.0 + EPSILON) * value


def test_compiled_kernels_agree_with_interpreted():
    reference = interpreted(kernels)
    s = random_world(7, n=12)
    rows = solid_rows(s.static_obstacles)
    rng = np.random.default_rng(3)
    a = np.ascontiguousarray(rng.uniform((0, 0, 0), (10, 10, 4), (400, 3)))
    b = np.ascontiguousarray(a + rng.normal(0.0, 1.5, (400, 3)))
    got = kernels.segments_blocked(rows, a, b, R, H, 1e-9)
    assert 0 < got.sum() < len(got)
    assert np.array_equal(got, reference.segments_blocked(rows, a, b, R, H, 1e-9))


def test_the_inflation_is_the_quads_collision_cylinder():
    from quadplan.worlds.world import build_world

    w = build_world(random_world(0, n=2))
    assert w.quad_half_height == pytest.approx(H, abs=1e-9)
    assert w.quad_radius == pytest.approx(R, abs=1e-9)
