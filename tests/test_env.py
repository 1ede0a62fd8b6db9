"""The RL environments (quadplan.env): the dm_env and Gymnasium checkers, the same record as
`run_episode`, how episodes end (discounts, statuses), rewards, the observation encoding, actions,
seeds, a policy as a plug-in planner, and importing without gymnasium.

Worlds are tiny (4 m arenas, a few seconds of sim time) so that every test takes well under a second
or two of wall time."""

from __future__ import annotations

import inspect
import json
import math
import os
import subprocess
import sys
import textwrap
import warnings

import dm_env
import numpy as np
import pytest
from absl.testing import absltest
from dm_env import test_utils

import quadplan.env as qenv
from quadplan.cli import main
from quadplan.env import PlanningEnv, PolicyPlanner, Reward, encode, to_setpoint
from quadplan.flight.metrics import WALL_CLOCK_KEYS
from quadplan.flight.sim import run_episode
from quadplan.planners import Observation, ObstacleState, Setpoint
from quadplan.worlds.scenario import load_scenario_file

# Start and goal on the line y = 0.5; one static pillar well off the line, one mover crossing behind.
TINY = """name = "tiny"
time_limit = {time_limit}
[arena]
size = [4.0, 4.0]
[start]
position = [0.5, 0.5]
[goal]
position = [3.5, 0.5]
[[obstacles]]
name = "pillar"
shape = "cylinder"
position = [2.0, 2.8]
radius = 0.3
[[obstacles]]
name = "mover"
shape = "box"
position = [1.0, 3.5]
size = [0.4, 0.2]
yaw = 30.0
[obstacles.motion]
kind = "waypoints"
points = [[3.0, 3.5]]
speed = 0.5
mode = "pingpong"
"""

# A pillar on the straight line to the goal.
BLOCKED = """name = "blocked"
time_limit = 8.0
[arena]
size = [4.0, 4.0]
[start]
position = [0.5, 0.5]
[goal]
position = [3.5, 0.5]
[[obstacles]]
name = "wall"
shape = "cylinder"
position = [2.0, 0.5]
radius = 0.4
"""


def _write(tmp_path, text, name="world.toml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.fixture
def tiny(tmp_path) -> str:
    return _write(tmp_path, TINY.format(time_limit=8.0))


def toward_goal(speed=1.0):
    """A scripted policy: the straight line to the goal at `speed` m/s (a velocity action)."""
    def policy(ob):
        g = ob["goal_relative"]
        return speed * g / np.linalg.norm(g)
    return policy


def heading_to_goal(ob):
    """The same as a heading action, exactly what the built-in `straight` planner commands."""
    g = ob["goal_relative"]
    return np.array([math.atan2(g[1], g[0]), 1.0])


def hover(ob):
    return np.zeros(2)


def fly(env, policy):
    """One episode through the env: the time steps, first to last."""
    steps = [env.reset()]
    while not steps[-1].last():
        steps.append(env.step(policy(steps[-1].observation)))
    return steps


def same_record(a: dict, b: dict, ignore=()) -> None:
    skip = set(WALL_CLOCK_KEYS) | set(ignore)
    assert set(a) == set(b)
    assert {k: a[k] for k in a if k not in skip} == {k: b[k] for k in b if k not in skip}


# --------------------------------------------------------------------------- the dm_env checker

class PlanningEnvTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's own contract tests; the action sequence flies to the goal and on past a LAST step, so
    the auto-reset after LAST is checked too."""

    def make_object_under_test(self):
        import tomllib

        from quadplan.worlds.scenario import parse_scenario

        return PlanningEnv(parse_scenario(tomllib.loads(TINY.format(time_limit=8.0)), "tiny"), seed=3)

    def make_action_sequence(self):
        for _ in range(90):            # ~40 ticks reach the goal at 2 m/s, then a new episode starts
            yield np.array([2.0, 0.0])

    def test_reaches_last_and_restarts(self):
        types = [self.reset_environment().step_type]
        types += [self.step_environment(a).step_type for a in self.make_action_sequence()]
        first, last = dm_env.StepType.FIRST, dm_env.StepType.LAST
        assert types.count(last) >= 1
        # FIRST exactly at the start and right after each LAST, MID everywhere else.
        assert all((t is first) == (i == 0 or types[i - 1] is last) for i, t in enumerate(types))


# --------------------------------------------------------------------------- the Gymnasium checker

def test_gymnasium_check_env(tiny):
    gymnasium = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    # Made through the registry so that the env has a spec: check_env then also runs its determinism and
    # close checks (they are skipped for an env without one).
    gymnasium.register("quadplan-test/Planning-v0", entry_point="quadplan.env:GymPlanningEnv")
    try:
        env = gymnasium.make("quadplan-test/Planning-v0", scenario=tiny, disable_env_checker=True).unwrapped
        assert env.spec is not None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env)
    finally:
        gymnasium.registry.pop("quadplan-test/Planning-v0", None)
    # Only the two advisory warnings about the spaces' design: unbounded positions, actions in m/s.
    allowed = ("infinity", "symmetric and normalized")
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in allowed)]
    assert unexpected == []


def test_gym_episode_matches_dm_env(tiny):
    pytest.importorskip("gymnasium")
    from quadplan.env import GymPlanningEnv

    env = GymPlanningEnv(tiny, seed=2)
    obs, info = env.reset()
    assert info["status"] is None
    policy, rewards = toward_goal(), []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        rewards.append(reward)
        if terminated or truncated:
            break
    assert terminated and not truncated and info["status"] == "success" == env.record()["status"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    dm = PlanningEnv(tiny, seed=2)
    steps = fly(dm, toward_goal())
    assert rewards == [s.reward for s in steps[1:]]
    same_record(env.record(), dm.record())
    # reset(seed=n) sets the episode seed; reset() keeps it.
    env.reset(seed=5)
    env.reset()
    assert env.seed == 5 == env.env.seed


def test_gym_timeout_is_truncation(tmp_path):
    pytest.importorskip("gymnasium")
    from quadplan.env import GymPlanningEnv

    env = GymPlanningEnv(_write(tmp_path, TINY.format(time_limit=3.0)))
    env.reset()
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(2))
        if terminated or truncated:
            break
    assert truncated and not terminated and info["status"] == "timeout"


# --------------------------------------------------------------------------- the same episode as run_episode

@pytest.mark.parametrize("compiled", [None, False], ids=["default", "pure-python"])
def test_env_record_equals_run_episode_with_the_policy_as_planner(tiny, compiled):
    policy = toward_goal(1.0)
    env = PlanningEnv(tiny, seed=4, compiled=compiled)
    steps = fly(env, policy)
    rec = env.record()
    assert rec["status"] == "success" and rec["planner"] == "policy" and rec["seed"] == 4
    assert rec["planner_ticks"] == len(steps) - 1
    same_record(rec, run_episode(env.scenario, PolicyPlanner(policy), seed=4, compiled=compiled).record)
    # Another seed is another trial (the gusts): the comparison above is not trivially true.
    other = run_episode(env.scenario, PolicyPlanner(policy), seed=5, compiled=compiled).record
    assert other["path_length"] != rec["path_length"]


def test_heading_action_is_the_builtin_straight_planner(tiny):
    env = PlanningEnv(tiny, seed=1, action="heading", name="straight")
    fly(env, heading_to_goal)
    same_record(env.record(), run_episode(env.scenario, "straight", seed=1).record)
    same_record(env.record(), run_episode(env.scenario, PolicyPlanner(heading_to_goal, "straight",
                                                                      action="heading"), seed=1).record)


def test_reset_replays_the_seed_and_the_seed_attribute_changes_it(tiny):
    env = PlanningEnv(tiny, seed=7)
    fly(env, toward_goal())
    first = env.record()
    fly(env, toward_goal())
    same_record(first, env.record())
    env.seed = 8
    env.reset()
    with pytest.raises(RuntimeError, match="before the episode ended"):
        env.record()
    fly(env, toward_goal())
    assert env.record()["seed"] == 8 and env.record()["path_length"] != first["path_length"]


# --------------------------------------------------------------------------- how episodes end, rewards

def test_collision_is_termination_with_discount_zero(tmp_path):
    env = PlanningEnv(_write(tmp_path, BLOCKED), reward=Reward(collision=25.0))
    steps = fly(env, toward_goal(1.0))
    last = steps[-1]
    assert last.step_type is dm_env.StepType.LAST and last.discount == 0.0
    assert env.status == "collision" == env.record()["status"]
    assert env.record()["first_collision"]["obstacle"] == "wall"
    assert last.reward < -20.0              # the penalty is in the last step's reward
    assert all(s.discount == 1.0 for s in steps[1:-1])


def test_timeout_is_truncation_with_discount_one(tmp_path):
    env = PlanningEnv(_write(tmp_path, TINY.format(time_limit=3.0)))
    steps = fly(env, hover)
    assert steps[-1].discount == 1.0 and steps[-1].last()
    assert env.record()["status"] == "timeout" and env.record()["sim_time"] == pytest.approx(3.0)


def test_stuck_is_truncation_with_discount_one(tmp_path):
    env = PlanningEnv(_write(tmp_path, TINY.format(time_limit=30.0)))
    steps = fly(env, hover)
    assert env.status == "stuck" and steps[-1].discount == 1.0 and steps[-1].last()
    assert env.record()["sim_time"] < 15.0


def test_rewards_are_progress_minus_time_cost_plus_the_success_bonus(tiny):
    env = PlanningEnv(tiny)
    steps = fly(env, toward_goal(1.5))
    dist = [float(np.linalg.norm(s.observation["goal_relative"])) for s in steps]
    for i, s in enumerate(steps[1:-1], start=1):
        assert s.step_type is dm_env.StepType.MID and s.discount == 1.0
        assert s.reward == pytest.approx(dist[i - 1] - dist[i] - 0.01, abs=1e-12)
    assert steps[-1].discount == 0.0 and env.status == "success"
    assert steps[-1].reward == pytest.approx(dist[-2] - dist[-1] - 0.01 + 10.0, abs=1e-12)
    assert dist[-1] < 0.3                    # the final observation is the state at the goal
    assert Reward()(2.0, 1.5, "diverged") == pytest.approx(0.5 - 0.01 - 10.0)


def test_episode_ending_in_the_climb(tmp_path):
    env = PlanningEnv(_write(tmp_path, TINY.format(time_limit=0.2)))
    first = env.reset()
    assert first.first()
    last = env.step(np.zeros(2))
    assert last.last() and last.discount == 1.0 and env.status == "timeout"
    assert env.record()["planner_ticks"] == 0
    assert env.step(np.zeros(2)).first()     # and a fresh episode after it


# --------------------------------------------------------------------------- observation and action

def _obstacle(name, shape, x, y, **kw):
    return ObstacleState(name=name, shape=shape, position=np.array([x, y]), velocity=np.array(kw.pop("v", (0.0, 0.0))),
                         **kw)


def test_encoding_k_nearest_by_surface_distance_and_mask():
    obstacles = (
        _obstacle("small", "cylinder", 1.0, 3.0, radius=0.1),                    # centre 2.0, surface 1.9
        _obstacle("big", "cylinder", 5.0, 1.0, radius=3.0, v=(0.5, -0.2)),       # centre 4.0, surface 1.0
        _obstacle("box", "box", 1.0, -0.2, half_size=(0.5, 0.25), yaw=math.pi / 2, moving=True, v=(0, 1)),
        _obstacle("far", "cylinder", 9.0, 9.0, radius=0.5),
    )
    obs = Observation(time=2.5, position=np.array([1.0, 1.0, 1.0]), velocity=np.array([0.1, 0.2, 0.0]), yaw=0.3,
                      goal=np.array([4.0, 5.0]), goal_tolerance=0.3, arena=(10.0, 10.0), altitude=1.0,
                      quad_radius=0.16, obstacles=obstacles)
    ob = encode(obs, k=3)
    # The box turned by 90 deg has its 0.5 m half length along y: its face is 1.2 - 0.5 m away. By
    # centre distance the order would be box, small, big; by surface distance it is box, big, small.
    np.testing.assert_allclose(ob["obstacle_distance"], [0.7, 1.0, 1.9])
    np.testing.assert_allclose(ob["obstacle_position"], [[0.0, -1.2], [4.0, 0.0], [0.0, 2.0]])
    np.testing.assert_allclose(ob["obstacle_velocity"], [[0.0, 1.0], [0.5, -0.2], [0.0, 0.0]])
    np.testing.assert_allclose(ob["obstacle_size"], [[0.25, 0.5], [3.0, 3.0], [0.1, 0.1]], atol=1e-12)
    np.testing.assert_array_equal(ob["obstacle_mask"], [1, 1, 1])
    np.testing.assert_allclose(ob["goal_relative"], [3.0, 4.0])
    np.testing.assert_allclose(ob["yaw"], [0.3])
    np.testing.assert_allclose(ob["time"], [2.5])
    # More rows than obstacles: padding rows are zeros with mask 0, after the real ones.
    wide = encode(obs, k=6)
    np.testing.assert_array_equal(wide["obstacle_mask"], [1, 1, 1, 1, 0, 0])
    for key in ("obstacle_position", "obstacle_velocity", "obstacle_size", "obstacle_distance"):
        np.testing.assert_array_equal(wide[key][:3], ob[key])
        assert not wide[key][4:].any()
    assert all(v.dtype == np.float64 for v in wide.values())
    spec = qenv.observation_spec(6)
    assert {k: s.shape for k, s in spec.items()} == {k: v.shape for k, v in wide.items()}
    for key, s in spec.items():
        s.validate(wide[key])


def test_env_observation_mask_on_a_hand_made_world(tiny):
    env = PlanningEnv(tiny, k=3)
    ob = env.reset().observation
    np.testing.assert_array_equal(ob["obstacle_mask"], [1, 1, 0])
    assert ob["obstacle_position"][2].tolist() == [0.0, 0.0]
    xy = ob["position"][:2]
    # The pillar (2.0, 2.8) r 0.3 is nearer than the box at (1.0, 3.5) + its motion so far.
    np.testing.assert_allclose(ob["obstacle_position"][0] + xy, [2.0, 2.8])
    np.testing.assert_allclose(ob["obstacle_size"][0], [0.3, 0.3])
    np.testing.assert_allclose(ob["obstacle_distance"][0], np.hypot(*(np.array([2.0, 2.8]) - xy)) - 0.3)
    assert ob["obstacle_velocity"][1] == pytest.approx([0.5, 0.0])    # the mover, on its way to (3, 3.5)
    assert ob["obstacle_distance"][0] < ob["obstacle_distance"][1]
    assert ob["time"][0] > 0.5 and abs(ob["position"][2] - 1.0) < 0.05    # after the take-off climb


def test_actions_are_clipped_to_their_spec():
    sp = to_setpoint([5.0, 5.0])
    assert math.hypot(*sp.velocity) == pytest.approx(2.0) and sp.velocity[0] == pytest.approx(sp.velocity[1])
    assert to_setpoint([0.3, -0.4]).velocity == (0.3, -0.4)
    assert to_setpoint([3.0, 0.0], v_max=1.0).velocity == (1.0, 0.0)
    assert to_setpoint([math.pi / 2, 7.0], "heading").velocity == pytest.approx(Setpoint.heading(math.pi / 2, 2.0)
                                                                                 .velocity)
    assert to_setpoint([0.0, -1.0], "heading").velocity == (0.0, 0.0)
    for bad in ([np.nan, 0.0], [0.0, np.inf], [1.0, 2.0, 3.0]):
        with pytest.raises(ValueError):
            to_setpoint(bad)
    spec = qenv.action_spec("heading", 1.5)
    assert spec.minimum.tolist() == [-math.pi, 0.0] and spec.maximum.tolist() == [math.pi, 1.5]
    assert qenv.action_spec().minimum.tolist() == [-2.0, -2.0] and qenv.V_MAX == 2.0
    with pytest.raises(ValueError, match="action must be one of"):
        PlanningEnv("paper-static", action="thrust")


def test_a_bad_action_raises_and_leaves_the_episode_as_it_was(tiny):
    env = PlanningEnv(tiny)
    first = env.reset()
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([np.nan, 0.0]))
    nxt = env.step(np.array([1.0, 0.0]))
    assert nxt.mid() and nxt.observation["time"][0] == pytest.approx(first.observation["time"][0] + 0.05)


# --------------------------------------------------------------------------- a policy as a planner

def test_policy_planner_errors_are_episode_errors(tiny):
    def broken(ob):
        raise RuntimeError("no weights")

    rec = run_episode(load_scenario_file(tiny), PolicyPlanner(broken, "broken")).record
    assert rec["status"] == "error" and "no weights" in rec["error"] and rec["planner"] == "broken"
    rec = run_episode(load_scenario_file(tiny), PolicyPlanner(lambda ob: [np.nan, 0.0])).record
    assert rec["status"] == "error" and "non-finite" in rec["error"]


def test_the_docstring_plugin_runs_from_the_command_line(tiny, tmp_path, capsys):
    """The module docstring's plug-in example, as a file, through `quadplan run --plugin`."""
    doc = inspect.getdoc(qenv)
    code = textwrap.dedent(doc[doc.rindex("\n", 0, doc.index("# my_policy.py:")) + 1:])
    plugin = tmp_path / "my_policy.py"
    plugin.write_text(code)
    from quadplan import planners

    try:
        assert main(["run", tiny, "--planner", "my-policy", "--plugin", str(plugin), "--seed", "4", "--json"]) == 0
    finally:    # the plug-in's planner leaves with this test (another test's plug-in may take the name)
        planners.REGISTRY.pop("my-policy", None)
    rec = json.loads(capsys.readouterr().out)
    assert rec.pop("scenario_file") == os.path.abspath(tiny)     # `run` adds which file flew
    assert rec["planner"] == "my-policy" and rec["status"] == "success"
    env = PlanningEnv(tiny, seed=4, name="my-policy")
    fly(env, toward_goal(1.0))
    same_record(rec, env.record())


def test_imports_without_gymnasium():
    code = textwrap.dedent("""
        import sys
        sys.modules["gymnasium"] = None          # as if not installed
        import quadplan.env
        env = quadplan.env.PlanningEnv("paper-static")
        try:
            quadplan.env.GymPlanningEnv
        except ImportError as e:
            print("ImportError:", e)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, "MUJOCO_GL": "disable"}).stdout
    assert "ImportError:" in out and "pip install 'quadplan[gym]'" in out


def test_the_environment_flies_under_a_condition(tmp_path):
    """A condition reaches the episode: under a 1 m sensing range the far pillar is masked out of the
    observation (it is in it under oracle), and the record says which condition it was."""
    from quadplan.env import PlanningEnv

    world = tmp_path / "w.toml"
    world.write_text('name = "w"\ntime_limit = 5.0\n[arena]\nsize = [10.0, 4.0]\n[start]\nposition = [1.0, 2.0]\n'
                     '[goal]\nposition = [9.0, 2.0]\n[[obstacles]]\nshape = "cylinder"\nposition = [7.0, 3.5]\n'
                     'radius = 0.3\n')
    seen = {}
    for cond in ("oracle", "range-2"):
        env = PlanningEnv(str(world), condition=cond)
        ts = env.reset()
        seen[cond] = float(ts.observation["obstacle_mask"].sum())
        while not ts.last():
            ts = env.step(np.array([1.0, 0.0]))
        assert env.record()["condition"] == cond
    assert seen == {"oracle": 1.0, "range-2": 0.0}
