"""benchmarks/train_ppo.py's smoke training (issue 25): a PPO run of a few thousand steps on two
sub-environment processes writes a policy file that `PolicyPlanner.load` flies, and the export is the
trained network itself: SB3's deterministic action on the same observations, to 1e-6.

CI installs PyTorch's CPU build and the `train` extra (.ci/run), so there a missing stable-baselines3
is an import error; elsewhere the module skips without it."""

from __future__ import annotations

import copy
import importlib.util
import math
import os
from pathlib import Path

import numpy as np
import pytest

if os.environ.get("CI"):
    import stable_baselines3  # noqa: F401 - CI must run this module, never skip it
else:
    pytest.importorskip("stable_baselines3")

import torch  # noqa: E402 - after the check above

from quadplan.env import V_MAX, PolicyPlanner  # noqa: E402
from quadplan.flight.sim import run_episode  # noqa: E402
from quadplan.worlds.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("train_ppo", ROOT / "benchmarks" / "train_ppo.py")
train_ppo = importlib.util.module_from_spec(spec)
spec.loader.exec_module(train_ppo)

STEPS = 2048     # two PPO updates on two sub-environments (n_steps 512 each)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo") / "smoke.npz"
    # One imitation round (the budget runs out during it), then PPO: both phases in the curve.
    model, info = train_ppo.train(STEPS, 0, 2, out, imitate_minutes=1e-3, validate_every=1024,
                                  validation=train_ppo.VALIDATION[::15])
    return model, info, out


def test_a_smoke_training_writes_a_policy_file_that_flies(trained):
    model, info, out = trained
    assert model.num_timesteps >= STEPS and info["steps"] == STEPS and info["envs"] == 2
    assert info["imitation"]["rounds"] == 1 and info["imitation"]["teacher"] == train_ppo.TEACHER
    # Validated after the imitation, after each update from 1024 steps on and at the end; the best (the later
    # of a tie) shipped.
    checks = info["validations"]
    assert [c["ppo_steps"] for c in checks] == [0, 1024, 2048] and {c["worlds"] for c in checks} == {3}
    top = max(c["successes"] for c in checks)
    assert info["selected"] == [c for c in checks if c["successes"] == top][-1]
    assert train_ppo.validate(out, train_ppo.VALIDATION[::15]) == top
    planner = PolicyPlanner.load(out, name="smoke")
    assert (planner.k, planner.action, planner.v_max) == (train_ppo.K, "velocity", V_MAX)
    record = run_episode(load_scenario("sparse:0"), planner, seed=0).record
    assert record["planner"] == "smoke" and record["status"] != "error"
    # Every finished training episode is in the curve, with its family and its reward by component.
    assert info["curve"] and {c["family"] for c in info["curve"]} <= set(train_ppo.FAMILIES)
    phases = [c["phase"] for c in info["curve"]]
    assert phases.count("imitation") == train_ppo.ROUND_WORLDS and phases == sorted(phases)   # imitation first
    steps = [c["steps"] for c in info["curve"]]
    assert steps == sorted(steps) and steps[-1] <= info["imitation"]["steps"] + model.num_timesteps
    for c in info["curve"]:
        assert c["steps"] > 0 and c["status"] in ("success", "collision", "stuck", "timeout", "diverged")
        assert c["terminal"] == {"success": 10.0}.get(c["status"], -10.0)


def test_the_export_is_the_trained_networks_deterministic_action(trained):
    model, _, out = trained
    policy = PolicyPlanner.load(out).policy
    probe = train_ppo.make_training_env(train_ppo.FAMILIES, 1)
    # SB3's float32 network in float64 (a copy): the export's float64 numpy forward must then agree
    # to rounding, so any mistake in layer order, transposition, activation, normalisation or action
    # scaling shows far above 1e-6.
    double = copy.deepcopy(model.policy).double()
    compared = 0
    for episode in range(3):
        ob, _ = probe.inner.reset(seed=train_ppo.TRAIN_SEEDS[0] + episode)
        for _ in range(40):
            # The goal frame by hand: the world's horizontal vectors turned by minus the goal's direction.
            theta = math.atan2(ob["goal_relative"][1], ob["goal_relative"][0])
            to_goal = np.array([[math.cos(theta), math.sin(theta)], [-math.sin(theta), math.cos(theta)]])
            parts = []
            for key in train_ppo.KEYS:
                v = np.array(ob[key], dtype=np.float64)
                if key in ("goal_relative", "velocity", "obstacle_position", "obstacle_velocity", "guide"):
                    v[..., :2] = v[..., :2] @ to_goal.T
                parts.append(v.ravel())
            x = (np.concatenate(parts) - probe.centre) / probe.scale
            with torch.no_grad():   # the actor's layers themselves (SB3's preprocessing casts to float32)
                mean = double.action_net(double.mlp_extractor.forward_actor(torch.as_tensor(x[None]))).numpy()[0]
            ours = policy(ob)
            np.testing.assert_allclose(ours, to_goal.T @ (V_MAX * np.clip(mean, -1.0, 1.0)), rtol=0, atol=1e-6)
            # ... and SB3's own predict (float32) to its precision.
            sb3 = V_MAX * np.clip(model.predict(x.astype(np.float32), deterministic=True)[0], -1.0, 1.0)
            np.testing.assert_allclose(ours, to_goal.T @ sb3, rtol=0, atol=1e-4)
            compared += 1
            ob, _, terminated, truncated, _ = probe.inner.step(ours)
            if terminated or truncated:
                break
    assert compared >= 20


def test_the_teacher_alone_flies_its_own_episode_and_labels_every_tick():
    """`teach` with beta 1 is the teacher planner's own episode (same physics, same ticks, same end), and
    each label is its command turned into the goal frame."""
    from quadplan.planners import make_planner

    env = train_ppo.make_training_env(train_ppo.FAMILIES, 0)
    (episode,) = env.teach([("sparse", 1234)], None, 1.0, 0)
    record = run_episode(load_scenario("sparse:1234"), make_planner(train_ppo.TEACHER, **train_ppo.TEACHER_PARAMS),
                         seed=1234).record
    assert episode["summary"]["status"] == record["status"] == "success"
    assert len(episode["x"]) == len(episode["y"]) == len(episode["returns"]) == record["planner_ticks"]
    # The teacher cruises at 1 m/s: half of v_max, whatever the frame.
    speeds = np.linalg.norm(episode["y"], axis=1)
    assert np.median(speeds) == pytest.approx(0.5, abs=0.05) and speeds.max() <= math.sqrt(2)
    # Heading for the goal, most of the way: the goal frame's +x.
    assert np.median(episode["y"][:, 0]) > 0.4
    # Discounted returns: the last is the last step's reward (+10 and a tick's progress and time cost); an
    # earlier one is each step's reward, from -0.01 at rest to 0.05 - 0.01 at 1 m/s, plus gamma times the
    # next.
    g = episode["returns"].astype(np.float64)
    assert 9.9 < g[-1] < 10.2
    rewards = g[:-1] - train_ppo.GAMMA * g[1:]
    assert rewards.min() > -0.011 and rewards.max() < 0.06 and np.median(rewards) > 0.03


def test_fitting_brings_the_policy_to_the_labels():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = train_ppo.make_training_env(train_ppo.FAMILIES, 0)
    episodes = env.teach([("sparse", 1234), ("crossing", 1235)], None, 1.0, 0)
    x = np.concatenate([e["x"] for e in episodes])
    y = np.concatenate([e["y"] for e in episodes])
    g = np.concatenate([e["returns"] for e in episodes])
    model = PPO("MlpPolicy", DummyVecEnv([lambda: train_ppo.make_training_env("sparse", 0)]), seed=0, device="cpu")

    def action_error():
        with torch.no_grad():
            latent = model.policy.mlp_extractor.forward_actor(torch.as_tensor(x))
            return float(((model.policy.action_net(latent).numpy() - y) ** 2).mean())

    before = action_error()
    final_batch = train_ppo._fit(model, x, y, g, 0)
    assert action_error() < 0.2 * before and final_batch < 0.2 * before


def test_the_written_plugin_enters_the_policy_in_a_sweep(trained, tmp_path):
    """What the doc tells a new user: the plug-in written beside a trained policy makes it a planner of
    `quadplan bench`, named after the file, flying that file's network."""
    import shutil

    from quadplan import planners
    from quadplan.sweeps.plugins import load_plugins

    _, _, out = trained
    mine = tmp_path / "my_variant.npz"       # a name no other test's plug-in takes in this process
    shutil.copyfile(out, mine)
    plugin = train_ppo.write_plugin(mine)
    assert plugin == tmp_path / "my_variant_plugin.py"
    load_plugins([str(plugin)])
    try:
        _fly_the_plugin(plugin, mine, tmp_path)
    finally:
        planners.REGISTRY.pop("my-variant", None)    # the plug-in's planner stays in this test


def _fly_the_plugin(plugin, mine, tmp_path):
    from quadplan.planners import make_planner
    from quadplan.sweeps import bench

    planner = make_planner("my-variant")
    reference = PolicyPlanner.load(mine)
    a = run_episode(load_scenario("crossing:3"), planner, seed=3).record
    b = run_episode(load_scenario("crossing:3"), reference, seed=3).record
    assert a["planner"] == "my-variant" and (a["status"], a["sim_time"], a["path_length"]) == \
        (b["status"], b["sim_time"], b["path_length"])
    sweep = bench.plan_sweep(["my-variant"], ["sparse"], "0", plugins=(str(plugin),))
    bench.run_sweep(sweep, tmp_path / "sweep", workers=1, progress="none")
    (record,) = bench.read_episodes(tmp_path / "sweep").values()
    assert record["planner"] == "my-variant" and record["status"] != "error", record["error"]
