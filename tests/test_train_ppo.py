"""benchmarks/train_ppo.py's smoke training (issue 25): a PPO run of a few thousand steps on two
sub-environment processes writes a policy file that `PolicyPlanner.load` flies, and the export is the
trained network itself: SB3's deterministic action on the same observations, to 1e-6.

CI installs PyTorch's CPU build and the `train` extra (.ci/run), so there a missing stable-baselines3
is an import error; elsewhere the module skips without it."""

from __future__ import annotations

import copy
import importlib.util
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
    model, info = train_ppo.train(STEPS, 0, 2, out)
    return model, info, out


def test_a_smoke_training_writes_a_policy_file_that_flies(trained):
    model, info, out = trained
    assert model.num_timesteps >= STEPS and info["steps"] == STEPS and info["envs"] == 2
    planner = PolicyPlanner.load(out, name="smoke")
    assert (planner.k, planner.action, planner.v_max) == (train_ppo.K, "velocity", V_MAX)
    record = run_episode(load_scenario("sparse:0"), planner, seed=0).record
    assert record["planner"] == "smoke" and record["status"] != "error"
    # Every finished training episode is in the curve, with its family and its reward by component.
    assert info["curve"] and {c["family"] for c in info["curve"]} <= set(train_ppo.FAMILIES)
    for c in info["curve"]:
        assert 0 < c["steps"] <= model.num_timesteps and c["status"] in ("success", "collision", "stuck",
                                                                          "timeout", "diverged")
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
            x = (np.concatenate([np.ravel(ob[k]) for k in train_ppo.KEYS]) - probe.centre) / probe.scale
            with torch.no_grad():   # the actor's layers themselves (SB3's preprocessing casts to float32)
                mean = double.action_net(double.mlp_extractor.forward_actor(torch.as_tensor(x[None]))).numpy()[0]
            ours = policy(ob)
            np.testing.assert_allclose(ours, V_MAX * np.clip(mean, -1.0, 1.0), rtol=0, atol=1e-6)
            # ... and SB3's own predict (float32) to its precision.
            sb3 = V_MAX * np.clip(model.predict(x.astype(np.float32), deterministic=True)[0], -1.0, 1.0)
            np.testing.assert_allclose(ours, sb3, rtol=0, atol=1e-4)
            compared += 1
            ob, _, terminated, truncated, _ = probe.inner.step(ours)
            if terminated or truncated:
                break
    assert compared >= 20
