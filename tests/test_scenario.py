"""Scenario schema, validation, built-ins and references (SPEC §1-2)."""

from __future__ import annotations

import copy
import math
import tomllib

import numpy as np
import pytest

from quadplan.flight.airframe import QUAD_RADIUS
from quadplan.worlds.scenario import (
    Motion,
    Obstacle,
    Scenario,
    ScenarioError,
    builtin_descriptions,
    builtin_names,
    expand_scenario_refs,
    family_descriptions,
    load_scenario,
    parse_scenario,
    scenario_to_toml,
)

BASE = {
    "name": "base",
    "arena": {"size": [10.0, 10.0]},
    "start": {"position": [1.0, 1.0]},
    "goal": {"position": [9.0, 9.0]},
    "obstacles": [
        {"name": "pillar", "shape": "cylinder", "position": [3.0, 3.0], "radius": 0.5},
        {"name": "mover", "shape": "cylinder", "position": [8.0, 2.0], "radius": 0.3,
         "motion": {"kind": "waypoints", "points": [[2.0, 8.0]], "speed": 1.0}},
        {"name": "crate", "shape": "box", "position": [6.0, 6.5], "size": [1.0, 0.4], "yaw": 30.0},
        {"name": "orbiter", "shape": "cylinder", "position": [5.0, 8.0], "radius": 0.2,
         "motion": {"kind": "circle", "center": [5.0, 7.0], "speed": -0.5}},
    ],
}


def doc(**changes):
    """BASE with changes given as dotted paths: {"obstacles.0.radius": 1}; a value of DELETE removes."""
    data = copy.deepcopy(BASE)
    for path, value in changes.items():
        *parents, last = path.split(".")
        node = data
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node[p]
        if isinstance(node, list):
            last = int(last)
        if value is DELETE:
            del node[last]
        else:
            node[last] = value
    return data


DELETE = object()


def test_base_document_is_valid_and_defaults_apply():
    s = parse_scenario(BASE, "base.toml")
    assert (s.time_limit, s.altitude, s.goal_tolerance, s.start_heading) == (60.0, 1.0, 0.3, 0.0)
    assert s.source == "base.toml" and s.description == ""
    pillar, mover, crate, orbiter = s.obstacles
    assert pillar.height == 3.0 and not pillar.moving and mover.moving
    assert mover.motion == Motion("waypoints", 1.0, points=((2.0, 8.0),), mode="once", start_time=0.0)
    assert crate.yaw == pytest.approx(math.pi / 6) and crate.half_size == (0.5, 0.2)
    assert orbiter.motion.center == (5.0, 7.0) and orbiter.motion.speed == -0.5
    assert s.static_obstacles == (pillar, crate) and s.moving_obstacles == (mover, orbiter)


def test_default_names_ints_for_floats_and_degrees():
    data = doc(**{"obstacles.0.name": DELETE, "obstacles.2.name": DELETE, "start.heading": 90,
                  "arena.size": [10, 10], "time_limit": 30, "obstacles.0.radius": 1})
    s = parse_scenario(data, "x.toml")
    assert [o.name for o in s.obstacles] == ["obstacle-0", "mover", "obstacle-2", "orbiter"]
    assert s.start_heading == pytest.approx(math.pi / 2)
    assert isinstance(s.arena[0], float) and s.time_limit == 30.0 and s.obstacles[0].radius == 1.0


def test_goal_on_the_boundary_is_inside():
    for goal in ([9.0, 10.0], [10.0, 0.0], [0.0, 5.0]):
        assert parse_scenario(doc(**{"goal.position": goal}), "x").goal == tuple(goal)


BAD = [
    # (changes, field, words in the problem)
    ({"name": DELETE}, "name", "missing"),
    ({"arena.size": DELETE}, "arena.size", "missing"),
    ({"start": DELETE}, "start", "missing"),
    ({"goal.position": DELETE}, "goal.position", "missing"),
    ({"obstacles.0.shape": DELETE}, "obstacles[0].shape", "missing"),
    ({"obstacles.0.radius": DELETE}, "obstacles[0].radius", "missing"),
    ({"obstacles.2.size": DELETE}, "obstacles[2].size", "missing"),
    ({"obstacles.1.motion.speed": DELETE}, "obstacles[1].motion.speed", "missing"),
    ({"obstacles.1.motion.kind": DELETE}, "obstacles[1].motion.kind", "missing"),
    ({"colour": "red"}, "colour", "unknown key"),
    ({"arena.origin": [0, 0]}, "arena.origin", "unknown key"),
    ({"start.headng": 3.0}, "start.headng", "did you mean 'heading'"),
    ({"goal.tolerence": 0.2}, "goal.tolerence", "did you mean 'tolerance'"),
    ({"obstacles.0.raduis": 0.5}, "obstacles[0].raduis", "did you mean 'radius'"),
    ({"obstacles.1.motion.sped": 1.0}, "obstacles[1].motion.sped", "unknown key"),
    ({"name": 3}, "name", "expected a string, got integer"),
    ({"description": ["a"]}, "description", "expected a string"),
    ({"time_limit": "60"}, "time_limit", "expected a number, got string"),
    ({"arena.size": "10x10"}, "arena.size", "expected an array of 2 or 3 numbers"),
    ({"arena.size": [10.0, 10.0, 3.0, 1.0]}, "arena.size", "got 4 items"),
    ({"start.position": [1.0, "1"]}, "start.position", "expected a number"),
    ({"arena": [10, 10]}, "arena", "expected a table"),
    ({"obstacles": {"a": 1}}, "obstacles", "expected an array of tables"),
    ({"obstacles.1.motion": 3}, "obstacles[1].motion", "expected a table"),
    ({"obstacles.1.motion.points": [[1.0, 2.0], 3.0]}, "obstacles[1].motion.points[1]", "expected an array"),
    ({"altitude": True}, "altitude", "got boolean"),
    ({"start.position": [True, 1.0]}, "start.position", "got boolean"),
    ({"obstacles.0.radius": False}, "obstacles[0].radius", "got boolean"),
    ({"obstacles.0.radius": math.nan}, "obstacles[0].radius", "finite"),
    ({"goal.tolerance": math.inf}, "goal.tolerance", "finite"),
    ({"obstacles.1.motion.points": [[2.0, -math.inf]]}, "obstacles[1].motion.points[0]", "finite"),
    ({"start.heading": math.nan}, "start.heading", "finite"),
    ({"obstacles.0.radius": 0.0}, "obstacles[0].radius", "> 0"),
    ({"obstacles.0.radius": -0.5}, "obstacles[0].radius", "> 0"),
    ({"obstacles.2.size": [1.0, 0.0]}, "obstacles[2].size", "> 0"),
    ({"obstacles.0.height": 0.0}, "obstacles[0].height", "> 0"),
    ({"obstacles.0.height": 0.8}, "obstacles[0].height", "flight altitude"),
    ({"obstacles.1.motion.speed": 0.0}, "obstacles[1].motion.speed", "> 0"),
    ({"obstacles.1.motion.speed": -1.0}, "obstacles[1].motion.speed", "> 0"),
    ({"obstacles.3.motion.speed": 0}, "obstacles[3].motion.speed", "non-zero"),
    ({"obstacles.1.motion.start_time": -1.0}, "obstacles[1].motion.start_time", ">= 0"),
    ({"time_limit": 0}, "time_limit", "> 0"),
    ({"altitude": -1.0}, "altitude", "> 0"),
    ({"goal.tolerance": 0.0}, "goal.tolerance", "> 0"),
    ({"arena.size": [10.0, -1.0]}, "arena.size", "> 0"),
    ({"start.position": [11.0, 1.0]}, "start.position", "outside the arena"),
    ({"start.position": [-0.01, 1.0]}, "start.position", "outside the arena"),
    ({"goal.position": [9.0, 10.5]}, "goal.position", "outside the arena"),
    ({"goal.position": [3.2, 3.2]}, "goal.position", "inside obstacle 'pillar'"),
    ({"start.position": [8.0, 2.1]}, "start.position", "inside obstacle 'mover'"),
    # The crate is yawed by 30 deg: (6.3, 6.75) is inside it, though outside its unrotated footprint.
    ({"goal.position": [6.3, 6.75]}, "goal.position", "inside obstacle 'crate'"),
    ({"obstacles.1.motion.points": []}, "obstacles[1].motion.points", "at least one point"),
    ({"obstacles.1.motion.points": DELETE}, "obstacles[1].motion.points", "missing"),
    ({"obstacles.1.motion.points": [[8.0, 2.0]]}, "obstacles[1].motion.points", "zero length"),
    ({"obstacles.3.motion.center": DELETE}, "obstacles[3].motion.center", "missing"),
    ({"obstacles.3.motion.center": [5.0, 8.0]}, "obstacles[3].motion.center", "radius 0"),
    ({"obstacles.0.shape": "cone"}, "obstacles[0].shape", "unknown value 'cone'"),
    ({"obstacles.1.motion.kind": "spiral"}, "obstacles[1].motion.kind", "unknown value 'spiral'"),
    ({"obstacles.1.motion.mode": "bounce"}, "obstacles[1].motion.mode", "unknown value 'bounce'"),
    ({"obstacles.2.radius": 0.5}, "obstacles[2].radius", "only allowed for shape = 'cylinder' or 'sphere'"),
    ({"obstacles.0.size": [1.0, 1.0]}, "obstacles[0].size", "only allowed for shape = 'box'"),
    ({"obstacles.0.yaw": 10.0}, "obstacles[0].yaw", "only allowed for shape = 'box'"),
    ({"obstacles.1.motion.center": [1.0, 1.0]}, "obstacles[1].motion.center", "only allowed"),
    ({"obstacles.3.motion.points": [[1.0, 1.0]]}, "obstacles[3].motion.points", "only allowed"),
    ({"obstacles.3.motion.mode": "loop"}, "obstacles[3].motion.mode", "only allowed"),
    ({"obstacles.1.name": "pillar"}, "obstacles[1].name", "duplicate name 'pillar' (also obstacles[0])"),
    ({"obstacles.0.name": "obstacle-2", "obstacles.2.name": DELETE}, "obstacles[2].name", "duplicate"),
    ({"obstacles.0.name": "pillar one"}, "obstacles[0].name", "must match"),
    ({"name": "Paper-Static"}, "name", "must match"),
    ({"name": "paper_static"}, "name", "must match"),
    ({"name": ""}, "name", "must match"),
    ({"name": "base\n"}, "name", "must match"),
    ({"obstacles.0.name": "pillar\n"}, "obstacles[0].name", "must match"),
]


@pytest.mark.parametrize(("changes", "field", "problem"), BAD, ids=[f"{b[1]}:{b[2]}" for b in BAD])
def test_bad_input_is_rejected_naming_the_field(changes, field, problem):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(doc(**changes), "bad.toml")
    assert str(info.value).startswith(f"bad.toml: {field}: "), str(info.value)
    assert problem in info.value.problem, str(info.value)
    assert info.value.field == field and info.value.where == "bad.toml"


def test_toml_syntax_error_reports_file_line_and_column(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "broken"\n[arena]\nsize = [10.0 10.0]\n[start]\nposition = [1, 1]\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    assert str(info.value).startswith(f"{path}: syntax: ")
    assert "line 3, column 14" in str(info.value)
    path.write_text('name = "broken"\n[arena]\nsize = [10.0, 10.0\n')
    with pytest.raises(ScenarioError, match=r"syntax: .*end of document, line 4"):
        load_scenario(str(path))


def test_unreadable_file_and_file_errors_name_the_path(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError, match=r"nope\.toml: file: cannot read"):
        load_scenario(str(missing))
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[arena]\nsize = [10, 10]\n[start]\nposition = [1, 1]\n'
                   '[goal]\nposition = [9, 9]\n[[obstacles]]\nshape = "cylinder"\nposition = [3, 3]\n'
                   'raduis = 0.5\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(bad))
    assert str(info.value) == f"{bad}: obstacles[0].raduis: unknown key (did you mean 'radius'?)"


def test_obstacle_motion_helpers():
    s = parse_scenario(BASE, "x")
    pillar, mover = s.obstacles[:2]
    np.testing.assert_array_equal(pillar.position_at(5.0), [3.0, 3.0])
    assert pillar.position_at(np.zeros(4)).shape == (4, 2)
    np.testing.assert_array_equal(pillar.velocity_at(np.arange(3.0)), np.zeros((3, 2)))
    np.testing.assert_allclose(mover.position_at(math.hypot(6, 6)), [2.0, 8.0], atol=1e-12)
    assert mover.distance(np.array([8.0, 2.0]), t=0.0) == pytest.approx(-0.3)
    assert mover.distance(np.array([8.0, 2.0]), t=100.0) == pytest.approx(math.hypot(6, 6) - 0.3)


# -------------------------------------------------------------------------------------------- built-ins

def test_every_builtin_loads_with_its_own_name():
    names = builtin_names()
    assert {"paper-static", "paper-dynamic", "empty", "slalom", "wall-gap", "u-trap", "head-on"} <= set(names)
    descriptions = builtin_descriptions()
    assert set(descriptions) == set(names)
    for name in names:
        s = load_scenario(name)
        assert s.name == name and s.source == name
        assert descriptions[name] and "\n" not in descriptions[name]
        assert s.description.startswith(descriptions[name])


def test_paper_static():
    s = load_scenario("paper-static")
    assert s.arena == (10.0, 10.0) and s.start == (1.0, 1.0) and s.goal == (9.0, 10.0)
    assert s.altitude == 1.0 and s.time_limit == 60.0
    assert sorted(o.position for o in s.obstacles) == [(3.0, 3.0), (3.0, 6.0), (6.0, 2.5), (6.0, 7.0)]
    assert all(o.shape == "cylinder" and o.radius == 0.5 and not o.moving for o in s.obstacles)


def test_paper_dynamic_intruder_meets_the_nominal_ego():
    s = load_scenario("paper-dynamic")
    assert s.arena == (10.0, 10.0) and s.start == (1.0, 1.0) and s.goal == (9.0, 9.0)
    (pillar,) = s.static_obstacles
    assert pillar.position == (5.0, 7.0) and pillar.radius == 0.5
    (intruder,) = s.moving_obstacles
    assert intruder.shape == "cylinder" and 0.25 <= intruder.radius <= 0.35
    assert intruder.position == (9.0, 1.0)
    assert intruder.motion.kind == "waypoints" and intruder.motion.mode == "once"
    assert intruder.motion.points == ((1.0, 7.0),)
    # Where its path crosses the diagonal y = x: (9 - 8u, 1 + 6u) with 9 - 8u = 1 + 6u.
    u = 8 / 14
    meet = np.array([9 - 8 * u, 1 + 6 * u])
    assert meet == pytest.approx([4.43, 4.43], abs=0.005)
    # The ego flying the diagonal at 1 m/s gets there at 6.22 s in MuJoCo (1.16 s climb, then 4.85 m
    # with the controller's lag); tests/test_paper_planners.py checks the encounter in MuJoCo.
    t_ego = 6.22
    assert np.hypot(*(intruder.position_at(t_ego) - meet)) < 0.3
    np.testing.assert_allclose(intruder.position_at(1000.0), [1.0, 7.0])
    # And not a moment before it moves, the intruder is well clear of the crossing point.
    assert np.hypot(*(intruder.position_at(t_ego - 2.0) - meet)) > 1.5


def test_empty_slalom_wall_gap_u_trap_head_on_have_their_shapes():
    assert load_scenario("empty").obstacles == ()
    assert (load_scenario("empty").start, load_scenario("empty").goal) == ((1.0, 1.0), (9.0, 9.0))

    s = load_scenario("slalom")
    line_y = s.start[1]
    assert s.goal[1] == line_y and len(s.obstacles) >= 3
    sides = [np.sign(o.position[1] - line_y) for o in sorted(s.obstacles, key=lambda o: o.position[0])]
    assert all(a == -b for a, b in zip(sides, sides[1:], strict=False))      # alternating
    assert all(abs(o.position[1] - line_y) < o.radius + QUAD_RADIUS for o in s.obstacles)  # in the way

    s = load_scenario("wall-gap")
    xs = {o.position[0] for o in s.obstacles}
    assert len(xs) == 1
    spans = sorted((o.position[1] - o.size[1] / 2, o.position[1] + o.size[1] / 2) for o in s.obstacles)
    assert spans[0][0] <= 0.0 and spans[-1][1] >= s.arena[1]
    gaps = [b[0] - a[1] for a, b in zip(spans, spans[1:], strict=False)]
    assert len(gaps) == 1 and gaps[0] == pytest.approx(1.2, abs=0.1)

    s = load_scenario("u-trap")
    back = max(s.obstacles, key=lambda o: o.position[0])
    arms = [o for o in s.obstacles if o is not back]
    assert len(arms) == 2 and all(o.position[0] < back.position[0] for o in arms)   # opens to the start
    assert s.start[0] < back.position[0] and back.position[1] == s.start[1] == s.goal[1]
    assert sorted(o.position[1] for o in arms) == pytest.approx(
        [back.position[1] - back.size[1] / 2 + 0.15, back.position[1] + back.size[1] / 2 - 0.15])

    s = load_scenario("head-on")
    (m,) = s.moving_obstacles
    direction = np.subtract(s.goal, s.start) / np.hypot(*np.subtract(s.goal, s.start))
    for t in (4.0, 6.0, 8.0):
        v = m.velocity_at(t)
        assert np.dot(v, direction) == pytest.approx(-np.hypot(*v)) and np.hypot(*v) > 0
        off = m.position_at(t) - np.array(s.start)
        assert abs(direction[0] * off[1] - direction[1] * off[0]) < 1e-9              # on the line


def test_builtin_starts_and_goals_are_clear():
    for name in builtin_names():
        s = load_scenario(name)
        for o in s.static_obstacles:
            for p in (s.start, s.goal):
                assert o.distance(np.array(p)) > QUAD_RADIUS, (name, o.name)


# ------------------------------------------------------------------------------------------ references

def test_references_resolve_all_three_forms(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(scenario_to_toml(load_scenario("paper-static")).replace("paper-static", "mine"))
    s = load_scenario(str(path))
    assert s.name == "mine" and s.source == str(path)
    g = load_scenario("crossing:17")
    assert g.source == "crossing:17" and g.name == "crossing-17"
    assert load_scenario("paper-static").source == "paper-static"


@pytest.mark.parametrize(("ref", "field"), [
    ("no-such-scenario", "scenario"), ("nosuchfamily:3", "family"), ("crossing:x", "seed"),
    ("crossing:-1", "seed"), ("crossing:", "seed"), ("crossing:1.5", "seed"),
])
def test_bad_references(ref, field):
    with pytest.raises(ScenarioError) as info:
        load_scenario(ref)
    assert str(info.value).startswith(f"{ref}: {field}: ")


def test_family_descriptions_name_their_parameters():
    d = family_descriptions()
    assert {"sparse", "dense", "crossing", "trap"} <= set(d)
    assert not set(d) & set(builtin_names())
    assert all("-" in text and "(" in text for text in d.values())


def test_expand_scenario_refs():
    assert expand_scenario_refs(["crossing:3-5"], None) == [("crossing:3", None), ("crossing:4", None),
                                                            ("crossing:5", None)]
    assert expand_scenario_refs(["sparse"], [7, 9]) == [("sparse:7", None), ("sparse:9", None)]
    assert expand_scenario_refs(["paper-static", "trap:4"], [1, 2]) == [("paper-static", None),
                                                                         ("trap:4", None)]
    assert expand_scenario_refs(["dense:2-2"], [0]) == [("dense:2", None)]
    assert len(expand_scenario_refs(["crossing:0-999"], None)) == 1000


@pytest.mark.parametrize(("refs", "seeds", "field"), [
    (["crossing:5-3"], None, "seed"), (["crossing:1-x"], None, "seed"), (["nope"], [1], "scenario"),
    (["sparse"], None, "seed"), (["nope:1-3"], None, "family"), (["missing/file.toml"], None, "file"),
])
def test_expand_scenario_refs_rejects(refs, seeds, field):
    with pytest.raises(ScenarioError) as info:
        expand_scenario_refs(refs, seeds)
    assert info.value.field == field


def test_expand_scenario_refs_validates_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "Bad"\n')
    with pytest.raises(ScenarioError, match="name: 'Bad' must match"):
        expand_scenario_refs([str(bad)], None)


# ------------------------------------------------------------------------------------------- to TOML

def test_builtins_round_trip_through_toml():
    for name in builtin_names():
        s = load_scenario(name)
        back = parse_scenario(tomllib.loads(scenario_to_toml(s)), "saved.toml")
        assert back == s, name


def test_round_trip_keeps_awkward_text_and_angles_exactly():
    rng = np.random.default_rng(5)
    obstacles = tuple(
        Obstacle(f"b-{k}", "box", (5.0 + 0.1 * k, 5.0), size=(0.123, 0.456),
                 yaw=math.radians(round(float(rng.uniform(-360, 360)), 2)))
        for k in range(198))   # with the two movers: MAX_OBSTACLES
    s = Scenario("odd", 'quote " back \\ newline \n tab \t ctl \x01 del \x7f é', 12.5, 1.5,
                 (10.0, 10.0), (1.0, 1.0), math.radians(-135.5), (9.0, 9.0), 0.25,
                 obstacles + (Obstacle("m", "cylinder", (2.0, 8.0), radius=0.3, height=4.0,
                                       motion=Motion("circle", -0.7, center=(2.5, 8.0), start_time=1.5)),
                              Obstacle("w", "cylinder", (8.0, 2.0), radius=0.3,
                                       motion=Motion("waypoints", 1.1, points=((8.0, 3.0), (7.0, 3.0)),
                                                     mode="pingpong"))))
    back = parse_scenario(tomllib.loads(scenario_to_toml(s)), "saved.toml")
    assert back == s
    assert back.description == s.description and back.start_heading == s.start_heading


def test_the_scenario_modules_depend_one_way():
    """motion <- model <- families <- scenario: references are resolved in scenario.py only."""
    import subprocess
    import sys

    code = ("import sys, importlib; importlib.import_module(sys.argv[1]); "
            "print(' '.join(sorted(m for m in sys.modules if m.startswith('quadplan.'))))")
    loaded = {m: set(subprocess.run([sys.executable, "-c", code, m], capture_output=True, text=True,
                                    check=True).stdout.split())
              for m in ("quadplan.worlds.motion", "quadplan.worlds.model", "quadplan.worlds.families")}
    assert not {"quadplan.worlds.model", "quadplan.worlds.families", "quadplan.worlds.scenario"} \
        & loaded["quadplan.worlds.motion"]
    assert not {"quadplan.worlds.families", "quadplan.worlds.scenario"} & loaded["quadplan.worlds.model"]
    assert "quadplan.worlds.scenario" not in loaded["quadplan.worlds.families"]
    from quadplan.worlds import families, model, motion, scenario

    assert scenario.Motion is motion.Motion and scenario.Obstacle is model.Obstacle
    assert scenario.Scenario is model.Scenario and families.Scenario is model.Scenario
