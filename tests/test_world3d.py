"""3-D worlds (SPEC §7): a strict extension of the 2-D files, validated as strictly, flown in 3-D.

What is checked here: 2-D worlds are the very worlds they were (their fingerprints pinned from the code
before 3-D existed); every new key's bad values give one line naming the field; a thrown object follows
the closed form in MuJoCo; a 2-D planner sees only its altitude band; the controller's climb step; the
goal, the ceiling and the open top in 3-D; the compiled segment equals the Python one in a 3-D world.
"""

from __future__ import annotations

import copy
import hashlib
import math
import subprocess
import sys

import numpy as np
import pytest

from quadplan.flight.metrics import flight_figures
from quadplan.flight.sim import EpisodeConfig, run_episode
from quadplan.planners import Planner, Setpoint, register
from quadplan.planners.base import BAND_MARGIN, Observation, ObstacleState, planar_view
from quadplan.worlds.families import FAMILIES
from quadplan.worlds.motion import landing_time
from quadplan.worlds.scenario import (
    ScenarioError,
    builtin_names,
    fingerprint,
    load_scenario,
    parse_scenario,
    scenario_to_toml,
)

CALM = EpisodeConfig(gust_std=0.0)

# sha256 of each built-in's canonical TOML, and of the 2-D families' seeds 0-49, from the code before 3-D
# worlds existed (commit 183378e): a 2-D world must be exactly the world it was.
BUILTIN_FINGERPRINTS = {
    "empty": "5402a91dde83b5f1f016d44511a42da783ad5bed73a4bea240e7f447e76518ce",
    "head-on": "c00175d1d689fdb5a763e6d0eb2639f2bf1a9f4656d1f988bb029fea7fcc0b9a",
    "paper-dynamic": "9b0415526555b904034e021128b32789937239cd60f7226978003fd4c4d787d6",
    "paper-static": "809876ec2667511d9575df1a0775acad898a7503b9e8029a96ff9b3bfc6374d4",
    "slalom": "7688edd18e14907586e5bce34a4ae47f654a194edc4e49814bf54afec991309b",
    "u-trap": "27736133f58700e78673aca346723a0d2ea9f353eaf26978d0a4821d52d46116",
    "wall-gap": "575f309c88302046442ab0e17b7b0d50df636aef63cb91aac5645ba6ef64b8b6",
}
FAMILIES_2D = ("sparse", "dense", "crossing", "trap", "corridor", "swarm")
FAMILIES_2D_FINGERPRINT = "2bedda37a6d082e54caeb270defc20113cf8e55002c00075465f20315a759840"


def world3d(obstacles=(), start=(1.0, 5.0, 1.5), goal=(9.0, 5.0, 1.5), size=(10.0, 10.0, 4.0), **top) -> dict:
    doc = {"name": "w3", "time_limit": 20.0, "arena": {"size": list(size)}, "start": {"position": list(start)},
           "goal": {"position": list(goal)}, "obstacles": [dict(o) for o in obstacles]}
    for key, value in top.items():
        table, _, field = key.partition("_")
        if table in ("arena", "start", "goal") and field:
            doc[table][field] = value
        else:
            doc[key] = value
    return doc


BEAM = {"name": "beam", "shape": "box", "position": [5.0, 5.0, 2.5], "size": [0.3, 10.0, 0.3]}
BALL = {"name": "ball", "shape": "sphere", "position": [6.0, 1.0, 1.0], "radius": 0.2,
        "motion": {"kind": "ballistic", "velocity": [0.0, 3.0, 4.0], "start_time": 1.0}}


# --------------------------------------------------------------------------------------- strict extension

def test_every_2d_world_is_the_world_it_was():
    for name in builtin_names():
        if name in BUILTIN_FINGERPRINTS:
            s = load_scenario(name)
            assert s.dims == 2 and s.arena_height is None and s.start_z is None and s.goal_z is None
            assert fingerprint(s) == BUILTIN_FINGERPRINTS[name], name
    h = hashlib.sha256()
    for family in FAMILIES_2D:
        for seed in range(50):
            s = load_scenario(f"{family}:{seed}")
            assert s.dims == 2
            h.update(fingerprint(s).encode())
    assert h.hexdigest() == FAMILIES_2D_FINGERPRINT
    assert set(FAMILIES_2D) <= set(FAMILIES)


def test_a_3d_world_validates_and_reads_back_equal():
    s = parse_scenario(world3d([BEAM, BALL, {"name": "tree", "shape": "cylinder", "position": [3.0, 3.0],
                                             "radius": 0.3, "height": 2.0},
                                {"name": "block", "shape": "box", "position": [7.0, 8.0], "size": [1.0, 1.0, 1.2]}],
                               arena_ceiling=True), "w3.toml")
    assert s.dims == 3 and s.ceiling and s.arena_height == 4.0 and s.start_z == 1.5 and s.altitude == 1.5
    beam, ball, tree, block = s.obstacles
    assert beam.z == 2.5 and beam.height == 0.3 and ball.height == 0.4 and tree.center_z == 1.0
    assert block.height == 1.2 and block.size == (1.0, 1.0)
    assert parse_scenario(__import__("tomllib").loads(scenario_to_toml(s)), "again") == s
    # A box's height in its size alone makes a file 3-D (so its 1.2 m block may stand below the altitude).
    only = parse_scenario(world3d([{"shape": "box", "position": [5.0, 2.0], "size": [1.0, 1.0, 0.5]}],
                                  start=(1.0, 5.0), goal=(9.0, 5.0), size=(10.0, 10.0)), "box.toml")
    assert only.dims == 3
    assert parse_scenario(__import__("tomllib").loads(scenario_to_toml(only)), "again") == only


def _set(doc: dict, path: str, value) -> dict:
    doc = copy.deepcopy(doc)
    node = doc
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    if isinstance(node, list):
        node[int(keys[-1])] = value
    elif value is None:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return doc


BASE = world3d([BEAM, BALL])
BAD = [
    ("arena.size", [10.0, 10.0, 0.0], "arena.size", "must be > 0"),
    ("arena.size", [10.0, 10.0, 60.0], "arena.size", "beyond the limit of 50"),
    ("arena.size", [10.0, 10.0, 4.0, 1.0], "arena.size", "got 4 items"),
    ("arena.ceiling", "yes", "arena.ceiling", "expected true or false"),
    ("start.position", [1.0, 5.0, 0.0], "start.position", "must be > 0"),
    ("start.position", [1.0, 5.0, 4.5], "start.position", "above the arena's height"),
    ("goal.position", [9.0, 5.0, 5.0], "goal.position", "above the arena's height"),
    ("goal.position", [5.0, 5.0, 2.5], "goal.position", "inside obstacle 'beam'"),
    ("obstacles.0.position", [5.0, 5.0, 0.1], "obstacles[0]", "below the floor"),
    ("obstacles.0.size", [0.3, 10.0, 0.3, 1.0], "obstacles[0].size", "got 4 items"),
    ("obstacles.0.height", 1.0, "obstacles[0].height", "given twice"),
    ("obstacles.0.size", [0.3, 10.0, 60.0], "obstacles[0].size", "beyond the limit of 50"),
    ("obstacles.1.height", 1.0, "obstacles[1].height", "only allowed for shape = 'cylinder' or 'box'"),
    ("obstacles.1.size", [1.0, 1.0], "obstacles[1].size", "only allowed for shape = 'box'"),
    ("obstacles.1.radius", None, "obstacles[1].radius", "missing required key"),
    ("obstacles.1.motion.speed", 1.0, "obstacles[1].motion.speed", "only allowed for kind = 'waypoints' or"),
    ("obstacles.1.motion.velocity", None, "obstacles[1].motion.velocity", "missing required key"),
    ("obstacles.1.motion.velocity", [1.0, 1.0], "obstacles[1].motion.velocity", "expected an array of 3"),
    ("obstacles.1.motion.velocity", [0.0, 60.0, 1.0], "obstacles[1].motion.velocity", "beyond the limit"),
    ("obstacles.1.motion.gravity", 0.0, "obstacles[1].motion.gravity", "must be > 0"),
    ("obstacles.1.motion.gravity", 1000.0, "obstacles[1].motion.gravity", "beyond the limit"),
    ("obstacles.1.motion.gravity", "strong", "obstacles[1].motion.gravity", "expected a number"),
    ("obstacles.1.motion.points", [[1.0, 1.0]], "obstacles[1].motion.points", "only allowed for kind = 'waypoints'"),
    ("obstacles.1.motion.velocity", [0.0, 12.0, 4.0], "obstacles[1].motion.velocity", "outside the arena"),
    ("obstacles.1.motion.velocity", [0.0, 1.0, 9.0], "obstacles[1].motion.velocity", "above the arena's height"),
    ("obstacles.1.motion.kind", "thrown", "obstacles[1].motion.kind", "unknown value 'thrown'"),
]


@pytest.mark.parametrize("path, value, field, problem", BAD, ids=[f"{b[0]}={b[1]}" for b in BAD])
def test_every_new_keys_bad_values_are_named(path, value, field, problem):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_set(BASE, path, value), "bad.toml")
    text = str(info.value)
    assert text.startswith(f"bad.toml: {field}: ") and problem in text and "\n" not in text, text


def test_motion_and_volumes_must_stay_in_the_arena():
    def fails(doc, field, problem):
        with pytest.raises(ScenarioError) as info:
            parse_scenario(doc, "m.toml")
        assert str(info.value).startswith(f"m.toml: {field}") and problem in str(info.value), str(info.value)

    drone = {"name": "d", "shape": "sphere", "position": [5.0, 2.0, 2.0], "radius": 0.3,
             "motion": {"kind": "waypoints", "speed": 1.0, "points": [[5.0, 8.0, 0.1]]}}
    fails(world3d([drone]), "obstacles[0]", "below the floor")
    fails(world3d([_set(drone, "motion.points", [[12.0, 8.0, 2.0]])]), "obstacles[0].motion.points",
          "outside the arena")
    fails(world3d([_set(drone, "motion.points", [[5.0, 8.0, 3.9]])]), "obstacles[0].motion.points", "above the arena")
    fails(world3d([{"shape": "box", "position": [5.0, 5.0, 3.9], "size": [1.0, 1.0, 0.4]}], arena_ceiling=True),
          "obstacles[0]", "through the ceiling")
    fails(world3d([{"shape": "box", "position": [1.0, 5.0, 1.0], "size": [1.0, 1.0, 0.4]}]), "start.position",
          "take-off column passes through obstacle")
    fails(world3d(arena_ceiling=True, size=(10.0, 10.0)), "arena.ceiling", "needs the arena's height")
    # Legal: an overhang beside the column, a mover whose 3-D path stays in, a box on the floor by its centre.
    parse_scenario(world3d([{"shape": "box", "position": [1.6, 5.0, 2.5], "size": [0.5, 1.0, 0.4]}, drone | {
        "motion": {"kind": "waypoints", "speed": 1.0, "points": [[5.0, 8.0, 0.3]], "mode": "pingpong"}},
        {"shape": "box", "position": [8.0, 8.0, 0.5], "size": [1.0, 1.0, 1.0]}]), "ok.toml")


def test_a_bad_3d_file_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\n[arena]\nsize = [10.0, 10.0, 4.0]\nceiling = 1\n[start]\nposition = [1.0, 1.0]\n'
                   '[goal]\nposition = [9.0, 9.0]\n')
    out = subprocess.run([sys.executable, "-m", "quadplan", "run", str(bad), "--planner", "straight"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr == f"error: {bad}: arena.ceiling: expected true or false, got integer\n"


# --------------------------------------------------------------------------------------- ballistic motion

def test_a_thrown_object_follows_the_closed_form_and_rests_where_it_lands():
    s = parse_scenario(world3d([BALL]), "ball.toml")
    ball = s.obstacles[0]
    g, (x0, y0, z0), (vx, vy, vz), t0 = 9.81, ball.origin, BALL["motion"]["velocity"], 1.0
    t_land = t0 + (vz + math.sqrt(vz * vz + 2 * g * (z0 - 0.2))) / g       # centre down at the radius
    assert t0 + landing_time(ball.motion, ball.origin, ball.half_height) == pytest.approx(t_land, abs=1e-12)
    t = np.linspace(0.0, 4.0, 401)
    tau = np.clip(t - t0, 0.0, t_land - t0)
    expect = np.stack([x0 + vx * tau, y0 + vy * tau, z0 + vz * tau - 0.5 * g * tau ** 2], axis=-1)
    assert np.allclose(ball.position3_at(t), expect, atol=1e-12)
    flying = (t >= t0) & (t < t_land)
    vel = np.where(flying[:, None], np.stack([np.full_like(t, vx), np.full_like(t, vy), vz - g * (t - t0)], -1), 0.0)
    assert np.allclose(ball.velocity3_at(t), vel, atol=1e-12)
    assert ball.position3_at(10.0)[2] == pytest.approx(0.2)

    # In MuJoCo: the mocap body is where the closed form says, at every telemetry sample (a sample after
    # the physics step of time t - dt shows the movers placed for that step).
    ep = run_episode(s, "straight", config=CALM)
    tt, mv = ep.telemetry["t"], ep.telemetry["movers"][:, 0, :]
    tau = np.clip(tt - 0.002 - t0, 0.0, t_land - t0)
    assert np.allclose(mv, np.stack([x0 + vx * tau, y0 + vy * tau, z0 + vz * tau - 0.5 * g * tau ** 2], -1),
                       atol=1e-9)
    assert mv[:, 2].max() > 1.5 and (tt > t_land).any()


# --------------------------------------------------------------------------------------- what a 2-D planner sees

def _obs(*obstacles, altitude=1.5) -> Observation:
    return Observation(time=0.0, position=np.array([1.0, 5.0, altitude]), velocity=np.zeros(3), yaw=0.0,
                       goal=np.array([9.0, 5.0]), goal_tolerance=0.3, arena=(10.0, 10.0), altitude=altitude,
                       quad_radius=0.27, obstacles=obstacles, quad_half_height=0.04)


def _box(name, z, height=0.3):
    return ObstacleState(name=name, shape="box", position=np.array([5.0, 5.0]), velocity=np.zeros(2),
                         half_size=(0.15, 5.0), height=height, z=z)


def test_a_2d_planner_sees_its_altitude_band_only():
    reach = 0.04 + BAND_MARGIN                    # the band is the altitude ± this
    below, at, above = _box("below", 1.5 - reach - 0.16), _box("at", 1.5 + 0.2), _box("above", 1.5 + reach + 0.16)
    grazing = _box("grazing", 1.5 + reach + 0.15 - 1e-9)
    ball = ObstacleState(name="ball", shape="sphere", position=np.array([3.0, 5.0]), velocity=np.zeros(2),
                         radius=0.5, height=1.0, z=1.5 + reach + 0.3)
    pillar = ObstacleState(name="pillar", shape="cylinder", position=np.array([7.0, 5.0]), velocity=np.zeros(2),
                           radius=0.3, height=3.0)
    view = planar_view(_obs(below, at, above, grazing, ball, pillar))
    assert [o.name for o in view.obstacles] == ["at", "grazing", "ball", "pillar"]
    seen_ball = view.obstacles[2]
    assert seen_ball.shape == "cylinder" and seen_ball.radius == pytest.approx(math.sqrt(0.5 ** 2 - 0.3 ** 2))
    assert view.goal is not None and view.position is not None


@register
class Recorder3D(Planner):
    """Flies straight at the goal, in 3-D when `dims = 3`; keeps the obstacle names it was shown."""

    name = "test-seen"
    description = "records what it sees (tests)"

    def reset(self, obs):
        self.seen = [o.name for o in obs.obstacles]

    def plan(self, obs):
        d = obs.goal3 - obs.position
        n = float(np.linalg.norm(d))
        return Setpoint(velocity=tuple(d / max(n, 1e-9) * min(1.0, n)))


@register
class Recorder3DSpace(Recorder3D):
    name = "test-seen-3d"
    description = "records what it sees, flies in 3-D (tests)"
    dims = 3


def test_a_beam_above_the_band_is_not_seen_a_beam_at_it_is():
    high = dict(BEAM, name="high", position=[5.0, 5.0, 2.5])
    level = dict(BEAM, name="level", position=[3.0, 5.0, 1.6], size=[0.3, 3.0, 0.2])
    s = parse_scenario(world3d([high, _set(level, "position", [3.0, 8.0, 1.6])]), "beams.toml")
    for planner, expect in (("test-seen", ["level"]), ("test-seen-3d", ["high", "level"])):
        from quadplan.planners import make_planner
        p = make_planner(planner)
        run_episode(s, p, config=CALM)
        assert p.seen == expect, planner


# --------------------------------------------------------------------------------------- flight in 3-D

@register
class ClimbStep(Planner):
    """Hold the start, then a 1 m climb step (a 3-D position setpoint)."""

    name = "test-climb-step"
    description = "1 m climb step (tests)"
    dims = 3

    def reset(self, obs):
        self.hold = None

    def plan(self, obs):
        if self.hold is None:
            self.hold = (float(obs.position[0]), float(obs.position[1]), obs.altitude + 1.0)
        return Setpoint(position=self.hold)


def test_the_controller_climbs_a_1m_step_without_overshoot():
    """Stated in the README (benchmarks/controller_response.py measures it from hover): overshoot under
    1 %, within 5 cm of the new altitude 1.5 s after the step (1.2 s from a settled hover), the climb rate
    limited near v_max_z (1 m/s)."""
    s = parse_scenario(world3d(start=(5.0, 5.0, 1.0), goal=(9.0, 9.0, 1.0), time_limit=8.0), "climb.toml")
    ep = run_episode(s, "test-climb-step", config=CALM)
    t, z, vz = ep.telemetry["t"], ep.telemetry["pos"][:, 2], ep.telemetry["vel"][:, 2]
    t_step = next(at for at, kind, _ in ep.events if kind == "cruise")
    after = t >= t_step
    assert (z[after] - 2.0).max() < 0.01                                  # overshoot < 1 % of the step
    assert np.abs(z[t >= t_step + 1.5] - 2.0).max() < 0.05
    assert 0.9 < np.abs(vz[after]).max() < 1.15
    assert ep.record["altitude_max"] == pytest.approx(z[after].max())
    assert ep.record["path_length_3d"] > ep.record["path_length"] + 1.9    # take-off and climb count in 3-D


def test_a_goal_with_an_altitude_is_reached_in_3d():
    s = parse_scenario(world3d(goal=(6.0, 5.0, 2.5)), "up.toml")
    flat = run_episode(s, "straight", config=CALM).record             # holds 1.5 m: 1 m below the goal
    assert flat["status"] != "success" and flat["goal_distance"] < 0.3
    up = run_episode(s, "test-seen-3d", config=CALM).record
    assert up["status"] == "success" and up["altitude_max"] > 2.2
    # Without an altitude the goal is reached horizontally, at whatever height.
    assert run_episode(parse_scenario(world3d(goal=(6.0, 5.0)), "h.toml"), "straight", config=CALM).record[
        "status"] == "success"


@register
class Climber(Planner):
    name = "test-climber"
    description = "climbs at 1 m/s (tests)"
    dims = 3

    def plan(self, obs):
        return Setpoint.heading(0.0, 0.0001, climb=1.0)


def test_a_solid_ceiling_is_a_collision_an_open_top_a_divergence():
    shut = run_episode(parse_scenario(world3d(size=(10.0, 10.0, 3.0), arena_ceiling=True), "c.toml"), "test-climber",
                       config=CALM).record
    assert shut["status"] == "collision" and shut["first_collision"]["obstacle"] == "ceiling"
    open_ = run_episode(parse_scenario(world3d(size=(10.0, 10.0, 3.0)), "o.toml"), "test-climber", config=CALM).record
    assert open_["status"] == "diverged" and "above its height" in open_["message"]
    assert open_["altitude_max"] > 4.0


def test_compiled_and_python_segments_fly_a_3d_world_alike():
    drone = {"name": "drone", "shape": "sphere", "position": [5.0, 2.0, 2.5], "radius": 0.25,
             "motion": {"kind": "waypoints", "speed": 1.2, "points": [[5.0, 8.0, 1.5]], "mode": "pingpong"}}
    s = parse_scenario(world3d([BEAM | {"position": [3.0, 5.0, 2.6]}, BALL, drone], arena_ceiling=True), "mix.toml")
    a = run_episode(s, "test-seen-3d", seed=3, compiled=True)
    b = run_episode(s, "test-seen-3d", seed=3, compiled=False)
    wall = {"wall_time", "real_time_factor", "planner_tick_mean_ms", "planner_tick_p95_ms"}
    assert {k: v for k, v in a.record.items() if k not in wall} == {k: v for k, v in b.record.items() if k not in wall}
    assert np.array_equal(a.telemetry["movers"], b.telemetry["movers"])
    assert a.telemetry["movers"].shape[1:] == (2, 3)


def test_the_observation_carries_the_movers_height_and_climb():
    drone = {"name": "drone", "shape": "sphere", "position": [5.0, 2.0, 2.5], "radius": 0.25,
             "motion": {"kind": "waypoints", "speed": 1.0, "points": [[5.0, 2.0, 0.5]]}}
    s = parse_scenario(world3d([drone]), "drone.toml")
    from quadplan.flight.sim import EpisodeRun
    from quadplan.planners import make_planner
    run = EpisodeRun(s, "test-seen-3d", config=CALM, planner=make_planner("test-seen-3d"))   # shown everything
    run.start()
    obs = run.next_tick()
    o = obs.obstacles[0]
    truth = s.obstacles[0]
    assert o.z == pytest.approx(truth.position3_at(obs.time)[2], abs=1e-12) and o.z < 2.5
    assert o.vz == pytest.approx(-1.0) and o.height == pytest.approx(0.5) and o.shape == "sphere"


def test_the_take_off_climbs_to_the_start_altitude():
    s = parse_scenario(world3d(start=(1.0, 5.0, 2.7)), "high.toml")
    ep = run_episode(s, "straight", config=CALM)
    t_cruise = next(at for at, kind, _ in ep.events if kind == "cruise")
    z = ep.telemetry["pos"][:, 2][ep.telemetry["t"] >= t_cruise]
    assert abs(z[0] - 2.7) < 0.05 and np.abs(z - 2.7).max() < 0.1      # straight (2-D) holds the altitude


# --------------------------------------------------------------------------------------- smoothness figures

def test_flight_figures_against_closed_forms():
    t = np.arange(0.0, 4.0001, 0.02)
    a, jk = 0.5, 0.3
    vel = np.stack([a * t, np.zeros_like(t), 0.5 * jk * t ** 2], axis=-1)   # x: constant a; z: constant jerk
    pos = np.stack([0.5 * a * t ** 2, np.zeros_like(t), 1.0 + jk * t ** 3 / 6], axis=-1)
    f = flight_figures(t, pos, vel, since=1.0)
    T = 3.0
    # ∫ a_x^2 + a_z^2 = a^2 T + jk^2 (t^3 / 3) from 1 to 4; ∫ jerk^2 = jk^2 T (a_x constant)
    assert f["accel_integral"] == pytest.approx(a * a * T + jk * jk * (4 ** 3 - 1) / 3, rel=1e-3)
    assert f["jerk_integral"] == pytest.approx(jk * jk * (T - 0.02), rel=1e-3)
    assert f["max_speed"] == pytest.approx(math.hypot(a * 4.0, 0.5 * jk * 16.0))
    assert f["altitude_min"] == pytest.approx(1.0 + jk / 6) and f["altitude_max"] == pytest.approx(1.0 + jk * 64 / 6)
    assert flight_figures(t[:1], pos[:1], vel[:1], None)["accel_integral"] is None


# --------------------------------------------------------------------------------------- trajectory setpoints

R_CIRCLE, W_CIRCLE = 1.5, 0.5     # m, rad/s: 0.75 m/s, 0.375 m/s^2 towards the centre, climbing 0.2 m/s


def _circle(t: float):
    c, s = math.cos(W_CIRCLE * t), math.sin(W_CIRCLE * t)
    p = (5.0 + R_CIRCLE * c, 5.0 + R_CIRCLE * s, 1.0 + 0.2 * t)
    v = (-R_CIRCLE * W_CIRCLE * s, R_CIRCLE * W_CIRCLE * c, 0.2)
    a = (-R_CIRCLE * W_CIRCLE ** 2 * c, -R_CIRCLE * W_CIRCLE ** 2 * s, 0.0)
    return p, v, a


@register
class CircleTracker(Planner):
    """Follows a climbing circle given as position only, with velocity, or with velocity and acceleration."""

    name = "test-circle"
    description = "tracks a climbing circle (tests)"
    dims = 3
    params = ()

    def __init__(self, form: str = "full"):
        self.form = form

    def reset(self, obs):
        self.t0, self.errors = None, []

    def plan(self, obs):
        self.t0 = obs.time if self.t0 is None else self.t0
        t = obs.time - self.t0
        if t > 2.0:                                   # where the reference was 1 tick ago vs where the quad is
            p_now = _circle(t)[0]
            self.errors.append(float(np.linalg.norm(np.array(p_now) - obs.position)))
        p, v, a = _circle(t + 0.05)                   # the point due at the next tick
        if self.form == "position":
            return Setpoint(position=p)
        return Setpoint.trajectory(p, v, a if self.form == "full" else None)


def test_a_trajectory_setpoint_tracks_with_feed_forward():
    s = parse_scenario(world3d(start=(6.5, 5.0, 1.0), goal=(0.5, 0.5, 3.9), time_limit=9.0), "circle.toml")
    error = {}
    for form in ("position", "velocity", "full"):
        p = CircleTracker(form)
        rec = run_episode(s, p, config=CALM).record
        assert rec["status"] == "timeout"
        error[form] = float(np.mean(p.errors))
    assert error["full"] < error["velocity"] < 0.5 * error["position"], error
    assert error["full"] < 0.05, error
    with pytest.raises(ValueError, match="belongs to a trajectory"):
        Setpoint(position=(1.0, 2.0, 3.0), acceleration=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="one dimension"):
        Setpoint.trajectory((1.0, 2.0, 3.0), (0.0, 0.0))
    with pytest.raises(ValueError, match="belongs to a trajectory"):
        Setpoint(velocity=(1.0, 0.0), acceleration=(0.0, 0.0))
    with pytest.raises(ValueError, match="a position, a velocity or both"):
        Setpoint()
    for bad in ({"position": (1.0,)}, {"velocity": (1.0, 2.0, 3.0, 4.0)}, {"position": (1.0,), "velocity": (1.0,)}):
        with pytest.raises(ValueError, match="2 or 3 components"):
            Setpoint(**bad)
    a = run_episode(s, CircleTracker("full"), seed=2, compiled=True).record
    b = run_episode(s, CircleTracker("full"), seed=2, compiled=False).record
    wall = {"wall_time", "real_time_factor", "planner_tick_mean_ms", "planner_tick_p95_ms"}
    assert {k: v for k, v in a.items() if k not in wall} == {k: v for k, v in b.items() if k not in wall}
