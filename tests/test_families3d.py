"""The 3-D families (quadplan/worlds/families3d.py) and family parameters, FAMILY[key=value,...]:SEED."""

from __future__ import annotations

import functools
import json
import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial import cKDTree

from quadplan.cli import main
from quadplan.worlds.families import CLEARANCE, CRUISE_SPEED, FAMILIES, REGISTRY, generate
from quadplan.worlds.families3d import (
    ALTITUDE,
    FAMILIES_3D,
    LEVELS,
    QUAD_HALF_HEIGHT,
    TAKEOFF_TIME_3D,
    feasibility_voxels,
)
from quadplan.worlds.scenario import (
    ScenarioError,
    expand_scenario_refs,
    load_scenario,
    parse_scenario,
    scenario_to_toml,
)
from tests.helpers import one_line_error

NAMES = list(FAMILIES_3D)
SEEDS = range(200)          # per family here; benchmarks/feasibility.py checks 10,000
DT = 0.05                   # s: sampling of the thrown balls


@functools.cache
def world(family: str, seed: int, params: tuple = ()):
    return generate(family, seed, dict(params))


def test_the_3d_families_are_registered_beside_the_2d_ones():
    assert set(NAMES) == {"forest", "windows", "canopy", "urban", "dodge"}
    assert set(REGISTRY) == set(FAMILIES) | set(NAMES) and not set(FAMILIES) & set(NAMES)
    for fam in FAMILIES_3D.values():
        assert fam.declared and all(p.help and p.default is not None for p in fam.declared)


@pytest.mark.parametrize("family", NAMES)
def test_every_world_round_trips_and_is_feasible(family):
    """Saved and read back (every validation rule of SPEC §7) the same scenario; start and goal clear of
    every obstacle over the episode; start and goal joined on the voxel grid even through face
    neighbours only (stricter than the generator's 26-connected check)."""
    for seed in SEEDS:
        s = world(family, seed)
        assert s.dims == 3 and s.arena_height > 0 and s.start_z == s.goal_z == s.altitude == ALTITUDE
        assert s.source == f"{family}:{seed}" and s.name == f"{family}-{seed}"
        assert parse_scenario(tomllib.loads(scenario_to_toml(s)), "saved.toml") == s, s.name
        ends = np.array([(*s.start, ALTITUDE), (*s.goal, ALTITUDE)])
        times = np.arange(0.0, s.time_limit, DT)
        for o in s.obstacles:
            if o.moving:   # a thrown ball: its centre's distance over the episode
                assert o.shape == "sphere"
                d = float((np.linalg.norm(ends[None] - o.position3_at(times)[:, None], axis=-1) - o.radius).min())
            else:
                d = float(o.distance3(ends).min())
            assert d >= CLEARANCE - 1e-9, (s.name, o.name, d)
        grid = feasibility_voxels(s.obstacles, (*s.arena, s.arena_height), s.ceiling)
        labels, _ = ndimage.label(~grid.blocked)   # face neighbours only: stricter than 26-connectivity
        a, b = labels[grid.index_of(ends[0])], labels[grid.index_of(ends[1])]
        assert a > 0 and a == b, s.name


@pytest.mark.parametrize("family", NAMES)
def test_same_seed_and_parameters_same_world_and_seeds_differ(family):
    a = [world(family, seed) for seed in range(20)]
    assert a == [generate(family, seed) for seed in range(20)]
    assert len({scenario_to_toml(s) for s in a}) == len(a)
    assert load_scenario(f"{family}:7") == a[7]
    p = FAMILIES_3D[family].declared[0]
    other = p.choices[0] if p.choices else p.minimum if p.default != p.minimum else p.maximum
    b = generate(family, 7, {p.name: other})
    assert b == generate(family, 7, {p.name: other}) and b != a[7]
    assert b.source == f"{family}[{p.name}={other if not isinstance(other, float) else f'{other:g}'}]:7"


def measured_spacing(s) -> float:
    xy = np.array([o.position for o in s.obstacles])
    d, _ = cKDTree(xy).query(xy, k=2)
    return float(d[:, 1].mean())


@pytest.mark.parametrize("spacing", [2.0, 3.0, 5.0, 7.0])
def test_forest_spacing_is_the_mean_nearest_neighbour_distance(spacing):
    worlds = [world("forest", seed, (("spacing", spacing),)) for seed in range(12)]
    measured = [measured_spacing(s) for s in worlds]
    assert all(abs(m - spacing) <= 0.1 * spacing + 1e-9 for m in measured), measured
    assert abs(np.mean(measured) - spacing) <= 0.05 * spacing
    # Trees of varied radius and height.
    s = worlds[0]
    assert len({o.radius for o in s.obstacles}) > 1 and len({o.height for o in s.obstacles}) > 1
    assert all(o.shape == "cylinder" and o.z is None for o in s.obstacles)


def test_denser_forests_have_more_trees():
    counts = [np.mean([len(world("forest", seed, (("spacing", sp),)).obstacles) for seed in range(8)])
              for sp in (2.0, 3.0, 5.0, 7.0)]
    assert counts == sorted(counts, reverse=True) and counts[0] > 4 * counts[-1]


@pytest.mark.parametrize("level", list(LEVELS))
def test_dodge_levels_set_counts_and_speeds_and_the_balls_meet_the_nominal_ego(level):
    count, (lo, hi), (r_lo, r_hi) = LEVELS[level]
    for seed in range(25):
        s = world("dodge", seed, (("level", level),))
        assert len(s.obstacles) == count
        start, goal = np.array([*s.start, ALTITUDE]), np.array([*s.goal, ALTITUDE])
        u = (goal - start) / np.linalg.norm(goal - start)
        for o in s.obstacles:
            assert o.shape == "sphere" and o.motion.kind == "ballistic" and r_lo <= o.radius <= r_hi
            assert lo - 0.01 <= math.hypot(*o.motion.velocity[:2]) <= hi + 0.01
            # The nominal ego flies the line at CRUISE_SPEED from TAKEOFF_TIME_3D; some time the ball's centre
            # is at it, but for the crossing height's ±0.3 m (and 0.01 s of sampling).
            t = np.arange(o.motion.start_time, s.time_limit, 0.01)
            ego = start + np.clip((t - TAKEOFF_TIME_3D) * CRUISE_SPEED, 0, None)[:, None] * u
            gap = np.linalg.norm(o.position3_at(t) - ego, axis=1)
            assert gap.min() <= 0.3 + 0.08, (s.name, o.name, gap.min())


def test_harder_dodge_levels_throw_faster():
    def speeds(level):
        return [math.hypot(*o.motion.velocity[:2]) for seed in range(10)
                for o in world("dodge", seed, (("level", level),)).obstacles]

    assert max(speeds("easy")) < min(speeds("medium")) and max(speeds("medium")) < min(speeds("hard"))


def test_windows_have_openings_of_the_given_size_at_varied_heights():
    sills = []
    for seed in range(20):
        s = world("windows", seed, (("height", 0.8), ("width", 1.5)))
        assert s.ceiling
        walls = {o.name.rsplit("-", 1)[0] for o in s.obstacles}
        assert len(walls) == 3
        for w in walls:
            parts = {o.name.rsplit("-", 1)[1]: o for o in s.obstacles if o.name.startswith(w + "-")}
            sill, lintel = parts["sill"], parts["lintel"]
            bottom = lintel.center_z - lintel.half_height
            assert abs(bottom - sill.height - 0.8) <= 0.003
            assert abs(lintel.center_z + lintel.half_height - s.arena_height) <= 1e-9
            gap = (parts["north"].position[1] - parts["north"].size[1] / 2) - \
                  (parts["south"].position[1] + parts["south"].size[1] / 2)
            assert abs(gap - 1.5) <= 0.003
            sills.append(sill.height)
    assert max(sills) - min(sills) > 1.0


def test_urban_blocks_stand_below_the_ceiling_with_room_over_them():
    tops = []
    for seed in range(20):
        s = world("urban", seed, (("height_max", 3.0),))
        assert s.ceiling and s.obstacles
        for o in s.obstacles:
            assert o.shape == "box" and o.z is None and 0.6 <= o.height <= 3.0
            tops.append(o.height)
    assert max(tops) - min(tops) > 1.5


def test_canopy_has_branches_and_beams_in_the_air():
    s = world("canopy", 3)
    kinds = {o.name.split("-")[0] for o in s.obstacles}
    assert {"tree", "branch", "beam"} <= kinds
    for o in s.obstacles:
        if o.name.startswith(("branch", "beam")):
            assert o.z is not None and o.center_z - o.half_height > 0.5


def test_references_are_normalised_and_defaults_dropped():
    assert load_scenario("forest[spacing=4.0]:7").source == "forest:7"
    assert load_scenario("forest[spacing=4.0]:7") == generate("forest", 7)
    s = load_scenario("forest[radius=0.25, spacing=3.0]:7")
    assert s.source == "forest[spacing=3]:7" and s == generate("forest", 7, {"spacing": 3})
    assert load_scenario("forest[spacing=3]:7").name == "forest-spacing-3-7"
    assert expand_scenario_refs(["forest[spacing=3]:1-2", "dodge[level=hard]", "windows[walls=3]"], [4]) == [
        ("forest[spacing=3]:1", None), ("forest[spacing=3]:2", None), ("dodge[level=hard]:4", None),
        ("windows:4", None)]
    assert load_scenario("sparse[]:3") == load_scenario("sparse:3")


@pytest.mark.parametrize("ref, what", [
    ("forest[nosuch=1]:7", "nosuch is not a parameter of forest"),
    ("forest[spacing=abc]:7", "spacing must be a number"),
    ("forest[spacing=1]:7", "spacing must be in [2, 8], got 1"),
    ("windows[walls=2.5]:7", "walls must be an integer"),
    ("dodge[level=insane]:7", "level must be one of easy, medium, hard"),
    ("sparse[count=3]:7", "count is not a parameter of sparse"),
    ("forest[spacing]:7", "expected key=value"),
    ("forest[spacing=3]", "a family needs a seed"),
])
def test_bad_parameters_are_one_line_errors_and_exit_2(ref, what, capsys):
    with pytest.raises(ScenarioError) as e:
        load_scenario(ref)
    assert what in str(e.value) and "\n" not in str(e.value)
    assert main(["run", ref, "--planner", "straight"]) == 2
    assert what in one_line_error(capsys)


def test_scenarios_family_prints_its_parameters(capsys):
    assert main(["scenarios", "forest"]) == 0
    out = capsys.readouterr().out
    for p in FAMILIES_3D["forest"].declared:
        row = next(line for line in out.splitlines() if line.startswith(p.name + " "))
        assert p.type.__name__ in row and f"{p.default:g}" in row and p.range_text() in row and p.help in row
    assert "forest[spacing=...]:SEED" in out
    assert main(["scenarios", "dodge"]) == 0
    assert "easy | medium | hard" in capsys.readouterr().out
    assert main(["scenarios", "nosuch"]) == 2
    assert "unknown family" in one_line_error(capsys)


def test_the_quads_half_height_is_the_worlds():
    from quadplan.worlds.world import build_world

    assert build_world(world("windows", 0)).quad_half_height == pytest.approx(QUAD_HALF_HEIGHT, abs=1e-12)


def test_a_2d_planner_flies_a_forest_at_its_altitude():
    p = subprocess.run([sys.executable, "-m", "quadplan", "run", "forest[spacing=3]:7", "--planner", "fcdapf",
                        "--json"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    rec = json.loads(p.stdout)
    assert rec["scenario"] == "forest[spacing=3]:7" and rec["status"] != "error", rec.get("error")
    assert abs(rec["altitude_max"] - ALTITUDE) < 0.2 and rec["path_length"] > 10.0


def test_bench_expands_family_parameters_and_runs_each_generated_world_once():
    from quadplan.sweeps.suite import plan_sweep

    sweep = plan_sweep("straight", "forest[spacing=3,radius=0.2]:1-2,dodge[level=easy]", "5-6")
    pairs = sorted((j.scenario, j.seed) for j in sweep.jobs)
    assert pairs == [("dodge[level=easy]:5", 5), ("dodge[level=easy]:6", 6),
                     ("forest[radius=0.2,spacing=3]:1", 1), ("forest[radius=0.2,spacing=3]:2", 2)]
