"""What learning in the environment needs (issue 25): a reward that doing nothing cannot game, its
components, registered and vectorised Gymnasium environments whose worlds and trials are bench's,
and policies as files that round-trip to the bit."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest

from quadplan.env import (
    MLPPolicy,
    PlanningEnv,
    PolicyPlanner,
    Reward,
    encode,
    gym_ids,
    normalisation,
    observation_spec,
)
from quadplan.flight.metrics import WALL_CLOCK_KEYS
from quadplan.flight.sim import run_episode
from quadplan.planners.policy import rotated
from quadplan.worlds.scenario import load_scenario
from tests.test_env import fly, hover, same_record, toward_goal


def _return(env) -> tuple[float, str, list[dict]]:
    steps, terms = [env.reset()], []
    while not steps[-1].last():
        steps.append(env.step(POLICIES[env.policy_name](steps[-1].observation)))
        terms.append(dict(env.reward_terms))
    return sum(s.reward for s in steps[1:]), env.status, terms


POLICIES = {"hover": hover, "goal": toward_goal(1.0)}


def test_hovering_scores_below_heading_for_the_goal_on_every_seed_and_on_average():
    returns = {name: [] for name in POLICIES}
    statuses = {name: [] for name in POLICIES}
    for seed in range(4):
        for name in POLICIES:
            env = PlanningEnv(f"sparse:{seed}")
            env.policy_name = name
            ret, status, terms = _return(env)
            returns[name].append(ret)
            statuses[name].append(status)
            # The components add up to the reward, and the terminal term is the status's.
            assert terms[-1]["terminal"] == {"success": 10.0}.get(status, -10.0 if status != "error" else 0.0)
    assert set(statuses["hover"]) == {"stuck"}                 # the no-progress rule ends a hover
    assert set(statuses["goal"]) <= {"success", "collision"}  # it flies into whatever is on the line
    assert np.mean(returns["hover"]) < np.mean(returns["goal"])
    assert max(returns["hover"]) < min(returns["goal"])


def test_every_terminal_status_has_its_own_weight():
    r = Reward(stuck=3.0, timeout=4.0, diverged=5.0, collision=6.0, error=7.0, success=8.0)
    for status, term in (("stuck", -3.0), ("timeout", -4.0), ("diverged", -5.0), ("collision", -6.0),
                         ("error", -7.0), ("success", 8.0), (None, 0.0)):
        t = r.terms(2.0, 1.5, status)
        assert t == {"progress": 0.5, "time": -0.01, "terminal": term}
        assert r(2.0, 1.5, status) == pytest.approx(0.49 + term, abs=1e-12)


def test_a_family_env_flies_benchs_world_and_trial():
    env = PlanningEnv("crossing:5")
    assert env.seed == 5
    fam = PlanningEnv("crossing", seed=7)
    assert fam.scenario == load_scenario("crossing:7")
    fam.seed = 9
    fam.reset()
    assert fam.scenario == load_scenario("crossing:9")
    # The env's episode with a policy is bench's episode of that policy as a planner, seed for seed.
    steps = fly(env, toward_goal(1.0))
    planner = PolicyPlanner(toward_goal(1.0))
    rec = run_episode(load_scenario("crossing:5"), planner, seed=5).record
    a, b = env.record(), dict(rec)
    assert len(steps) > 10
    assert {k: v for k, v in a.items() if k not in WALL_CLOCK_KEYS} == \
        {k: v for k, v in b.items() if k not in WALL_CLOCK_KEYS}


def test_registered_ids_make_envs_that_pass_gymnasiums_checker():
    from gymnasium.utils.env_checker import check_env

    ids = gym_ids()
    assert ids["quadplan/PaperStatic-v0"] == "paper-static" and ids["quadplan/Crossing-v0"] == "crossing"
    env = gymnasium.make("quadplan/Sparse-v0")
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert info["scenario"] == "sparse:3" and env.observation_space.contains(obs)
    env.close()
    again = gymnasium.make("quadplan.env:quadplan/PaperDynamic-v0")
    assert again.unwrapped.env.scenario.source == "paper-dynamic"


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_a_vector_env_gives_each_sub_env_the_world_it_was_asked_for(mode):
    envs = gymnasium.make_vec("quadplan/Sparse-v0", num_envs=4, vectorization_mode=mode)
    try:
        obs, info = envs.reset(seed=10)
        assert list(info["scenario"]) == [f"sparse:{s}" for s in range(10, 14)]
        goals = [load_scenario(f"sparse:{s}").goal for s in range(10, 14)]
        np.testing.assert_array_equal(obs["goal"], np.array(goals))
        for _ in range(5):
            obs, reward, terminated, truncated, info = envs.step(np.tile([0.5, 0.0], (4, 1)))
        assert obs["position"].shape == (4, 3) and np.isfinite(reward).all()
        assert not np.allclose(obs["position"][0], obs["position"][1])
    finally:
        envs.close()


def _random_policy(rng, k=4, action="velocity", guide=False) -> MLPPolicy:
    keys = ("goal_relative", "velocity", "obstacle_position", "obstacle_mask") + (("guide",) if guide else ())
    n = 2 + 3 + 2 * k + k + 2 * guide
    sizes = [n, 16, 16, 2]
    return MLPPolicy([rng.normal(size=(a, b)) for a, b in zip(sizes, sizes[1:], strict=False)],
                     [rng.normal(size=b) for b in sizes[1:]], activation="tanh", obs_keys=keys,
                     obs_centre=rng.normal(size=n), obs_scale=rng.uniform(0.5, 2.0, n),
                     action_centre=np.zeros(2), action_scale=np.full(2, 1.5), action=action, k=k, v_max=1.5)


def test_a_policy_file_round_trips_to_the_bit(tmp_path):
    rng = np.random.default_rng(0)
    policy = _random_policy(rng)
    path = tmp_path / "policy.npz"
    policy.save(path)
    back = MLPPolicy.load(path)
    for a, b in zip(policy.weights + policy.biases, back.weights + back.biases, strict=True):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert (back.obs_keys, back.activation, back.action, back.k, back.v_max) == \
        (policy.obs_keys, policy.activation, policy.action, policy.k, policy.v_max)
    env = PlanningEnv("sparse:1", k=4, v_max=1.5)
    ob = env.reset().observation
    for _ in range(20):
        act = policy(ob)
        assert np.array_equal(act, back(ob)) and np.all(np.abs(act) <= 1.5)
        ob = env.step(act).observation
    planner = PolicyPlanner.load(path, name="loaded")
    assert (planner.name, planner.k, planner.v_max) == ("loaded", 4, 1.5)
    assert run_episode(load_scenario("sparse:1"), planner, seed=1).record["planner"] == "loaded"


def test_a_policy_forward_pass_is_the_textbook_mlp():
    rng = np.random.default_rng(1)
    policy = _random_policy(rng)
    ob = {key: rng.normal(size=spec.shape) for key, spec in observation_spec(4).items()}
    x = (np.concatenate([np.ravel(ob[k]) for k in policy.obs_keys]) - policy.obs_centre) / policy.obs_scale
    h = np.tanh(np.tanh(x @ policy.weights[0] + policy.biases[0]) @ policy.weights[1] + policy.biases[1])
    y = h @ policy.weights[2] + policy.biases[2]
    np.testing.assert_allclose(policy(ob), 1.5 * np.clip(y, -1, 1), rtol=1e-12)


def test_a_goal_frame_policy_is_the_world_frame_network_on_the_turned_observation(tmp_path):
    """frame = "goal": the network sees the horizontal vectors turned so that the goal is along +x, and its
    action is turned back; a file keeps its frame, and a file without one is in the world frame."""
    rng = np.random.default_rng(2)
    world = _random_policy(rng, k=4)
    goal = MLPPolicy(world.weights, world.biases, activation="tanh", obs_keys=world.obs_keys,
                     obs_centre=world.obs_centre, obs_scale=world.obs_scale, action_centre=world.action_centre,
                     action_scale=world.action_scale, k=4, v_max=1.5, frame="goal")
    for _ in range(5):
        ob = {key: rng.normal(size=spec.shape) for key, spec in observation_spec(4).items()}
        theta = math.atan2(ob["goal_relative"][1], ob["goal_relative"][0])
        c, s_ = math.cos(theta), math.sin(theta)
        turned = dict(ob)
        for key in ("goal_relative", "velocity", "obstacle_position"):
            v = np.array(ob[key], dtype=float)
            x, y = v[..., 0].copy(), v[..., 1].copy()
            v[..., 0], v[..., 1] = c * x + s_ * y, -s_ * x + c * y
            turned[key] = v
        assert turned["goal_relative"][1] == pytest.approx(0.0, abs=1e-12) and turned["goal_relative"][0] > 0
        # The guide is a horizontal vector too: one along the goal's direction turns onto +x.
        along = rotated({**ob, "guide": ob["goal_relative"] / 7.0}, theta)["guide"]
        assert along[1] == pytest.approx(0.0, abs=1e-12) and along[0] > 0
        a = world(turned)
        np.testing.assert_allclose(goal(ob), [c * a[0] - s_ * a[1], s_ * a[0] + c * a[1]], rtol=0, atol=1e-12)
    goal.save(tmp_path / "goal.npz")
    assert MLPPolicy.load(tmp_path / "goal.npz").frame == "goal"
    with np.load(tmp_path / "goal.npz") as z:       # a file from before frames existed
        np.savez(tmp_path / "old.npz", **{k: z[k] for k in z.files if k != "frame"})
    assert MLPPolicy.load(tmp_path / "old.npz").frame == "world"
    with pytest.raises(ValueError, match="frame must be one of"):
        MLPPolicy(world.weights, world.biases, obs_keys=world.obs_keys, obs_centre=world.obs_centre,
                  obs_scale=world.obs_scale, action_centre=world.action_centre, action_scale=world.action_scale,
                  frame="body")


@pytest.mark.parametrize("world", ["dense:0", "dense:1", "crossing:0"])
def test_the_guide_is_vos_route_and_flying_it_clears_the_static_obstacles(world):
    """The observation's guide is, tick by tick, the preferred velocity of `vo` with the guide's margin and
    replanning (its route round the static obstacles); flown alone at its 1 m/s it reaches the goal
    through dense pillars without a contact."""
    from quadplan.planners import make_planner
    from quadplan.planners.policy import GUIDE_MARGIN, GUIDE_REPLAN

    env = PlanningEnv(world, guide=True)
    assert env.observation_spec()["guide"].shape == (2,) and "guide" not in PlanningEnv(world).observation_spec()
    vo = make_planner("vo", margin=GUIDE_MARGIN, replan_distance=GUIDE_REPLAN)
    steps = [env.reset()]
    vo.reset(env.start_observation)
    while not steps[-1].last():
        guide = steps[-1].observation["guide"]
        vo.plan(env.observation)
        assert np.array_equal(guide, vo.debug()["preferred"])
        assert np.linalg.norm(guide) <= 1.0 + 1e-9
        steps.append(env.step(guide))
    record = env.record()
    assert record["planner_ticks"] == len(steps) - 1
    if world.startswith("dense"):
        assert record["status"] == "success" and record["collisions"] == 0


def test_a_policy_that_reads_the_guide_flies_it_in_a_sweep_as_in_the_env(tmp_path):
    """A file whose obs_keys list `guide` makes a planner that computes it (`PolicyPlanner.load`), and the
    sweep's episode is the env's, tick for tick; a policy without it is given none."""
    rng = np.random.default_rng(3)
    policy = _random_policy(rng, guide=True)
    policy.save(tmp_path / "guided.npz")
    planner = PolicyPlanner.load(tmp_path / "guided.npz")
    assert planner.guide and MLPPolicy.load(tmp_path / "guided.npz").guide
    assert not PolicyPlanner.load(_saved(_random_policy(rng), tmp_path / "plain.npz")).guide
    env = PlanningEnv("sparse:2", k=4, v_max=1.5, guide=True)
    fly(env, policy)
    same_record(env.record(), run_episode(load_scenario("sparse:2"), planner, seed=2).record, ignore=("planner",))
    seen = []
    plain = PolicyPlanner(lambda ob: seen.append(set(ob)) or np.zeros(2), k=4)
    run_episode(load_scenario("sparse:2"), plain, seed=2)
    assert seen and "guide" not in seen[0]


def _saved(policy: MLPPolicy, path):
    policy.save(path)
    return path


def test_a_file_that_is_not_a_policy_is_one_clear_error(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, w0=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="not a quadplan policy file"):
        MLPPolicy.load(bad)
    with pytest.raises(ValueError, match="not a quadplan policy file"):
        MLPPolicy.load(tmp_path / "missing.npz")


def test_normalisation_brings_every_observation_to_order_one():
    env = PlanningEnv("crossing:2", guide=True)
    scale = normalisation(env)
    steps = fly(env, toward_goal(1.0))
    for s in steps:
        for key, (centre, sc) in scale.items():
            z = (s.observation[key] - centre) / sc
            assert np.all(np.abs(z) <= 2.0), key
    assert set(scale) == set(encode.__globals__["_shapes"](env.k, guide=True))


def test_the_shipped_ppo_planner_flies_the_packaged_network_in_numpy():
    import subprocess
    import sys

    from quadplan.planners import make_planner, planner_names
    from quadplan.planners.ppo import POLICY_FILE
    from quadplan.sweeps.suite import planner_labels

    assert "ppo" in planner_names() and "ppo" in planner_labels(None)      # in the default suite
    planner = make_planner("ppo")
    shipped = MLPPolicy.load(POLICY_FILE)
    # A 128 x 128 tanh network over the training observation in the goal frame, acting as the file says.
    assert [w.shape[1] for w in shipped.weights] == [128, 128, 2] and shipped.activation == "tanh"
    assert shipped.frame == "goal" and shipped.guide and "guide" in shipped.obs_keys
    assert (planner.k, planner.action, planner.v_max, planner.guide) == (shipped.k, shipped.action, shipped.v_max,
                                                                         shipped.guide)
    ob = PlanningEnv("dense:2", k=shipped.k, guide=True).reset().observation
    assert np.array_equal(planner.policy(ob), shipped(ob))
    # No deep-learning library at run time: an episode in a fresh interpreter imports no torch.
    code = ("import sys; from quadplan.flight.sim import run_episode; from quadplan.worlds.scenario import "
            "load_scenario; r = run_episode(load_scenario('sparse:0'), 'ppo', seed=0).record; "
            "assert 'torch' not in sys.modules and r['planner'] == 'ppo', r; print(r['status'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
