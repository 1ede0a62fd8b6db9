"""Bounded inputs (issue 16): every scenario input class beyond its documented limit is one line,
`error: <where>: <field>: <what>`, exit 2, nothing written, no traceback, in bounded time; and a world
at the limits still loads and measures in bounded memory and time."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from quadplan.cli import main
from quadplan.worlds import scenario as sc
from quadplan.worlds.scenario import ScenarioError, expand_scenario_refs, load_scenario, parse_scenario

BASE = {
    "name": "limits",
    "arena": {"size": [10.0, 10.0]},
    "start": {"position": [1.0, 1.0]},
    "goal": {"position": [9.0, 9.0]},
    "obstacles": [
        {"name": "pillar", "shape": "cylinder", "position": [5.0, 5.0], "radius": 0.5},
        {"name": "crate", "shape": "box", "position": [3.0, 7.0], "size": [1.0, 0.5], "yaw": 10.0},
        {"name": "mover", "shape": "cylinder", "position": [8.0, 2.0], "radius": 0.3,
         "motion": {"kind": "waypoints", "points": [[2.0, 8.0]], "speed": 1.0}},
        {"name": "orbiter", "shape": "cylinder", "position": [5.0, 8.0], "radius": 0.2,
         "motion": {"kind": "circle", "center": [5.0, 7.0], "speed": 0.5}},
    ],
}


def toml_value(v) -> str:
    """An inline TOML expression for v (enough for scenario files; ints stay ints, however large)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"


def toml_text(doc: dict) -> str:
    return "".join(f"{k} = {toml_value(v)}\n" for k, v in doc.items())


def changed(path: str, value) -> dict:
    """BASE with one dotted path (list indices as numbers) set to value."""
    data = json.loads(json.dumps(BASE))
    *parents, last = path.split(".")
    node = data
    for p in parents:
        node = node[int(p)] if isinstance(node, list) else node[p]
    node[int(last) if isinstance(node, list) else last] = value
    return data


def many(n: int, moving: bool = False) -> list[dict]:
    out = []
    for k in range(n):
        o = {"name": f"o{k}", "shape": "cylinder", "position": [2.0 + (k % 40) * 0.15, 3.0 + (k // 40) * 0.15],
             "radius": 0.05}
        if moving:
            o["motion"] = {"kind": "circle", "center": [o["position"][0], o["position"][1] + 0.05], "speed": 0.1}
        out.append(o)
    return out


def assert_one_line(err: str, *words: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err[:2000]
    assert lines[0].startswith("error: ") and "Traceback" not in err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


# One case per input class: (id, the document, the field the message must name, a word of the problem).
HUGE_INT = 10**400
CASES = [
    ("arena", changed("arena.size", [1000.0, 10.0]), "arena.size", "limit"),
    ("arena-int", changed("arena.size", [10**30, 10]), "arena.size", "limit"),
    ("time-limit", {**BASE, "time_limit": 601.0}, "time_limit", "600"),
    ("time-limit-huge", {**BASE, "time_limit": 10**100}, "time_limit", "600"),
    ("obstacle-count", {**BASE, "obstacles": many(sc.MAX_OBSTACLES + 1)}, "obstacles", "too many"),
    ("mover-count", {**BASE, "obstacles": many(sc.MAX_MOVING_OBSTACLES + 1, moving=True)},
     f"obstacles[{sc.MAX_MOVING_OBSTACLES}].motion",
     "too many moving"),
    ("name-length", {**BASE, "name": "a" * (sc.MAX_NAME_LENGTH + 1)}, "name", "too long"),
    ("obstacle-name-length", changed("obstacles.0.name", "p" * 10_000), "obstacles[0].name", "too long"),
    ("description-length", {**BASE, "description": "x" * (sc.MAX_DESCRIPTION_LENGTH + 1)}, "description",
     "too long"),
    ("int-beyond-double", changed("obstacles.0.radius", HUGE_INT), "obstacles[0].radius", "too large"),
    ("int-beyond-double-pair", changed("start.position", [HUGE_INT, 1]), "start.position", "too large"),
    ("radius-mjcf", changed("obstacles.0.radius", 1e30), "obstacles[0].radius", "limit"),
    ("box-size-mjcf", changed("obstacles.1.size", [1e300, 1.0]), "obstacles[1].size", "limit"),
    ("position-mjcf", changed("obstacles.0.position", [1e20, 5.0]), "obstacles[0].position", "limit"),
    ("waypoint-mjcf", changed("obstacles.2.motion.points", [[1e200, 0.0]]), "obstacles[2].motion.points[0]",
     "limit"),
    ("centre-mjcf", changed("obstacles.3.motion.center", [5.0, -1e40]), "obstacles[3].motion.center", "limit"),
    ("waypoint-count", changed("obstacles.2.motion.points", [[2.0 + k * 1e-3, 8.0] for k in
                                                            range(sc.MAX_WAYPOINTS + 1)]),
     "obstacles[2].motion.points", "too many"),
    ("speed", changed("obstacles.2.motion.speed", 1e9), "obstacles[2].motion.speed", "m/s"),
    ("circle-speed", changed("obstacles.3.motion.speed", -51.0), "obstacles[3].motion.speed", "m/s"),
    ("start-time", changed("obstacles.2.motion.start_time", 1e12), "obstacles[2].motion.start_time", "s"),
    ("altitude", {**BASE, "altitude": 1e6}, "altitude", "limit"),
    ("height", changed("obstacles.0.height", 1e30), "obstacles[0].height", "limit"),
    ("heading", changed("start.heading", 1e300), "start.heading", "deg"),
    ("yaw", changed("obstacles.1.yaw", -1e20), "obstacles[1].yaw", "deg"),
    ("tolerance", changed("goal.tolerance", 1e9), "goal.tolerance", "limit"),
]


@pytest.mark.parametrize("data, field, word", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_limit_is_one_error_naming_the_field(tmp_path, data, field, word):
    path = tmp_path / "world.toml"
    path.write_text(toml_text(data))
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError) as e:
        load_scenario(str(path))
    assert time.perf_counter() - t0 < 5.0
    assert e.value.field.startswith(field) and word in e.value.problem, str(e.value)
    assert "\n" not in str(e.value)


def test_the_base_document_is_valid_and_at_the_limits_is_accepted(tmp_path):
    path = tmp_path / "world.toml"
    path.write_text(toml_text(BASE))
    load_scenario(str(path))
    at = {**BASE, "name": "a" * sc.MAX_NAME_LENGTH, "time_limit": sc.MAX_TIME_LIMIT,
          "arena": {"size": [sc.MAX_ARENA_SIZE, sc.MAX_ARENA_SIZE]},
          "obstacles": [{**o, "height": sc.MAX_HEIGHT} for o in many(sc.MAX_OBSTACLES - sc.MAX_MOVING_OBSTACLES)]
          + many(sc.MAX_MOVING_OBSTACLES, moving=True)[:sc.MAX_MOVING_OBSTACLES]}
    for k, o in enumerate(at["obstacles"][-sc.MAX_MOVING_OBSTACLES:]):
        o["name"] = f"m{k}"
        o["position"] = [50.0 + k, 50.0]
        o["motion"] = {"kind": "circle", "center": [50.0 + k, 50.2], "speed": sc.MAX_SPEED}
    s = parse_scenario(at, "at-limits")
    assert parse_scenario({**BASE, "altitude": sc.MAX_ALTITUDE,
                           "obstacles": [{**o, "height": sc.MAX_HEIGHT} for o in BASE["obstacles"]]}, "high")
    assert len(s.obstacles) == sc.MAX_OBSTACLES and len(s.moving_obstacles) == sc.MAX_MOVING_OBSTACLES


@pytest.mark.parametrize("case", ["arena", "time-limit", "int-beyond-double", "obstacle-count"])
def test_cli_run_is_exit_2_one_line_nothing_written(tmp_path, capsys, case, monkeypatch):
    data = dict((c[0], c[1]) for c in CASES)[case]
    path = tmp_path / "world.toml"
    path.write_text(toml_text(data))
    monkeypatch.chdir(tmp_path)
    rrd = tmp_path / "out.rrd"
    assert main(["run", str(path), "--planner", "straight", "--rerun", str(rrd)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert_one_line(err, str(path))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["world.toml"]


def run_cli(*args, timeout=60):
    env = dict(os.environ, MUJOCO_GL="disable")
    return subprocess.run([sys.executable, "-m", "quadplan", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.mark.parametrize("text", [
    "x = " + "[" * 100_000 + "]" * 100_000 + "\n",
    "x = " + "{a = " * 50_000 + "1" + "}" * 50_000 + "\n",
], ids=["arrays", "inline-tables"])
def test_deeply_nested_toml_is_one_line(tmp_path, text):
    path = tmp_path / "deep.toml"
    path.write_text(text)
    p = run_cli("run", str(path), "--planner", "straight", timeout=60)
    assert p.returncode == 2 and p.stdout == ""
    assert_one_line(p.stderr, "syntax", "nested too deeply")


def test_an_oversized_file_is_refused_before_parsing(tmp_path):
    path = tmp_path / "big.toml"
    path.write_bytes(toml_text(BASE).encode() + b"#" * (sc.MAX_FILE_BYTES + 1) + b"\n")
    with pytest.raises(ScenarioError, match="too large"):
        load_scenario(str(path))


# ------------------------------------------------------------------------------------------ seeds

def test_max_seed_is_a_c_int_bound():
    assert sc.MAX_SEED == 2**31
    assert np.int32(sc.MAX_SEED - 1) == sc.MAX_SEED - 1


def test_the_largest_seed_generates_and_one_more_is_refused():
    assert load_scenario(f"sparse:{sc.MAX_SEED - 1}").name == f"sparse-{sc.MAX_SEED - 1}"
    assert load_scenario("dense:0000000000000000000000000000001") == load_scenario("dense:1")
    for ref in (f"sparse:{sc.MAX_SEED}", "sparse:" + "9" * 5000, "dense:00000000000000000000000000004294967296"):
        with pytest.raises(ScenarioError) as e:
            load_scenario(ref)
        assert e.value.field == "seed" and "out of range" in e.value.problem and len(str(e.value)) < 400


@pytest.mark.parametrize("ref, word", [
    (f"crossing:0-{sc.MAX_SEED}", "out of range"),
    ("crossing:0-" + "9" * 5000, "out of range"),
    (f"crossing:0-{sc.MAX_SEED_RANGE}", "at most"),
    ("crossing:5-4", "empty range"),
])
def test_seed_ranges_are_bounded(ref, word):
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError) as e:
        expand_scenario_refs([ref], None)
    assert time.perf_counter() - t0 < 1.0
    assert e.value.field == "seed" and word in e.value.problem and len(str(e.value)) < 400


def test_seed_range_at_its_limit_expands():
    refs = expand_scenario_refs([f"trap:{sc.MAX_SEED - sc.MAX_SEED_RANGE}-{sc.MAX_SEED - 1}"], None)
    assert len(refs) == sc.MAX_SEED_RANGE and refs[-1][0] == f"trap:{sc.MAX_SEED - 1}"


@pytest.mark.parametrize("seeds", [[-1], [sc.MAX_SEED], [True], [1.5]])
def test_bare_family_seeds_are_checked(seeds):
    with pytest.raises(ScenarioError, match="seed"):
        expand_scenario_refs(["sparse"], seeds)


def test_cli_huge_seed_is_exit_2_one_line():
    p = run_cli("run", f"sparse:{10**30}", "--planner", "straight")
    assert p.returncode == 2 and p.stdout == ""
    assert_one_line(p.stderr, "seed", "out of range")


# --------------------------------------------------------------------------------- a world at the limits

def test_a_world_at_the_limits_measures_in_bounded_time_and_memory():
    """200 obstacles (20 of them moving, 100 waypoints each) in a 100 m arena for 600 s."""
    from quadplan.worlds.optimal import optimal_length

    rng = np.random.default_rng(0)
    obstacles = []
    for k in range(sc.MAX_OBSTACLES - sc.MAX_MOVING_OBSTACLES):
        x, y = rng.uniform(5.0, 95.0, 2)
        o = {"name": f"o{k}", "shape": "cylinder" if k % 2 else "box", "position": [float(x), float(y)]}
        if k % 2:
            o["radius"] = float(rng.uniform(0.3, 2.0))
        else:
            o["size"], o["yaw"] = [float(v) for v in rng.uniform(0.3, 3.0, 2)], float(rng.uniform(0, 180))
        obstacles.append(o)
    for k in range(sc.MAX_MOVING_OBSTACLES):
        points = [[float(a), float(b)] for a, b in rng.uniform(10.0, 90.0, (sc.MAX_WAYPOINTS, 2))]
        obstacles.append({"name": f"m{k}", "shape": "cylinder", "position": [50.0, 2.0 + 4 * k], "radius": 0.3,
                          "motion": {"kind": "waypoints", "points": points, "speed": 2.0, "mode": "loop"}})
    s = parse_scenario({"name": "at-limits", "time_limit": sc.MAX_TIME_LIMIT,
                        "arena": {"size": [sc.MAX_ARENA_SIZE, sc.MAX_ARENA_SIZE]},
                        "start": {"position": [1.0, 1.0]}, "goal": {"position": [99.0, 99.0]},
                        "obstacles": obstacles}, "at-limits")
    t0 = time.perf_counter()
    length = optimal_length(s)
    assert math.isfinite(length) and time.perf_counter() - t0 < 30.0
    # The episode loop's per-step mover track: 16 bytes x movers x (steps + 1) at 500 Hz.
    steps = round(sc.MAX_TIME_LIMIT / 0.002) + 1
    assert 16 * sc.MAX_MOVING_OBSTACLES * steps <= 100e6
    t0 = time.perf_counter()
    track = s.moving_obstacles[0].position_at(np.arange(steps) * 0.002)
    assert track.shape == (steps, 2) and time.perf_counter() - t0 < 5.0


# ------------------------------------------------------------------------------------------ screenshot

def test_screenshot_without_a_vulkan_driver_is_one_line(tmp_path, monkeypatch):
    from quadplan.outputs import record

    try:
        record.rerun_executable()
    except Exception:
        pytest.skip("no rerun executable")
    rr = pytest.importorskip("rerun")
    rec = rr.RecordingStream("limits")
    rec.set_time("sim_time", duration=0.0)
    rec.log("p", rr.Points3D([[0.0, 0.0, 0.0]]))
    rec.save(str(tmp_path / "a.rrd"))
    # The Vulkan loader reads only the drivers these name: none, as on a machine without one.
    monkeypatch.setenv("VK_DRIVER_FILES", str(tmp_path / "none.json"))
    monkeypatch.setenv("VK_ICD_FILENAMES", str(tmp_path / "none.json"))
    assert record.vulkan_drivers() == []
    with pytest.raises(record.ScreenshotError) as e:
        record.screenshot(tmp_path / "a.rrd", tmp_path / "a.png", settle=0.1)
    text = str(e.value)
    assert "\n" not in text and "Vulkan driver" in text and record.VULKAN_PACKAGE in text
    assert e.value.__cause__ is None and e.value.__suppress_context__
    assert not (tmp_path / "a.png").exists()
