"""Generated scenarios (FAMILY:SEED): feasible, deterministic, distinct, saveable."""

from __future__ import annotations

import functools
import math
import os
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from quadplan.flight.airframe import QUAD_RADIUS
from quadplan.worlds.families import (
    CLEARANCE,
    CRUISE_SPEED,
    FAMILIES,
    FEASIBILITY_MARGIN,
    TAKEOFF_TIME,
    feasibility_grid,
    generate,
    path_exists,
)
from quadplan.worlds.geometry import footprint_distance
from quadplan.worlds.optimal import optimal_length
from quadplan.worlds.scenario import load_scenario, parse_scenario, scenario_to_toml

SEEDS = range(1000)
DT = 0.1   # s: sampling of moving obstacles over the episode (movers cover <= 0.15 m in it)


@functools.cache
def world(family: str, seed: int):
    """generate(), once per module: several tests look at the same worlds."""
    return generate(family, seed)


@functools.cache
def optimum(family: str, seed: int) -> float:
    return optimal_length(world(family, seed))


def surface_distance_over_time(o, points, times) -> np.ndarray:
    """Signed distance from each of `points` (P, 2) to the obstacle's footprint at each time: (T, P)."""
    centres = o.position_at(times)[:, None, :]
    return footprint_distance(points[None], o.shape, centres, o.radius, o.half_size, o.yaw)


@pytest.mark.parametrize("family", ["sparse", "dense", "crossing", "trap", "corridor", "swarm"])
def test_every_seed_is_feasible_and_round_trips(family):
    assert CLEARANCE >= QUAD_RADIUS + 0.3
    for seed in SEEDS:
        s = world(family, seed)
        assert s.name == f"{family}-{seed}" and s.source == f"{family}:{seed}"
        assert s.obstacles
        times = np.arange(0.0, s.time_limit + DT, DT)
        ends = np.array([s.start, s.goal])
        for o in s.obstacles:
            d = surface_distance_over_time(o, ends, times) if o.moving else o.distance(ends)
            assert np.min(d) >= CLEARANCE - 1e-9, (s.name, o.name)
        # An independent check that a static path exists: the exact visibility-graph optimum.
        length = optimum(family, seed)
        assert math.isfinite(length), s.name
        assert length >= math.dist(s.start, s.goal) - 1e-9
        # Saved and read back (which also runs every validation rule), it is the same scenario.
        if seed % 10 == 0:
            assert parse_scenario(tomllib.loads(scenario_to_toml(s)), "saved.toml") == s, s.name


@pytest.mark.parametrize("family", list(FAMILIES))
def test_same_seed_same_scenario_and_seeds_differ(family):
    a = [generate(family, seed) for seed in range(40)]
    assert a == [generate(family, seed) for seed in range(40)]
    assert load_scenario(f"{family}:7") == a[7]
    assert len({scenario_to_toml(s) for s in a}) == len(a)
    assert len({s.obstacles for s in a}) == len(a)


def test_generation_does_not_depend_on_pythons_hash_seed():
    code = ("from quadplan.worlds.families import FAMILIES, generate; "
            "from quadplan.worlds.scenario import scenario_to_toml;"
            "import sys; sys.stdout.write(''.join(scenario_to_toml(generate(f, 3)) for f in FAMILIES))")
    texts = set()
    for hash_seed in ("1", "2"):
        env = dict(os.environ, PYTHONHASHSEED=hash_seed)
        texts.add(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                 check=True).stdout)
    assert texts == {"".join(scenario_to_toml(generate(f, 3)) for f in FAMILIES)}


FEASIBLE_SEEDS = range(500)    # per family here; benchmarks/feasibility.py checks 10,000


def test_the_feasibility_margin_covers_every_built_in_planners_default_inflation():
    from quadplan.planners import REGISTRY, planner_names
    from quadplan.planners.grid import DEFAULT_MARGIN

    planner_names()  # loads the built-ins
    margins = {f"{name}.{p.name}": p.default for name, cls in REGISTRY.items() for p in cls.params
               if "margin" in p.name or "inflat" in p.name}
    assert {"astar.margin", "thetastar.margin", "dstar-lite.margin", "vo.margin", "vo.static_margin"} <= set(margins)
    assert DEFAULT_MARGIN <= FEASIBILITY_MARGIN
    assert all(m <= FEASIBILITY_MARGIN for m in margins.values()), margins


@pytest.mark.parametrize("family", list(FAMILIES))
def test_every_world_has_a_path_on_the_grid_planners_own_grid(family):
    """A* (the planners' own search) on the planners' own occupancy grid, inflated by the quad's radius
    plus FEASIBILITY_MARGIN, with the statics and the movers that halt for good where they halt."""
    from quadplan.planners.astar import astar
    from quadplan.planners.grid import OccupancyGrid

    for seed in FEASIBLE_SEEDS:
        s = world(family, seed)
        grid = feasibility_grid(s.obstacles, s.arena)
        cells, cost = astar(grid, grid.cell_of(s.start), grid.cell_of(s.goal))
        assert cells is not None, s.name
        assert cost >= math.dist(s.start, s.goal) - 0.15
        if seed < 20:   # the same grid as the planners' own from_obstacles of the static obstacles
            statics = [o for o in s.obstacles if not o.moving]
            if len(statics) == len(s.obstacles):
                from quadplan.worlds.families import _persistent

                own = OccupancyGrid.from_obstacles(s.arena, _persistent(statics), QUAD_RADIUS + FEASIBILITY_MARGIN)
                assert np.array_equal(own.blocked, grid.blocked)


def test_dense_2_is_feasible_for_the_grid_planners_now():
    """The issue's example: dense:2 used to leave a path only for the bare radius."""
    s = world("dense", 2)
    assert path_exists(s.obstacles, s.start, s.goal)
    assert not path_exists(s.obstacles, s.start, s.goal, margin=0.6)   # the check can fail


def test_a_halting_mover_counts_as_an_obstacle_where_it_halts():
    from quadplan.worlds.scenario import Motion, Obstacle

    wall = [Obstacle(f"w{k}", "box", (5.0, y), size=(0.2, 4.5)) for k, y in enumerate((1.75, 8.25))]
    start, goal = (2.0, 5.0), (8.0, 5.0)
    assert path_exists(wall, start, goal)
    plug = Obstacle("plug", "cylinder", (1.0, 1.0), radius=1.0,
                    motion=Motion("waypoints", 1.0, points=((5.0, 5.0),), mode="once"))
    assert not path_exists([*wall, plug], start, goal)
    passing = Obstacle("plug", "cylinder", (1.0, 1.0), radius=1.0,
                       motion=Motion("waypoints", 1.0, points=((5.0, 5.0),), mode="pingpong"))
    assert path_exists([*wall, passing], start, goal)


def test_families_are_documented_with_their_parameters():
    for name, fam in FAMILIES.items():
        assert fam.name == name and fam.params
        text = fam.describe()
        assert all(key in text for key in fam.params)
        assert fam.describe() in generate(name, 0).description
        assert f"{FEASIBILITY_MARGIN:g} m" in text   # `quadplan scenarios` states the margin


def _count_range(family):
    return FAMILIES[family].params["count"]


@pytest.mark.parametrize("family", ["sparse", "dense"])
def test_sparse_and_dense_counts(family):
    lo, hi = _count_range(family)
    counts = [len(world(family, seed).obstacles) for seed in range(200)]
    assert max(counts) <= hi and min(counts) >= max(1, lo - 2)
    assert np.mean(counts) > (lo + hi) / 2 - 1
    assert all(not o.moving for seed in range(200) for o in world(family, seed).obstacles)


def test_dense_is_denser_than_sparse():
    def covered(family):
        return np.mean([sum(math.pi * o.radius**2 if o.shape == "cylinder" else o.size[0] * o.size[1]
                            for o in world(family, seed).obstacles) for seed in range(100)])

    assert covered("dense") > 2 * covered("sparse")


def _crossing_of(o, start, goal):
    """Where the mover's first leg crosses the segment start-goal: (distance from start, point) or None."""
    p0, p1 = np.asarray(o.position), np.asarray(o.motion.points[0])
    s, g = np.asarray(start), np.asarray(goal)
    d1, d2 = p1 - p0, g - s
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-12:
        return None
    q = s - p0
    a = (q[0] * d2[1] - q[1] * d2[0]) / den         # along the mover's leg
    b = (q[0] * d1[1] - q[1] * d1[0]) / den         # along the start-goal line
    if not (0 <= a <= 1 and 0 <= b <= 1):
        return None
    return b * np.hypot(*d2), s + b * d2


def test_crossing_movers_meet_the_nominal_ego():
    encounters = 0
    for seed in range(300):
        s = world("crossing", seed)
        movers = s.moving_obstacles
        assert 1 <= len(movers) <= FAMILIES["crossing"].params["movers"][1]
        for o in movers:
            assert o.shape == "cylinder" and o.radius <= 0.35
            hit = _crossing_of(o, s.start, s.goal)
            assert hit is not None, (s.name, o.name)
            along, point = hit
            t_ego = TAKEOFF_TIME + along / CRUISE_SPEED
            gap = np.hypot(*(o.position_at(t_ego) - point))
            assert gap < 0.05, (s.name, o.name, gap)
            encounters += 1
        # Static pillars stay off the line, so that the nominal ego really flies it.
        if s.static_obstacles:
            assert optimum("crossing", seed) == pytest.approx(math.dist(s.start, s.goal))
    assert encounters > 600


def test_traps_are_concave_and_open_towards_the_start():
    for seed in range(300):
        s = world("trap", seed)
        start, goal = np.asarray(s.start), np.asarray(s.goal)
        u = (goal - start) / np.hypot(*(goal - start))
        backs = [o for o in s.obstacles if o.name.endswith("-back")]
        assert backs, s.name
        first = min(backs, key=lambda o: np.dot(np.asarray(o.position) - start, u))
        lateral = np.asarray(first.position) - start
        assert abs(lateral[0] * u[1] - lateral[1] * u[0]) < 0.35, s.name       # across the line
        prefix = first.name[: -len("back")]
        arms = [o for o in s.obstacles if o.name.startswith(prefix) and o is not first]
        assert 1 <= len(arms) <= 2
        for arm in arms:                                      # the arms reach back towards the start
            assert np.dot(np.asarray(arm.position) - np.asarray(first.position), u) < 0
        # The straight line runs into the trap, so the static optimum is longer.
        assert optimum("trap", seed) > math.dist(s.start, s.goal) + 0.1


def test_corridor_walls_span_the_field_with_one_gap_each():
    for seed in range(100):
        s = world("corridor", seed)
        walls = {}
        for o in s.obstacles:
            walls.setdefault(o.name.split("-")[1], []).append(o)
        assert len(walls) >= 2
        for pieces in walls.values():
            spans = sorted((o.position[1] - o.size[1] / 2, o.position[1] + o.size[1] / 2) for o in pieces)
            assert len({o.position[0] for o in pieces}) == 1
            assert spans[0][0] <= 0.0 and spans[-1][1] >= s.arena[1]
            gaps = [b[0] - a[1] for a, b in zip(spans, spans[1:], strict=False)]
            lo, hi = FAMILIES["corridor"].params["gap"]
            assert len(gaps) <= 1 and all(lo - 0.01 <= g <= hi + 0.01 for g in gaps)
        assert optimum("corridor", seed) > math.dist(s.start, s.goal)


def test_generate_rejects_unknown_family_and_bad_seed():
    with pytest.raises(KeyError):
        generate("nosuch", 1)
    with pytest.raises(ValueError):
        generate("sparse", -1)


def test_crossing_forces_an_encounter_in_mujoco():
    # The straight planner flies the line and never dodges: the timing must bring a mover onto it.
    from quadplan.flight.sim import run_episode

    hits = 0
    for seed in range(6):
        record = run_episode(world("crossing", seed), "straight", seed=0).record
        first = record["first_collision"]
        hits += first is not None and first["obstacle"].startswith("mover")
    assert hits >= 5
