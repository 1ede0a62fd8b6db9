"""Train the `ppo` baseline: imitation of `vo` (DAgger), then PPO (stable-baselines3, an MLP), on the
generated families, exported as the numpy policy file the `ppo` planner flies; then evaluate it against
the classical planners on the benchmark's own seeds and write docs/learned-baseline.md with its curve.

    pip install torch==2.13.0            # PyTorch's CPU build first (else pip fetches a CUDA build)
    pip install -e '.[train]'            # stable-baselines3
    python benchmarks/train_ppo.py --envs 2 --imitate-minutes 15 --minutes 30     # the shipped policy
    python benchmarks/train_ppo.py --envs 2 --imitate-minutes 10 --minutes 30 --out my.npz --doc ''   # a variant
    python benchmarks/train_ppo.py --steps 5000 --out /tmp/p.npz --no-eval --doc ''   # a smoke run

Method. Each of `--envs` sub-environments (processes) flies all the training families: every REPEAT-th
reset draws a family and a fresh world and trial FAMILY:s with s from TRAIN_SEEDS, disjoint from the
seeds the benchmark evaluates (0-119), so the evaluation worlds are never seen in training; the resets
between fly that world again (the policy samples its actions, so each of them is another flight). The
observation is `quadplan.env.encode`'s with its guide (the k = 8 nearest obstacles, the goal, the ego
velocity and the velocity along a global route round the static obstacles), the keys KEYS flattened, in
the goal frame, normalised by `quadplan.env.normalisation` (the obstacles' offsets and distances by NEAR);
the action is (vx, vy) = v_max * a for a in [-1, 1]^2 in that frame; the reward is `quadplan.env.Reward()`'s
default. The policy's mean network is exported with its action head as an `MLPPolicy` (.npz), whose
deterministic action is the network's mean clipped to [-1, 1], as SB3's `predict(deterministic=True)`
gives it.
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

from quadplan.planners.policy import GUIDE_MARGIN, GUIDE_REPLAN  # noqa: E402 - after the path is set

FAMILIES = ("sparse", "dense", "crossing")
TRAIN_SEEDS = (1000, 2**31 - 1)        # evaluation uses 0-119
KEYS = ("goal_relative", "velocity", "obstacle_position", "obstacle_velocity", "obstacle_size",
        "obstacle_distance", "obstacle_mask", "guide")
K = 8
SHIPPED = ROOT / "quadplan" / "planners" / "ppo.npz"
DOC = ROOT / "docs" / "learned-baseline.md"
EVAL_PLANNERS = ("straight", "apf", "fcdapf", "vo", "astar")
CHECKPOINT = 50_000   # steps between progress notes (beside --out, .progress.json)
# The policy shipped is the one that did best on VALIDATION (worlds neither trained on nor evaluated),
# flown deterministically after the imitation and every VALIDATE_EVERY steps of PPO: PPO's updates can
# lower the mean action's success while the sampled one's rises (measured: 31 of 45 after imitation, 32
# after 500,000 steps of PPO, 20 after 750,000).
VALIDATION = tuple((family, seed) for family in FAMILIES for seed in range(500, 515))
VALIDATE_EVERY = 100_000
# Episodes flown on each drawn world: composing and compiling a new world's MuJoCo model costs about ten
# times the reset of one already built (cached), as much as a whole short episode.
REPEAT = 4
FRAME = "goal"      # the network sees and acts in the frame whose +x points at the goal (MLPPolicy)
NEAR = 2.0          # m, the scale of the obstacles' offsets and distances at the network's input
GAMMA = 0.99
TEACHER = "vo"      # the classical planner imitated before PPO (--imitate-minutes)
# Replanned from where the quad is at every tick, so that its command is a function of the state the
# policy is in (the state DAgger labels), not of a path planned from where the teacher would have been;
# with twice vo's clearances (0.3 m to the map, 0.15 m on the look-ahead), so that a policy that flies
# its commands a little off still clears what the teacher clears.
# Its route is then the observation's guide (quadplan.planners.policy.Guide, the same margin and replanning):
# what the policy must learn from the teacher is the way it leaves that route for what moves.
TEACHER_PARAMS = {"replan_distance": GUIDE_REPLAN, "margin": GUIDE_MARGIN, "static_margin": 0.15}
ROUND_WORLDS = 48   # episodes per imitation round
# The teacher's share of the ticks, round by round (DAgger's beta), then 0: the policy flies, the
# teacher labels what it would have done.
BETAS = (1.0, 0.5, 0.25, 0.1)
# PPO after imitation, in small steps: at a learning rate of 1e-4, a KL stop of 0.03 and exploration of 0.4 m/s
# it lowered the imitation's validation successes from 41/45 to 31/45 within 100,000 steps; at these (the
# shipped run) from 42/45 to 41/45 after 100,000 and 27-28/45 after 500,000. Either way it learns to fly
# faster (the time cost per episode falls) and collides more; the selection keeps the imitation then.
FINE_LR = 1e-5
FINE_KL = 0.01
LOG_STD = -2.3      # PPO's exploration after imitation: std 0.1 of the action's range (0.2 m/s)
NET = (128, 128)    # the imitating policy's and its critic's hidden layers (tanh)
FIT_BATCHES = 1500  # gradient steps of the supervised fit after each round (batches of 512)


def make_training_env(families, seed: int, index: int = 0, n_envs: int = 1):
    """A Gymnasium env for PPO: flat, normalised observation; action in [-1, 1]^2. Every REPEAT-th reset
    draws a new training world and trial (a family of `families`, then a seed of TRAIN_SEEDS, from a
    Generator seeded by `seed`); the resets between fly the same one again. `index` of `n_envs`: its share
    of an imitation round (`teach`)."""
    import gymnasium
    from gymnasium import spaces

    from quadplan.env import V_MAX, GymPlanningEnv, normalisation
    from quadplan.planners.policy import goal_angle, policy_input, turn

    families = (families,) if isinstance(families, str) else tuple(families)

    class TrainingEnv(gymnasium.Env):
        metadata = {"render_modes": []}

        def __init__(self):
            self.inners = {f: GymPlanningEnv(f, seed=TRAIN_SEEDS[0], k=K, guide="guide" in KEYS) for f in families}
            self.family = families[0]
            self.inner = self.inners[self.family]
            # Every family has the same arena, time limit and v_max, hence the same normalisation; the
            # obstacles' offsets and distances by NEAR rather than the arena's diagonal, so that the
            # difference between a pillar 0.3 m and 1 m away is of order one at the network's input.
            scale = normalisation(self.inner)
            for key in ("obstacle_position", "obstacle_distance"):
                scale[key] = (scale[key][0], np.full_like(scale[key][1], NEAR))
            self.centre = np.concatenate([np.ravel(scale[k][0]) for k in KEYS])
            self.scale = np.concatenate([np.ravel(scale[k][1]) for k in KEYS])
            self.observation_space = spaces.Box(-np.inf, np.inf, self.centre.shape, np.float32)
            self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
            self.rng = np.random.default_rng(seed)
            self.index, self.n_envs = index, n_envs
            self.resets = 0
            self.world_seed = TRAIN_SEEDS[0]
            self._terms: dict[str, float] = {}

        def _flat(self, ob):
            return policy_input(ob, KEYS, self.centre, self.scale, FRAME).astype(np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            if seed is not None:
                self.rng = np.random.default_rng(seed)
                self.resets = 0
            if self.resets % REPEAT == 0:
                self.family = families[int(self.rng.integers(len(families)))]
                self.world_seed = int(self.rng.integers(*TRAIN_SEEDS))
            self.resets += 1
            return self._fly(self.family, self.world_seed)

        def _fly(self, family, world_seed):
            self.family, self.world_seed = family, world_seed
            self.inner = self.inners[family]
            ob, info = self.inner.reset(seed=world_seed)
            self.ob = ob              # the last observation as the policy file's network reads it
            self._terms = {"progress": 0.0, "time": 0.0, "terminal": 0.0}
            return self._flat(ob), info

        def step(self, action):
            """`action` in [-1, 1]^2, in FRAME: the velocity flown is v_max times it, in the world frame."""
            a = V_MAX * np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
            return self._step_world(turn(a, goal_angle(self.ob)) if FRAME == "goal" else a)

        def _step_world(self, velocity):
            ob, reward, terminated, truncated, info = self.inner.step(velocity)
            self.ob = ob
            for key, v in info["reward"].items():
                self._terms[key] += v
            if terminated or truncated:
                info = dict(info, summary={"family": self.family, "status": info["status"], **self._terms})
            return self._flat(ob), reward, terminated, truncated, info

        def teach(self, worlds, policy_file, beta: float, round_seed: int):
            """This env's share of an imitation round (DAgger): each of `worlds[index::n_envs]` (family,
            seed) flown once, at every tick by the teacher with probability `beta`, else by the policy
            in `policy_file` (none: the teacher only), the teacher's velocity command recorded as the
            label of every tick's observation. Returns per episode the observations, the labels (as
            actions in [-1, 1]^2), the discounted returns from each tick and the curve's summary."""
            from quadplan.env import MLPPolicy
            from quadplan.planners import PlannerStuck, make_planner

            policy = MLPPolicy.load(policy_file) if policy_file and beta < 1.0 else None
            rng = np.random.default_rng([round_seed, self.index])
            out = []
            for family, world_seed in worlds[self.index::self.n_envs]:
                x, _ = self._fly(family, world_seed)
                env = self.inner.env
                teacher = make_planner(TEACHER, **TEACHER_PARAMS)
                teacher.seed(world_seed)
                teacher.reset(env.start_observation)
                xs, ys, rewards = [], [], []
                while True:
                    try:
                        label = np.asarray(teacher.plan(env.observation).velocity[:2], dtype=np.float64)
                    except PlannerStuck:
                        label = np.zeros(2)
                    xs.append(x)
                    framed = turn(label, -goal_angle(self.ob)) if FRAME == "goal" else label
                    ys.append(np.clip(framed / V_MAX, -1.0, 1.0))
                    own = policy is not None and rng.random() >= beta
                    x, reward, terminated, truncated, info = self._step_world(policy(self.ob) if own else label)
                    rewards.append(reward)
                    if terminated or truncated:
                        break
                returns = np.zeros(len(rewards))
                acc = 0.0
                for i in range(len(rewards) - 1, -1, -1):
                    acc = rewards[i] + GAMMA * acc
                    returns[i] = acc
                out.append({"x": np.array(xs, np.float32), "y": np.array(ys, np.float32),
                            "returns": returns.astype(np.float32), "summary": info["summary"]})
            return out

    return TrainingEnv()


def _env_factory(families, seed: int, index: int, n_envs: int):
    def make():
        from stable_baselines3.common.monitor import Monitor

        return Monitor(make_training_env(families, seed, index, n_envs))
    return make


def imitate(model, vec, minutes: float, seed: int, policy_file: Path, centre, scale, curve: list) -> dict:
    """DAgger from TEACHER for `minutes` of wall time, in rounds of ROUND_WORLDS fresh training worlds
    flown by the sub-environments: the teacher flies a share BETAS[round] of the ticks (then none), the
    policy the rest, and every tick is labelled with the teacher's command; after each round the
    policy's mean network is fitted to all the labels so far, and its value network to the returns seen
    (so PPO starts from a critic of this policy, not a random one). Appends each episode to `curve`."""
    rng = np.random.default_rng(seed)
    xs, ys, gs = [], [], []
    steps = rounds = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 60.0 * minutes:
        beta = BETAS[rounds] if rounds < len(BETAS) else 0.0
        worlds = [(FAMILIES[int(rng.integers(len(FAMILIES)))], int(rng.integers(*TRAIN_SEEDS)))
                  for _ in range(ROUND_WORLDS)]
        shares = vec.env_method("teach", worlds, str(policy_file) if rounds else None, beta, seed * 1000 + rounds)
        for share in shares:
            for ep in share:
                xs.append(ep["x"])
                ys.append(ep["y"])
                gs.append(ep["returns"])
                steps += len(ep["x"])
                curve.append({"steps": steps, "phase": "imitation", "beta": beta, **ep["summary"]})
        loss = _fit(model, np.concatenate(xs), np.concatenate(ys), np.concatenate(gs), seed + rounds)
        export(model, policy_file, centre, scale)
        rounds += 1
        recent = [c["status"] == "success" for c in curve[-ROUND_WORLDS:]]
        print(f"imitation round {rounds} (beta {beta}): {steps} steps, {len(np.concatenate(ys))} labels, "
              f"success {np.mean(recent):.2f}, loss {loss:.4f}, {time.perf_counter() - t0:.0f} s", flush=True)
    return {"rounds": rounds, "steps": steps, "wall_time": time.perf_counter() - t0, "teacher": TEACHER}


def _fit(model, x, y, returns, seed: int) -> float:
    """Supervised steps on the SB3 policy: its mean action to the labels, its value to the returns."""
    import torch

    pol = model.policy
    gen = torch.Generator().manual_seed(seed)
    x, y, g = torch.as_tensor(x), torch.as_tensor(y), torch.as_tensor(returns)[:, None]
    opt = torch.optim.Adam(pol.parameters(), lr=1e-3)
    for _ in range(FIT_BATCHES):
        idx = torch.randint(len(x), (512,), generator=gen)
        latent_pi, latent_vf = pol.mlp_extractor(x[idx])
        action_loss = ((pol.action_net(latent_pi) - y[idx]) ** 2).mean()
        loss = action_loss + 0.1 * ((pol.value_net(latent_vf) - g[idx]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return action_loss.item()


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
              v_max=V_MAX, frame=FRAME).save(path)


def validate(policy_file: Path, worlds=VALIDATION) -> int:
    """Successes of the policy file's deterministic action on `worlds` ((family, seed): episode seed = seed,
    as bench flies them)."""
    from quadplan.env import PolicyPlanner
    from quadplan.flight.sim import run_episode
    from quadplan.worlds.scenario import load_scenario

    return sum(run_episode(load_scenario(f"{family}:{s}"), PolicyPlanner.load(policy_file), seed=s).record["status"]
               == "success" for family, s in worlds)


def train(steps: int, seed: int, n_envs: int, out: Path, minutes: float | None = None, imitate_minutes: float = 0.0,
          validate_every: int = VALIDATE_EVERY, validation=VALIDATION):
    """`imitate_minutes` of DAgger from TEACHER (`imitate`; 0: none), then PPO for `steps` environment
    steps, or fewer when `minutes` of wall time (the whole run's) run out first (then the rollout under
    way is dropped: the policy is the one after the last update, so `--steps` equal to the steps it
    trained on reproduces it); the policy is exported to `out`, also every CHECKPOINT steps on the way.
    The model returned and exported is the one that did best on `validation` (`validate`: after the
    imitation, every `validate_every` steps of PPO and at the end; ties go to the later). Returns the SB3
    model and the run's facts (its training curve: one entry per finished episode, the imitation rounds'
    first; wall time, the PPO steps trained on, seed, envs, the imitation's facts, the validations and the
    one selected)."""
    import copy

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    torch.set_num_threads(1)
    factories = [_env_factory(FAMILIES, seed * 1000 + i, i, n_envs) for i in range(n_envs)]
    vec = SubprocVecEnv(factories, start_method="spawn") if n_envs > 1 else DummyVecEnv(factories)
    curve: list[dict] = []

    probe = make_training_env(FAMILIES[0], 0)
    progress = out.with_name(out.stem + ".progress.json")
    offset = 0        # the imitation's steps: the curve counts every environment step

    class Curve(BaseCallback):
        """Collects every finished training episode; every `CHECKPOINT` steps writes the curve so far."""

        def __init__(self):
            super().__init__()
            self.next_dump = CHECKPOINT
            self.next_check = validate_every
            self.trained = 0          # steps of the rollouts the policy has been updated on

        def _on_rollout_start(self) -> None:
            self.trained = self.num_timesteps       # the policy has just been updated on these steps
            if self.num_timesteps >= self.next_check:
                self.next_check += validate_every
                check(self.num_timesteps)

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "summary" in info:
                    curve.append({"steps": offset + int(self.num_timesteps), "phase": "ppo", **info["summary"]})
            if self.num_timesteps >= self.next_dump:
                self.next_dump += CHECKPOINT
                recent = curve[-200:]
                progress.write_text(json.dumps({"steps": self.num_timesteps, "wall": time.perf_counter() - t0,
                                                "success": float(np.mean([c["status"] == "success" for c in recent]))
                                                if recent else None, "episodes": len(curve)}))
                export(model, out, probe.centre, probe.scale)
            return minutes is None or time.perf_counter() - t0 < 60.0 * minutes

    if imitate_minutes > 0:
        # Fine-tuning a policy that already flies: small steps, clipped tightly, stopped early when the
        # policy moves too far, and exploration noise of about 0.2 m/s.
        model = PPO("MlpPolicy", vec, seed=seed, n_steps=512, batch_size=256, n_epochs=5, learning_rate=FINE_LR,
                    policy_kwargs={"net_arch": {"pi": list(NET), "vf": list(NET)}},
                    clip_range=0.1, target_kl=FINE_KL, gamma=GAMMA, gae_lambda=0.95, ent_coef=0.0, device="cpu",
                    verbose=0)
    else:
        model = PPO("MlpPolicy", vec, seed=seed, n_steps=512, batch_size=256, n_epochs=10,
                    learning_rate=3e-4, gamma=GAMMA, gae_lambda=0.95, ent_coef=0.0, device="cpu", verbose=0)
    validations: list[dict] = []
    best: dict = {}
    candidate = out.with_name(out.stem + ".candidate.npz")

    def check(ppo_steps: int) -> None:
        """Validate the policy as it is now; keep its weights if it does at least as well as the best."""
        export(model, candidate, probe.centre, probe.scale)
        k = validate(candidate, validation)
        validations.append({"ppo_steps": int(ppo_steps), "successes": k, "worlds": len(validation)})
        print(f"validation after {ppo_steps} PPO steps: {k}/{len(validation)}", flush=True)
        if not best or k >= best["successes"]:
            best.update(validations[-1], state=copy.deepcopy(model.policy.state_dict()))

    t0 = time.perf_counter()
    imitation = None
    if imitate_minutes > 0:
        imitation = imitate(model, vec, imitate_minutes, seed, out.with_name(out.stem + ".imitation.npz"),
                            probe.centre, probe.scale, curve)
        offset = imitation["steps"]
        with torch.no_grad():
            model.policy.log_std.fill_(LOG_STD)
        check(0)
    callback = Curve()
    model.learn(total_timesteps=steps, callback=callback, progress_bar=False)
    trained = model.num_timesteps if model.num_timesteps >= steps else callback.trained
    check(trained)
    wall = time.perf_counter() - t0
    curve[:] = [c for c in curve if c["steps"] <= offset + trained]
    model.policy.load_state_dict(best.pop("state"))
    export(model, out, probe.centre, probe.scale)
    _check_export(model, out, probe)
    candidate.unlink(missing_ok=True)
    vec.close()
    return model, {"curve": curve, "wall_time": wall, "steps": trained, "asked": steps, "seed": seed,
                   "envs": n_envs, "imitation": imitation, "validations": validations, "selected": best}


def _check_export(model, path: Path, probe) -> None:
    """The exported numpy policy acts as the torch one does (float32 against float64: to 1e-4)."""
    from quadplan.env import V_MAX, MLPPolicy
    from quadplan.planners.policy import goal_angle, turn

    policy = MLPPolicy.load(path)
    ob, _ = probe.inner.reset(seed=TRAIN_SEEDS[0])
    for _ in range(50):
        flat = probe._flat(ob)
        torch_action = V_MAX * np.clip(model.predict(flat, deterministic=True)[0], -1.0, 1.0)
        if FRAME == "goal":
            torch_action = turn(torch_action, goal_angle(ob))
        ours = policy(ob)
        if not np.allclose(ours, torch_action, atol=1e-4):
            raise AssertionError(f"exported policy differs: {ours} vs {torch_action}")
        ob, _, te, tr, _ = probe.inner.step(ours)
        if te or tr:
            break


PLUGIN = '''"""A quadplan plug-in: the policy in {file} (trained by benchmarks/train_ppo.py) as the planner
{name!r}:

    quadplan bench --plugin {plugin} --planners {name},ppo,apf --scenarios sparse,dense,crossing --seeds 0-19
"""

from pathlib import Path

from quadplan.env import MLPPolicy, PolicyPlanner
from quadplan.planners import register

POLICY = Path(__file__).with_name({file!r})


@register
class TrainedPolicy(PolicyPlanner):
    name = {name!r}
    description = "a policy trained by benchmarks/train_ppo.py ({file})"
    params = ()

    def __init__(self):
        policy = MLPPolicy.load(POLICY)
        super().__init__(policy, **policy.options)
'''


def write_plugin(policy: Path, name: str | None = None) -> Path:
    """Beside the policy file, a plug-in (STEM_plugin.py) that enters it in a sweep as the planner `name`
    (default: the file's stem, e.g. my-policy for my_policy.npz); returns the plug-in's path."""
    name = name or policy.stem.lower().replace("_", "-")
    plugin = policy.with_name(f"{policy.stem}_plugin.py")
    plugin.write_text(PLUGIN.format(file=policy.name, name=name, plugin=plugin.name))
    return plugin


def evaluate(policies: dict[str, Path], seeds: str, out: Path) -> list[dict]:
    """The policies (planner name -> file, each entered by its `write_plugin` plug-in) and the classical
    planners on the training families at the benchmark's seeds, through the benchmark itself."""
    import shutil

    from quadplan.sweeps import bench

    plugins = []
    for name, path in policies.items():
        copy = out / f"{name.replace('-', '_')}.npz"
        shutil.copyfile(path, copy)
        plugins.append(str(write_plugin(copy, name)))
    sweep = bench.plan_sweep([*policies, *EVAL_PLANNERS], list(FAMILIES), seeds, plugins=tuple(plugins))
    bench.run_sweep(sweep, out / "eval", progress="bar")
    return list(bench.read_episodes(out / "eval").values())


SHOWN = {"ppo-candidate": "ppo", "imitation-only": "ppo before PPO (its imitation alone)"}


def write_doc(info: dict, records: list[dict], command: str, doc: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from quadplan.env import V_MAX
    from quadplan.outputs.report import wilson_interval

    curve = info["curve"]
    steps = np.array([c["steps"] for c in curve])
    window = max(1, len(curve) // 60)
    imitation = info.get("imitation")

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
    axes[1].legend(loc="upper right", fontsize=8)
    for key in ("progress", "time", "terminal"):
        axes[2].plot(smooth(steps), smooth([c[key] for c in curve]), label=key)
    axes[2].set(title="reward components per episode", xlabel="environment steps")
    axes[2].legend(fontsize=8)
    for ax in axes:
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1e6:g}"))
        ax.set_xlabel("environment steps (millions)")
        if imitation:
            ax.axvline(imitation["steps"], color="grey", ls="--", lw=1)
            ax.text(imitation["steps"], 0.02, " PPO from here", transform=ax.get_xaxis_transform(), fontsize=8,
                    color="grey")
    fig.tight_layout()
    figure = doc.with_name("learned-curve.png")
    fig.savefig(figure, dpi=110)
    plt.close(fig)

    candidates = [p for p in SHOWN if any(r["planner"] == p for r in records)]
    planners = [*candidates, *EVAL_PLANNERS]
    n = min(sum(r["planner"] == p and r["family"] == f for r in records) for p in planners for f in FAMILIES)

    def table(status):
        rows = ["| planner | " + " | ".join(FAMILIES) + " | all |", "|---|" + "---|" * (len(FAMILIES) + 1)]
        for p in planners:
            cells = []
            for fams in [[f] for f in FAMILIES] + [list(FAMILIES)]:
                recs = [r for r in records if r["planner"] == p and r["family"] in fams]
                k = sum(r["status"] == status for r in recs)
                lo, hi = wilson_interval(k, len(recs))
                cells.append(f"{k}/{len(recs)} [{100 * lo:.0f}, {100 * hi:.0f}]")
            rows.append(f"| {SHOWN.get(p, p)} | " + " | ".join(cells) + " |")
        return "\n".join(rows)

    standing = _standing(records)
    budget = "" if info["steps"] >= info.get("asked", info["steps"]) else (
        f" The wall-time budget (`--minutes`) stopped PPO after {info['steps']:,} of the {info['asked']:,} steps "
        f"asked for; `--steps {info['steps']}` with the same options asks for exactly the steps it trained on.")
    ppo_curve = [c for c in curve if c.get("phase", "ppo") == "ppo"]
    last = ppo_curve[-max(1, len(ppo_curve) // 10):]
    lo20 = 100 * wilson_interval(n, n)[0]
    if imitation:
        start = f"""
1. **Imitation (DAgger).** For {imitation['wall_time'] / 60:.0f} minutes ({imitation['steps']:,} environment steps,
   {imitation['rounds']} rounds of {ROUND_WORLDS} fresh training worlds), the classical planner `{imitation['teacher']}`
   (replanned at every tick, with twice its default clearances: `{TEACHER_PARAMS}`) labels every tick with the
   velocity it would command. In the first rounds it also flies a share of the ticks ({', '.join(map(str, BETAS))}),
   then none: the policy flies and the teacher says what it should have done, so the labels cover the states the
   policy itself gets into (Ross, Gordon & Bagnell, 2011). After each round the policy's mean network is fitted
   to every label so far ({FIT_BATCHES} batches of 512, mean squared error) and its value network to the
   returns seen.
2. **PPO** then trains that policy on the reward alone, for the rest of the budget: {info['steps']:,} steps,
   learning rate {FINE_LR:g}, clip 0.1, early stop at a KL divergence of {FINE_KL:g}, exploration noise of
   {V_MAX * np.exp(LOG_STD):.1f} m/s (log-std {LOG_STD}).
"""
    if info.get("validations"):
        sel = info["selected"]
        history = ", ".join(f"{v['successes']} after {v['ppo_steps']:,}" for v in info["validations"])
        start += f"""
**Selection.** The policy shipped is the one that did best, flying its mean action, on {sel['worlds']}
validation worlds (FAMILY:500-514 of each family: neither trained on nor evaluated below), checked after the
imitation and every {VALIDATE_EVERY:,} steps of PPO: successes {history} PPO steps. Selected: the policy after
**{sel['ppo_steps']:,} PPO steps** ({sel['successes']}/{sel['worlds']}).
"""
    else:
        start = f"""
PPO from a random policy: {info['steps']:,} steps.
"""
    text = f"""# The learned baseline: `ppo`

Written by `benchmarks/train_ppo.py` (do not edit by hand).

**Command:** `{command}`. **Seed** {info['seed']}, {info['envs']} sub-environments (processes, each drawing
from all of {', '.join(FAMILIES)}), **{info['wall_time'] / 60:.1f} minutes** of wall time on this machine
({os.cpu_count()} cores), {len(curve):,} training episodes.{budget}

**Method.** An MLP policy (stable-baselines3's `MlpPolicy`, two tanh layers of {NET[0]} for the policy and
the same for the value) on `quadplan.env`'s Gymnasium environment: the same physics, controller, take-off,
gusts, terminal statuses and record as `quadplan bench`. The observation is the k = {K} nearest obstacles
(offset, velocity, half extents, surface distance, mask), the goal offset, the ego velocity and the
**guide** (the env's `guide=True`: the velocity along the shortest Theta* route to the goal round the static
obstacles seen so far, replanned from where the quad is at every tick; the route `vo` follows), in the goal
frame (+x towards the goal: `MLPPolicy`'s `frame = "goal"`), normalised by `quadplan.env.normalisation`
except the obstacles' offsets and distances, by {NEAR} m; the action a velocity up to {V_MAX:.0f} m/s in that
frame. The guide takes the way through the field out of what is learned (eight obstacles cannot show it;
without it, a policy trained the same way reached 7 of 40 dense worlds, apf 8), as learned flight in
clutter is usually set up (Loquercio et al. 2021 feed their network a reference trajectory from a global
planner): what the network learns is when and how to leave the route for what moves and what is near.
The reward is
`Reward()`'s default (progress towards the goal, a time cost, +10 on success, -10 on a collision, a
divergence, the no-progress rule or the time limit). Training worlds are FAMILY:s with s in
[{TRAIN_SEEDS[0]}, 2^31), drawn from the seed: the evaluation worlds (seeds 0-119) are never trained on.
{start}
The policy's mean network is exported to `quadplan/planners/ppo.npz` (`MLPPolicy`'s numpy format) and
flown by the `ppo` planner; no deep-learning library is needed to run it.

![training curve](learned-curve.png)

In the last tenth of PPO, {100 * np.mean([c['status'] == 'success' for c in last]) if last else 0:.0f} % of
training episodes (actions sampled, not the mean) reached the goal.

## Where it stands (the benchmark's worlds, N = {n} per family)

Successes, with 95 % Wilson intervals (%), through `quadplan bench` itself:

{table("success")}

Collisions:

{table("collision")}

Read it as any row of `summary.md`: intervals that do not overlap are a clear difference; N = {n} per
family says "above {lo20:.0f} %" for {n}/{n}.

{standing}

## Your own variant

    pip install torch==2.13.0 && pip install -e '.[train]'
    python benchmarks/train_ppo.py --envs 2 --imitate-minutes 10 --minutes 30 --out my_policy.npz --doc ''
    quadplan bench --plugin my_policy_plugin.py --planners my-policy,ppo,apf --scenarios sparse,dense,crossing

The script writes the policy and, beside it, a plug-in (`my_policy_plugin.py`) that enters it as the planner
`my-policy`; `--imitate-minutes 0` trains with PPO alone.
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
    ap.add_argument("--imitate-minutes", type=float, default=0.0,
                    help=f"minutes of DAgger from the {TEACHER} planner before PPO, within --minutes (default 0: "
                    "PPO from scratch)")
    ap.add_argument("--eval-seeds", default="0-39", help="the benchmark seeds of the evaluation (default 0-39)")
    ap.add_argument("--no-eval", action="store_true", help="train and export only")
    ap.add_argument("--evaluate-only", action="store_true",
                    help="no training: evaluate the policy at --out (and its imitation start) from its saved curve")
    args = ap.parse_args(argv)
    command = "python benchmarks/train_ppo.py " + " ".join(argv if argv is not None else sys.argv[1:])
    curve_file = args.out.with_name(args.out.stem + ".curve.json")
    if args.evaluate_only:
        info = json.loads(curve_file.read_text())
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        _, info = train(args.steps, args.seed, args.envs, args.out, args.minutes, args.imitate_minutes)
        info["command"] = command.strip()
        print(json.dumps({k: v for k, v in info.items() if k != "curve"}), f"episodes={len(info['curve'])}")
        # The whole curve beside the policy at once: an evaluation that fails later loses no training.
        curve_file.write_text(json.dumps(info))
        if args.out.resolve() != SHIPPED.resolve():
            print("entered in a sweep by", write_plugin(args.out))
    if args.no_eval:
        return 0
    import tempfile

    policies = {"ppo-candidate": args.out}
    start = args.out.with_name(args.out.stem + ".imitation.npz")
    if info.get("imitation") and start.exists():
        policies["imitation-only"] = start
    with tempfile.TemporaryDirectory() as tmp:
        records = evaluate(policies, args.eval_seeds, Path(tmp))
    for p in (*policies, *EVAL_PLANNERS):
        recs = [r for r in records if r["planner"] == p]
        print(p, sum(r["status"] == "success" for r in recs), "/", len(recs))
    if args.doc:
        write_doc(info, records, info.get("command", command.strip()), Path(args.doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
