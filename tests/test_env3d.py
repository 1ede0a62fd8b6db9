"""The RL environments in a 3-D world (quadplan.env, SPEC §5, §7): dm_env's and Gymnasium's checkers, the
observation's vertical keys against the world's geometry, normalisation, and a policy flying the same
episode as a planner in a sweep.

The world is small (6 x 4 x 3 m, solid ceiling): a beam above the altitude band, a low wall reaching
into it, a box floating across it and a ball thrown up through it, none on the straight line."""

from __future__ import annotations

import math
import tomllib
import warnings

import numpy as np
import pytest
from absl.testing import absltest
from dm_env import test_utils

import quadplan.env as qenv
from quadplan.env import PlanningEnv, PolicyPlanner, encode, normalisation
from quadplan.flight.sim import run_episode
from quadplan.planners import Observation, ObstacleState
from quadplan.planners.base import BAND_MARGIN
from quadplan.worlds.scenario import parse_scenario
from tests.test_env import fly, same_record, toward_goal

WORLD = """name = "tiny3"
time_limit = 6.0
[arena]
size = [6.0, 4.0, 3.0]
ceiling = true
[start]
position = [0.5, 2.0, 1.0]
[goal]
position = [5.5, 2.0, 1.0]
[[obstacles]]
name = "beam"
shape = "box"
position = [3.0, 2.0, 2.4]
size = [0.3, 4.0, 0.3]
[[obstacles]]
name = "low-wall"
shape = "box"
position = [2.0, 3.3, 0.55]
size = [0.2, 1.0, 1.1]
[[obstacles]]
name = "floating"
shape = "box"
position = [4.0, 1.0, 1.2]
size = [0.4, 0.4, 0.4]
[[obstacles]]
name = "ball"
shape = "sphere"
position = [4.5, 3.5, 0.2]
radius = 0.2
[obstacles.motion]
kind = "ballistic"
velocity = [0.0, -0.3, 4.0]
start_time = 1.5
"""


def world():
    return parse_scenario(tomllib.loads(WORLD), "tiny3")


class PlanningEnv3dTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's contract on a 3-D world, flown to the goal and past a LAST step."""

    def make_object_under_test(self):
        return PlanningEnv(world(), seed=2)

    def make_action_sequence(self):
        for _ in range(110):
            yield np.array([2.0, 0.0])


def test_gymnasium_check_env_on_a_3d_world():
    gymnasium = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    gymnasium.register("quadplan-test/Planning3d-v0", entry_point="quadplan.env:GymPlanningEnv")
    try:
        env = gymnasium.make("quadplan-test/Planning3d-v0", scenario=world(), disable_env_checker=True).unwrapped
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env)
        obs, _ = env.reset(seed=1)
        assert env.observation_space.contains(obs)
        assert env.observation_space["obstacle_vertical"].shape == (8, 2)
        assert env.observation_space["obstacle_vz"].shape == (8,)
        assert env.observation_space["goal_relative_z"].shape == (1,)
    finally:
        gymnasium.registry.pop("quadplan-test/Planning3d-v0", None)
    allowed = ("infinity", "symmetric and normalized")
    assert [str(w.message) for w in caught if not any(a in str(w.message) for a in allowed)] == []


def test_the_observation_size():
    spec = qenv.observation_spec(5)
    # Ego, goal and the goal's relative altitude: 3 + 3 + 1 + 1 + 2 + 2 + 1; per obstacle: position 2,
    # velocity 2, size 2, distance, mask, vertical extent 2, vz.
    assert sum(int(np.prod(s.shape)) for s in spec.values()) == 13 + 5 * 11


def test_the_vertical_keys_are_the_band_s_obstacles_extents():
    """Every step of an episode: the rows are exactly the obstacles whose extent (the ball's, where its
    motion has it) crosses the altitude band, with their bottom and top relative to the quad and the ball's
    vertical velocity; the beam above the band is never there."""
    sc = world()
    env = PlanningEnv(sc, k=4)
    steps = fly(env, toward_goal(1.5))
    assert env.record()["status"] == "success"
    by_name = {o.name: o for o in sc.obstacles}
    ball_rows = 0
    for ts in steps:
        ob = ts.observation
        t, xy, z = float(ob["time"][0]), ob["position"][:2], float(ob["position"][2])
        assert ob["goal_relative_z"][0] == pytest.approx(1.0 - z, abs=1e-12)
        lo, hi = sc.altitude - 0.04 - BAND_MARGIN, sc.altitude + 0.04 + BAND_MARGIN
        centres = {name: o.position3_at(t) for name, o in by_name.items()}
        crossing = {name for name, c in centres.items()
                    if c[2] - by_name[name].half_height <= hi and c[2] + by_name[name].half_height >= lo}
        assert "beam" not in crossing
        rows = int(ob["obstacle_mask"].sum())
        assert rows == len(crossing)
        for i in range(rows):
            centre = ob["obstacle_position"][i] + xy
            (name,) = [n for n in crossing if np.allclose(centres[n][:2], centre, atol=1e-6)]
            o, c = by_name[name], centres[name]
            np.testing.assert_allclose(ob["obstacle_vertical"][i], [c[2] - o.half_height - z, c[2] + o.half_height - z],
                                       atol=1e-6)
            want_vz = o.velocity3_at(t)[2]
            assert ob["obstacle_vz"][i] == pytest.approx(want_vz, abs=9.81 * 0.002 + 1e-9)
            ball_rows += name == "ball"
        assert not ob["obstacle_vertical"][rows:].any() and not ob["obstacle_vz"][rows:].any()
    assert ball_rows > 0


def test_the_vertical_keys_of_a_2d_world():
    """A pillar standing on the floor: its extent is (-z, height - z); the goal is at the flight altitude."""
    pillar = ObstacleState(name="p", shape="cylinder", position=np.array([3.0, 1.0]), velocity=np.zeros(2),
                           radius=0.3, height=2.5)
    obs = Observation(time=1.0, position=np.array([1.0, 1.0, 0.9]), velocity=np.zeros(3), yaw=0.0,
                      goal=np.array([5.0, 1.0]), goal_tolerance=0.3, arena=(6.0, 2.0), altitude=1.0, quad_radius=0.27,
                      obstacles=(pillar,))
    ob = encode(obs, k=2)
    np.testing.assert_allclose(ob["obstacle_vertical"], [[-0.9, 1.6], [0.0, 0.0]])
    np.testing.assert_allclose(ob["goal_relative_z"], [0.1])
    np.testing.assert_array_equal(ob["obstacle_vz"], [0.0, 0.0])
    up = Observation(**{**obs.__dict__, "goal_z": 2.0})
    np.testing.assert_allclose(encode(up, k=2)["goal_relative_z"], [1.1])


def test_normalisation_brings_a_3d_world_s_observations_to_order_one():
    sc = world()
    env = PlanningEnv(sc, guide=True)
    scale = normalisation(env)
    assert scale["position"][0][2] == 1.5 and scale["position"][1][2] == 1.5      # half the arena's height
    assert np.all(scale["obstacle_vertical"][1] == 3.0) and np.all(scale["goal_relative_z"][1] == 3.0)
    ball = sc.obstacles[3]
    fastest = max(abs(ball.velocity3_at(t)[2]) for t in np.linspace(0.0, sc.time_limit, 6001))
    assert np.all(scale["obstacle_vz"][1] == pytest.approx(fastest, rel=1e-3)) and fastest > env.v_max
    steps = fly(env, toward_goal(1.0))
    for s in steps:
        for key, (centre, sc_) in scale.items():
            assert np.all(np.abs((s.observation[key] - centre) / sc_) <= 2.0), key
    assert set(scale) == set(qenv.observation_spec(env.k, guide=True))
    # Without an arena height: the tallest top over the motion (the ball's apex) sets the span.
    apex = parse_scenario(tomllib.loads(WORLD.replace("size = [6.0, 4.0, 3.0]\nceiling = true",
                                                      "size = [6.0, 4.0]")), "open")
    top = max(ball.position3_at(t)[2] for t in np.linspace(0.0, sc.time_limit, 6001)) + ball.radius
    assert qenv.vertical_span(apex) == pytest.approx(max(top, 2.55), abs=1e-3) and top > 1.0


def test_a_policy_flies_the_same_3d_episode_in_a_sweep():
    """The env's episode and the policy as a planner in `run_episode`: the same record, so in a 3-D world
    the env shows the policy what the planner is shown."""
    policy = toward_goal(1.2)
    env = PlanningEnv(world(), seed=5, name="toward")
    fly(env, policy)
    rec = run_episode(world(), PolicyPlanner(policy, "toward"), seed=5).record
    assert rec["status"] == "success" and rec["path_length_3d"] > 4.9
    same_record(rec, env.record())
    assert math.isfinite(rec["altitude_max"])
