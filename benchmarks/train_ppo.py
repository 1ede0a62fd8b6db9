"""Train the `ppo` baseline: PPO (stable-baselines3, an MLP) on the generated families, exported as the
numpy policy file the `ppo` planner flies; then evaluate it against the classical planners on the
benchmark's own seeds and write docs/learned-baseline.md with its training curve.

    pip install torch==2.13.0            # PyTorch's CPU build first (else pip fetches a CUDA build)
    pip install -e '.[train]'            # stable-baselines3
    python benchmarks/train_ppo.py --envs 2 --minutes 45 # the shipped policy (seed 0; 451,584 steps here)
    python benchmarks/train_ppo.py --steps 2000000 --envs 2 --out my.npz --doc ''   # a longer variant
    python benchmarks/train_ppo.py --steps 5000 --out /tmp/p.npz --no-eval --doc ''   # a smoke run

Method. Each of `--envs` sub-environments (processes) flies all the training families: every REPEAT-th
reset draws a family and a fresh world and trial FAMILY:s with s from TRAIN_SEEDS, disjoint from the
seeds the benchmark evaluates (0-119), so the evaluation worlds are never seen in training; the resets
between fly that world again (the policy samples its actions, so each of them is another flight). The observation is
`quadplan.env.encode`'s (the k = 8 nearest obstacles), the keys KEYS flattened and normalised by
`quadplan.env.normalisation`; the action is (vx, vy) = v_max * a for a in [-1, 1]^2; the reward is
`quadplan.env.Reward()`'s default. PPO's policy network (two tanh layers of 64) is exported with its
action head as an `MLPPolicy` (.npz), whose deterministic action is the network's mean clipped to
[-1, 1], as SB3's `predict(deterministic=True)` gives it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "disable")

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

FAMILIES = ("sparse", "dense", "crossing")
TRAIN_SEEDS = (1000, 2**31 - 1)        # evaluation uses 0-119
KEYS = ("goal_relative", "velocity", "obstacle_position", "obstacle_velocity", "obstacle_size",
        "obstacle_distance", "obstacle_mask")
K = 8
SHIPPED = ROOT / "quadplan" / "planners" / "ppo.npz"
DOC = ROOT / "docs" / "learned-baseline.md"
EVAL_PLANNERS = ("straight", "apf", "fcdapf", "vo", "astar")
CHECKPOINT = 50_000   # steps between progress notes (beside --out, .progress.json)
# Episodes flown on each drawn world: composing and compiling a new world's MuJoCo model costs about ten
# times the reset of one already built (cached), as much as a whole short episode.
REPEAT = 4


def make_training_env(families, seed: int):
    """A Gymnasium env for PPO: flat, normalised observation; action in [-1, 1]^2. Every REPEAT-th reset
    draws a new training world and trial (a family of `families`, then a seed of TRAIN_SEEDS, from a
    Generator seeded by `seed`); the resets between fly the same one again."""
    import gymnasium
    from gymnasium import spaces

    from quadplan.env import V_MAX, GymPlanningEnv, normalisation

    families = (families,) if isinstance(families, str) else tuple(families)

    class TrainingEnv(gymnasium.Env):
        metadata = {"render_modes": []}

        def __init__(self):
            self.inners = {f: GymPlanningEnv(f, seed=TRAIN_SEEDS[0], k=K) for f in families}
            self.family = families[0]
            self.inner = self.inners[self.family]
            # Every family has the same arena, time limit and v_max, hence the same normalisation.
            scale = normalisation(self.inner)
            self.centre = np.concatenate([np.ravel(scale[k][0]) for k in KEYS])
            self.scale = np.concatenate([np.ravel(scale[k][1]) for k in KEYS])
            self.observation_space = spaces.Box(-np.inf, np.inf, self.centre.shape, np.float32)
            self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
            self.rng = np.random.default_rng(seed)
            self.resets = 0
            self.world_seed = TRAIN_SEEDS[0]
            self._terms: dict[str, float] = {}

        def _flat(self, ob):
            return ((np.concatenate([np.ravel(ob[k]) for k in KEYS]) - self.centre) / self.scale).astype(np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            if seed is not None:
                self.rng = np.random.default_rng(seed)
                self.resets = 0
            if self.resets % REPEAT == 0:
                self.family = families[int(self.rng.integers(len(families)))]
                self.world_seed = int(self.rng.integers(*TRAIN_SEEDS))
            self.resets += 1
            self.inner = self.inners[self.family]
            ob, info = self.inner.reset(seed=self.world_seed)
            self._terms = {"progress": 0.0, "time": 0.0, "terminal": 0.0}
            return self._flat(ob), info

        def step(self, action):
            a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
            ob, reward, terminated, truncated, info = self.inner.step(V_MAX * a)
            for key, v in info["reward"].items():
                self._terms[key] += v
            if terminated or truncated:
                info = dict(info, summary={"family": self.family, "status": info["status"], **self._terms})
            return self._flat(ob), reward, terminated, truncated, info

    return TrainingEnv()


def _env_factory(families, seed: int):
    def make():
        from stable_baselines3.common.monitor import Monitor

        return Monitor(make_training_env(families, seed))
    return make


def export(model, path: Path, centre, scale) -> None:
    """The PPO policy's mean network as an MLPPolicy file (float64 copies of the torch weights)."""
    import torch

    from quadplan.env import V_MAX, MLPPolicy

    layers = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    layers.append(model.policy.action_net)
    act = model.policy.mlp_extractor.policy_net[1]
    activation = {"Tanh": "tanh", "ReLU": "relu"}[type(act).__name__]
    weights = [m.weight.detach().double().numpy().T.copy() for m in layers]
    biases = [m.bias.detach().double().numpy().copy() for m in layers]
    MLPPolicy(weights, biases, activation=activation, obs_keys=KEYS, obs_centre=centre, obs_scale=scale,
              action_centre=np.zeros(2), action_scale=np.full(2, V_MAX), action="velocity", k=K,
              v_max=V_MAX).save(path)


def train(steps: int, seed: int, n_envs: int, out: Path, minutes: float | None = None):
    """PPO for `steps` environment steps, or fewer when `minutes` of wall time run out first (then the
    rollout under way is dropped: the policy is the one after the last update, so `--steps` equal to
    the steps it trained on reproduces it); the policy is exported to `out`, also every CHECKPOINT steps
    on the way. Returns the SB3 model and the run's facts (its training curve: one entry per finished
    episode; wall time, the steps trained on, seed, envs)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    torch.set_num_threads(1)
    factories = [_env_factory(FAMILIES, seed * 1000 + i) for i in range(n_envs)]
    vec = SubprocVecEnv(factories, start_method="spawn") if n_envs > 1 else DummyVecEnv(factories)
    curve: list[dict] = []

    probe = make_training_env(FAMILIES[0], 0)
    progress = out.with_name(out.stem + ".progress.json")

    class Curve(BaseCallback):
        """Collects every finished training episode; every `CHECKPOINT` steps writes the curve so far."""

        def __init__(self):
            super().__init__()
            self.next_dump = CHECKPOINT
            self.trained = 0          # steps of the rollouts the policy has been updated on

        def _on_rollout_start(self) -> None:
            self.trained = self.num_timesteps

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "summary" in info:
                    curve.append({"steps": int(self.num_timesteps), **info["summary"]})
            if self.num_timesteps >= self.next_dump:
                self.next_dump += CHECKPOINT
                recent = curve[-200:]
                progress.write_text(json.dumps({"steps": self.num_timesteps, "wall": time.perf_counter() - t0,
                                                "success": float(np.mean([c["status"] == "success" for c in recent]))
                                                if recent else None, "episodes": len(curve)}))
                export(model, out, probe.centre, probe.scale)
            return minutes is None or time.perf_counter() - t0 < 60.0 * minutes

    model = PPO("MlpPolicy", vec, seed=seed, n_steps=512, batch_size=256, n_epochs=10,
                learning_rate=3e-4, gamma=0.99, gae_lambda=0.95, ent_coef=0.0, device="cpu", verbose=0)
    t0 = time.perf_counter()
    callback = Curve()
    model.learn(total_timesteps=steps, callback=callback, progress_bar=False)
    wall = time.perf_counter() - t0
    trained = model.num_timesteps if model.num_timesteps >= steps else callback.trained
    curve[:] = [c for c in curve if c["steps"] <= trained]
    export(model, out, probe.centre, probe.scale)
    _check_export(model, out, probe)
    vec.close()
    return model, {"curve": curve, "wall_time": wall, "steps": trained, "asked": steps, "seed": seed,
                   "envs": n_envs}


def _check_export(model, path: Path, probe) -> None:
    """The exported numpy policy acts as the torch one does (float32 against float64: to 1e-4)."""
    from quadplan.env import V_MAX, MLPPolicy

    policy = MLPPolicy.load(path)
    ob, _ = probe.inner.reset(seed=TRAIN_SEEDS[0])
    for _ in range(50):
        flat = probe._flat(ob)
        torch_action = V_MAX * np.clip(model.predict(flat, deterministic=True)[0], -1.0, 1.0)
        ours = policy(ob)
        if not np.allclose(ours, torch_action, atol=1e-4):
            raise AssertionError(f"exported policy differs: {ours} vs {torch_action}")
        ob, _, te, tr, _ = probe.inner.step(ours)
        if te or tr:
            break


def evaluate(policy: Path, seeds: str, out: Path) -> list[dict]:
    """The policy (as a plug-in planner over the file) and the classical planners on the training
    families at the benchmark's seeds, through the benchmark itself."""
    from quadplan.sweeps import bench

    plugin = out / "ppo_candidate.py"
    plugin.write_text(
        "from quadplan.env import PolicyPlanner\nfrom quadplan.planners import register\n\n\n"
        "@register\nclass Candidate(PolicyPlanner):\n    name = 'ppo-candidate'\n"
        "    description = 'the policy being evaluated'\n    params = ()\n\n    def __init__(self):\n"
        f"        loaded = PolicyPlanner.load({str(policy)!r})\n"
        "        super().__init__(loaded.policy, k=loaded.k, action=loaded.action, v_max=loaded.v_max)\n")
    sweep = bench.plan_sweep(["ppo-candidate", *EVAL_PLANNERS], list(FAMILIES), seeds, plugins=(str(plugin),))
    bench.run_sweep(sweep, out / "eval", progress="none")
    return list(bench.read_episodes(out / "eval").values())


def write_doc(info: dict, records: list[dict], command: str, doc: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from quadplan.outputs.report import wilson_interval

    curve = info["curve"]
    steps = np.array([c["steps"] for c in curve])
    window = max(1, len(curve) // 40)

    def smooth(v):
        v = np.asarray(v, dtype=float)
        return np.convolve(v, np.ones(window) / window, mode="valid")

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    ret = [c["progress"] + c["time"] + c["terminal"] for c in curve]
    axes[0].plot(smooth(steps), smooth(ret), color="k")
    axes[0].set(title="episode return", xlabel="environment steps")
    axes[1].plot(smooth(steps), smooth([c["status"] == "success" for c in curve]), label="success")
    axes[1].plot(smooth(steps), smooth([c["status"] == "collision" for c in curve]), label="collision")
    axes[1].plot(smooth(steps), smooth([c["status"] in ("stuck", "timeout") for c in curve]), label="stuck/timeout")
    axes[1].set(title="how training episodes end", xlabel="environment steps", ylim=(0, 1))
    axes[1].legend()
    for key in ("progress", "time", "terminal"):
        axes[2].plot(smooth(steps), smooth([c[key] for c in curve]), label=key)
    axes[2].set(title="reward components per episode", xlabel="environment steps")
    axes[2].legend()
    fig.tight_layout()
    figure = doc.with_name("learned-curve.png")
    fig.savefig(figure, dpi=110)
    plt.close(fig)

    planners = ["ppo-candidate", *EVAL_PLANNERS]
    rows = ["| planner | " + " | ".join(FAMILIES) + " | all |", "|---|" + "---|" * (len(FAMILIES) + 1)]
    for p in planners:
        cells = []
        for fams in [[f] for f in FAMILIES] + [list(FAMILIES)]:
            recs = [r for r in records if r["planner"] == p and r["family"] in fams]
            k = sum(r["status"] == "success" for r in recs)
            lo, hi = wilson_interval(k, len(recs))
            cells.append(f"{k}/{len(recs)} [{100 * lo:.0f}, {100 * hi:.0f}]")
        rows.append(f"| {'ppo' if p == 'ppo-candidate' else p} | " + " | ".join(cells) + " |")
    standing = _standing(records)
    budget = "" if info["steps"] >= info.get("asked", info["steps"]) else (
        f" The wall-time budget (`--minutes`) stopped it before the {info['asked']:,} steps asked for; "
        f"`--steps {info['steps']}` with the same options asks for exactly the steps it trained on.")
    last = curve[-max(1, len(curve) // 10):]
    text = f"""# The learned baseline: `ppo`

Written by `benchmarks/train_ppo.py` (do not edit by hand).

**Command:** `{command}`. **Seed** {info['seed']}, **{info['steps']:,} environment steps** on
{info['envs']} sub-environments (each drawing from all of {', '.join(FAMILIES)}), **{info['wall_time'] / 60:.1f}
minutes** of wall time on this machine ({os.cpu_count()} cores), {len(curve):,} training episodes.{budget}

**Method.** PPO (stable-baselines3, `MlpPolicy`: two tanh layers of 64 for the policy, the same for the
value) on `quadplan.env`'s Gymnasium environment: the same physics, controller, take-off, gusts, terminal
statuses and record as `quadplan bench`. The observation is the k = 8 nearest obstacles (position,
velocity, half extents, surface distance, mask), the goal offset and the ego velocity, normalised by
`quadplan.env.normalisation`; the action a velocity (vx, vy) up to 2 m/s; the reward `Reward()`'s default
(progress towards the goal, a time cost, +10 on success, -10 on a collision, a divergence, the
no-progress rule or the time limit). Every {REPEAT}th reset draws a family and a new training world
FAMILY:s with s in [{TRAIN_SEEDS[0]}, 2^31), flown {REPEAT} times (the policy samples its actions): the
evaluation worlds (seeds 0-119) are never trained on. The policy's mean
network is exported to `quadplan/planners/ppo.npz` (`MLPPolicy`'s numpy format) and flown by the `ppo`
planner; no deep-learning library is needed to run it.

![training curve](learned-curve.png)

In the last tenth of training, {100 * np.mean([c['status'] == 'success' for c in last]):.0f} % of training
episodes reached the goal.

## Where it stands (the benchmark's worlds, seeds 0-19, N = 20 per family)

Successes with 95 % Wilson intervals (%), through `quadplan bench` itself:

{chr(10).join(rows)}

Read it as any row of `summary.md`: intervals that do not overlap are a clear difference; N = 20 per
family says "above 84 %" for 20/20.

{standing}
"""
    doc.write_text(text)


def _standing(records: list[dict]) -> str:
    """Where the policy wins and where it loses, family by family, in successes (written out, so that the
    doc says it whatever the numbers are)."""
    def wins(planner, family):
        return sum(r["status"] == "success" for r in records if r["planner"] == planner and r["family"] == family)

    lines = []
    for family in FAMILIES:
        ours = wins("ppo-candidate", family)
        above = [f"{p} ({wins(p, family)})" for p in EVAL_PLANNERS if wins(p, family) > ours]
        below = [f"{p} ({wins(p, family)})" for p in EVAL_PLANNERS if wins(p, family) < ours]
        lines.append(f"- `{family}`: ppo {ours} successes; it loses to {', '.join(above) or 'none'}; it beats "
                     f"{', '.join(below) or 'none'}.")
    return "**Where it wins and loses** (successes out of the same worlds):\n\n" + "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=2_000_000, help="environment steps (default 2,000,000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--envs", type=int, default=min(6, (os.cpu_count() or 2) * 3),
                    help="sub-environments (processes), each flying every training family")
    ap.add_argument("--out", type=Path, default=SHIPPED, help=f"the policy file (default {SHIPPED})")
    ap.add_argument("--doc", default=str(DOC), help="the markdown to write ('' for none)")
    ap.add_argument("--minutes", type=float, help="a wall-time budget: stop at the first step after it, "
                    "keeping the policy of the last update (default: none)")
    ap.add_argument("--eval-seeds", default="0-19")
    ap.add_argument("--no-eval", action="store_true", help="train and export only")
    args = ap.parse_args(argv)
    command = "python benchmarks/train_ppo.py " + " ".join(argv if argv is not None else sys.argv[1:])
    _, info = train(args.steps, args.seed, args.envs, args.out, args.minutes)
    print(json.dumps({k: v for k, v in info.items() if k != "curve"}), f"episodes={len(info['curve'])}")
    # The whole curve beside the policy at once: an evaluation that fails later loses no training.
    args.out.with_name(args.out.stem + ".curve.json").write_text(json.dumps(info))
    if args.no_eval:
        return 0
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        records = evaluate(args.out, args.eval_seeds, Path(tmp))
    for p in ("ppo-candidate", *EVAL_PLANNERS):
        recs = [r for r in records if r["planner"] == p]
        print(p, sum(r["status"] == "success" for r in recs), "/", len(recs))
    if args.doc:
        write_doc(info, records, command.strip(), Path(args.doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
