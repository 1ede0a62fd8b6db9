"""Reinforcement-learning environments on the benchmark's own episode loop, and policies as planners.

`PlanningEnv` is a `dm_env.Environment` and `GymPlanningEnv` the same as a `gymnasium.Env`: one
step is one planner tick of the very episode `quadplan.flight.sim.run_episode` flies (an `EpisodeRun`): same
physics, controller, take-off climb, gusts from the seed, terminal statuses and record (SPEC §4).
`PolicyPlanner` runs a policy (any callable `observation dict -> action`) as a `Planner`, with the
same encoding and action semantics, so a policy trained here enters a sweep like any planner.

    env = PlanningEnv("paper-dynamic", seed=0)
    ts = env.reset()                         # the take-off climb, then the first tick (StepType.FIRST)
    while not ts.last():
        ts = env.step(policy(ts.observation))
    record = env.record()                    # the episode record, as `quadplan run --json` prints it

Options (keywords of both environments; `PolicyPlanner` takes `k`, `action`, `v_max` and `guide`):

    k          8           obstacles in the observation (the nearest, padded and masked)
    action     "velocity"  or "heading" (see Action)
    v_max      2.0         m/s (`V_MAX`, the controller's velocity limit): bound of the action
    name       "policy"    the record's `planner`
    reward     Reward()    the reward's weights (see Reward)
    config     None        a `quadplan.flight.sim.EpisodeConfig` (planner rate, stuck window, gusts...)
    compiled   None        as `EpisodeRun`: the compiled physics segment when built
    condition  None        a condition (`quadplan conditions`): limited or noisy sensing, wind, a weak
                           rotor; the observation is what the planner would see under it (default oracle)
    guide      False       add the key `guide`: a global route's velocity (below)

Seeds: the episode seed (the gusts) is `env.seed`, the constructor's `seed` (default: N for a
`FAMILY:N` world, the trial `quadplan bench` flies there, else 0). `reset()` replays it: every episode
of an environment is the same trial unless you set `env.seed = n` before `reset()`. A bare family name
(`PlanningEnv("crossing")`) flies the world FAMILY:seed at every reset, as bench does.
`GymPlanningEnv.reset(seed=n)` sets `env.seed = n` (and seeds Gymnasium's `np_random`, which
nothing here draws from); `reset()` with no seed keeps the last one.

Observation: a dict of float64 arrays (`encode`, shared with `PolicyPlanner`), world frame, m, m/s, rad:

    position           (3,)    ego position
    velocity           (3,)    ego velocity
    yaw                (1,)    ego yaw, [-pi, pi]
    time               (1,)    s of sim time (the time limit is the scenario's)
    goal               (2,)    goal position
    goal_relative      (2,)    goal - ego (x, y)
    goal_relative_z    (1,)    the goal's altitude - ego z (a 2-D goal's altitude is the flight altitude)
    obstacle_position  (k, 2)  obstacle footprint centre - ego (x, y)
    obstacle_velocity  (k, 2)  the obstacle's own velocity (subtract `velocity[:2]` for the relative one)
    obstacle_size      (k, 2)  half extents of the footprint's world-axis bounding box: (r, r) for a
                               cylinder of radius r; a box's rotated rectangle's extents
    obstacle_distance  (k,)    signed distance from the ego centre to the footprint's surface (the quad's
                               own radius not subtracted: 0.27 m, `quadplan.flight.airframe.QUAD_RADIUS`)
    obstacle_mask      (k,)    1 for an obstacle, 0 for a padding row (all its values 0)
    obstacle_vertical  (k, 2)  the obstacle's vertical extent: its bottom - ego z and its top - ego z (a
                               pillar standing on the floor of a 2-D world: (-z, height - z))
    obstacle_vz        (k,)    the obstacle's vertical velocity (a thrown ball's; 0 for the others)

With `guide=True` (`Guide`):

    guide              (2,)    m/s: the velocity along the shortest any-angle (Theta*) route to the goal
                               round the static obstacles seen so far, inflated by the quad's radius +
                               0.3 m, replanned from where the quad is at every tick, at the planners'
                               cruise speed (1 m/s, slower near the goal); (0, 0) if there is no route.
                               It is `vo`'s preferred velocity: the way through, which eight obstacles
                               cannot show; avoiding what moves is left to the policy

Rows are the k obstacles nearest by `obstacle_distance`, nearest first (ties by scenario order),
static and moving alike; fewer than k obstacles leave padding rows at the end. The actions are
horizontal, so the policy is a 2-D planner (SPEC §7): in a 3-D world it observes the obstacles that
cross its altitude band (`quadplan.planners.base.planar_view`: a ball as the disc it cuts there), with
their true vertical extent, as `PolicyPlanner` does in a sweep.

Action: `action_spec()`, clipped to its bounds (a non-finite action raises ValueError):

    "velocity"  (vx, vy) in [-v_max, v_max]^2, m/s; a norm above v_max is scaled down to v_max
    "heading"   (heading, speed): heading in [-pi, pi] rad (0 = +x, counter-clockwise), speed in
                [0, v_max] m/s

The controller holds the altitude and the start heading; the action is its horizontal velocity target
until the next tick (20 Hz by default).

Reward per step (`Reward`, weights as options), d = horizontal distance to the goal:

    progress * (d_before - d_after)     progress towards the goal over the tick (1 per m)
    - time_cost                         every step (0.01)
    + success                           on reaching the goal (10)
    - collision, - diverged             on a collision, or when the episode diverged (10 each)
    - stuck, - timeout                  when the no-progress rule or the time limit ends it (10 each)
    - error                             when the loop recorded an internal failure (0)

The components of the last step are `env.reward_terms` (and the Gymnasium info's `reward`): progress,
time and terminal, so training curves can show them apart.

Episode ends (the record's `status`, also `env.status` and the Gymnasium `info["status"]`):

    success              termination, discount 0
    collision, diverged  termination, discount 0
    timeout              truncation, discount 1 (the time limit is not part of the task's state)
    stuck                truncation, discount 1 (the benchmark's no-progress rule: less than 0.5 m in
                         10 s of cruise by default; bootstrapping from the last state is right)
    error                truncation, discount 1 (the loop recorded an internal failure; see `record()`)

After a LAST step, `step()` starts a new episode and returns its FIRST step, ignoring the action (the
dm_env convention); Gymnasium wants `reset()`. An episode that ends before its first tick (e.g. a
time limit shorter than the climb) returns FIRST, then LAST at the first step. `record()` gives the
ended episode's record until the next episode starts; the record's planner tick times are the
policy's: the wall time between an observation's return and the next `step()`. `env.start_observation` and
`env.observation` are the planner's views behind it (the world at t = 0, what `Planner.reset` gets, and the
`Observation` of the last encoding): a classical planner can act alongside as a teacher, as
benchmarks/train_ppo.py's imitation does.

Gymnasium: importing this module registers one id per built-in and per family
(`quadplan/PaperStatic-v0`, `quadplan/Crossing-v0`, `gym_ids()`), so `gymnasium.make` and
`gymnasium.make_vec(..., vectorization_mode="async")` work (`"quadplan.env:quadplan/Crossing-v0"`
imports the module first); every sub-env is its own world.

Policies as files: `MLPPolicy` is a network in numpy with a documented `.npz` format (its docstring);
`PolicyPlanner.load(path)` flies one, no deep-learning library needed at run time.

A trained policy in a sweep: a plug-in file that registers a `PolicyPlanner` subclass. The class takes
no constructor parameters (`params = ()`) and builds its policy in `__init__`:

    # my_policy.py:  quadplan bench --plugin my_policy.py --planners my-policy,fcdapf --baseline my-policy
    import numpy as np
    from quadplan.env import PolicyPlanner
    from quadplan.planners import register

    @register
    class MyPolicy(PolicyPlanner):
        name = "my-policy"
        description = "straight at the goal at 1 m/s (a stand-in for a trained network)"
        params = ()

        def __init__(self):
            super().__init__(self.act)        # e.g. load weights here, then pass the network's forward

        @staticmethod
        def act(ob):
            g = ob["goal_relative"]
            return g / max(np.linalg.norm(g), 1e-9)     # a velocity action (vx, vy), m/s
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass

import dm_env
import numpy as np
from dm_env import specs

from quadplan.flight.sim import Episode, EpisodeConfig, EpisodeRun
from quadplan.planners import Observation
from quadplan.planners.base import planar_view
from quadplan.planners.policy import (  # noqa: F401 - the encoding and the policy planner, also as quadplan.env.*
    ACTIONS,
    K_NEAREST,
    MLP_FORMAT,
    V_MAX,
    Guide,
    MLPPolicy,
    PolicyPlanner,
    _check_action_options,
    _shapes,
    encode,
    to_setpoint,
)
from quadplan.worlds.scenario import Scenario, load_scenario

TERMINATIONS = frozenset({"success", "collision", "diverged"})   # discount 0; every other end truncates
FAILURES = frozenset({"collision", "diverged"})

# --------------------------------------------------------------------------- observation and action

def observation_spec(k: int = K_NEAREST, guide: bool = False) -> dict[str, specs.Array]:
    """dm_env specs of `encode`'s dict (with its `guide` key if `guide`)."""
    out = {}
    for key, shape in _shapes(k, guide).items():
        if key == "yaw":
            out[key] = specs.BoundedArray(shape, np.float64, -math.pi, math.pi, name=key)
        elif key == "obstacle_mask":
            out[key] = specs.BoundedArray(shape, np.float64, 0.0, 1.0, name=key)
        elif key in ("time", "obstacle_size"):
            out[key] = specs.BoundedArray(shape, np.float64, 0.0, np.inf, name=key)
        else:
            out[key] = specs.Array(shape, np.float64, name=key)
    return out


def action_spec(action: str = "velocity", v_max: float = V_MAX) -> specs.BoundedArray:
    """The bounded spec of an action of kind `action` ("velocity" or "heading")."""
    if action == "velocity":
        # Per-component bounds (not scalars), so that rng.uniform(spec.minimum, spec.maximum) is an action.
        return specs.BoundedArray((2,), np.float64, np.full(2, -v_max), np.full(2, v_max), name="velocity")
    if action == "heading":
        return specs.BoundedArray((2,), np.float64, [-math.pi, 0.0], [math.pi, v_max], name="heading_speed")
    raise ValueError(f"action must be one of {', '.join(ACTIONS)}, got {action!r}")


# --------------------------------------------------------------------------- reward

@dataclass(frozen=True)
class Reward:
    """The reward's weights: progress (per m closer to the goal), a time cost per step, and one term
    per way an episode ends: a bonus for `success`, a penalty for each of `collision`, `diverged`,
    `stuck`, `timeout` and `error`.

    With the defaults, waiting is never the best answer: a policy that hovers until the benchmark's
    no-progress rule ends it (10 s: -0.01 x 200 ticks, then `stuck`) scores -12, below one that heads
    for the goal and collides half-way (about +4 of progress - 10), and far below one that arrives
    (+8 of progress + 10). `terms()` gives the components of a step (the Gymnasium info's `reward`)."""

    progress: float = 1.0
    time_cost: float = 0.01
    success: float = 10.0
    collision: float = 10.0
    diverged: float = 10.0
    stuck: float = 10.0
    timeout: float = 10.0
    error: float = 0.0      # the loop's internal failure, not the policy's doing

    def terms(self, distance_before: float, distance_after: float, status: str | None) -> dict[str, float]:
        """The step's reward by component: progress, time, and the terminal status's term."""
        terminal = 0.0
        if status == "success":
            terminal = self.success
        elif status in END_PENALTIES:
            terminal = -getattr(self, status)
        return {"progress": self.progress * (distance_before - distance_after), "time": -self.time_cost,
                "terminal": terminal}

    def __call__(self, distance_before: float, distance_after: float, status: str | None) -> float:
        t = self.terms(distance_before, distance_after, status)
        return float(t["progress"] + t["time"] + t["terminal"])


END_PENALTIES = ("collision", "diverged", "stuck", "timeout", "error")


# --------------------------------------------------------------------------- dm_env

class PlanningEnv(dm_env.Environment):
    """The benchmark's episode as a `dm_env.Environment`: one step per planner tick (module docstring).

    `scenario`: a reference (a built-in name, a .toml path, `FAMILY:SEED`) or a loaded `Scenario`."""

    def __init__(self, scenario: str | Scenario, seed: int | None = None, *, k: int = K_NEAREST,
                 action: str = "velocity", v_max: float = V_MAX, name: str = "policy", reward: Reward | None = None,
                 config: EpisodeConfig | None = None, compiled: bool | None = None, condition=None,
                 guide: bool = False):
        from quadplan.flight.conditions import parse_condition
        from quadplan.worlds.families import REGISTRY as FAMILIES

        _check_action_options(k, action, v_max)
        self.condition = parse_condition(condition)    # sensing, noise, wind, rotor (SPEC §6); bad: ValueError
        # A bare family name: every episode flies the world FAMILY:seed, as `bench` does.
        self.family = scenario if isinstance(scenario, str) and scenario in FAMILIES else None
        if seed is None:    # FAMILY:N defaults to trial N, bench's episode seed for that world
            seed = int(scenario.rpartition(":")[2]) if isinstance(scenario, str) and ":" in scenario \
                and scenario.partition(":")[0] in FAMILIES and scenario.rpartition(":")[2].isdigit() else 0
        self.seed = int(seed)
        if self.family is not None:
            self.scenario = load_scenario(f"{self.family}:{self.seed}")
        else:
            self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(str(scenario))
        self.reward_terms: dict[str, float] = {}     # the last step's reward by component
        self.k, self.action, self.v_max, self.name = k, action, float(v_max), str(name)
        self.reward_fn = reward if reward is not None else Reward()
        self.config, self.compiled = config, compiled
        self.guide = Guide() if guide else None
        self._run: EpisodeRun | None = None
        self._episode: Episode | None = None
        self._last = True                   # the next step() starts an episode (a fresh env, or after LAST)
        self._distance = 0.0                # goal distance at the last tick
        self._t_obs = 0.0                   # when the last observation went to the agent
        # The planner's view behind the encodings: the world at t = 0 (what `Planner.reset` gets) and the
        # last observation emitted, so a classical planner can act alongside as a teacher (imitation).
        self.start_observation: Observation | None = None
        self.observation: Observation | None = None

    # ---------------------------------------------------------------- dm_env API
    def reset(self) -> dm_env.TimeStep:
        """A fresh episode with `self.seed`: the take-off climb, then the first tick's observation."""
        self._episode = None
        if self.family is not None and self.scenario.source != f"{self.family}:{self.seed}":
            self.scenario = load_scenario(f"{self.family}:{self.seed}")
        self.reward_terms = {}
        self._run = run = EpisodeRun(self.scenario, self.name, self.seed, self.config, planner_params={},
                                     compiled=self.compiled, condition=self.condition)
        self.start_observation = run.start()
        if self.guide is not None:
            self.guide.reset()
        obs = run.next_tick()
        if obs is None:                     # ended during the climb: the first step() reports it
            obs = self._final_observation()
        self._last = False
        return dm_env.restart(self._emit(obs))

    def step(self, action) -> dm_env.TimeStep:
        """Fly `action` (see `action_spec`) until the next planner tick, or to the episode's end."""
        if self._last:
            return self.reset()
        setpoint = to_setpoint(action, self.action, self.v_max)   # a bad action raises before anything moves
        run = self._run
        if not run.done:
            run.apply(setpoint, tick_ms=(time.perf_counter() - self._t_obs) * 1e3)
        obs = run.next_tick() if not run.done else None
        if obs is None:
            obs = self._final_observation()
        before = self._distance
        self.reward_terms = self.reward_fn.terms(before, self._goal_distance(obs), run.status)
        reward = float(sum(self.reward_terms.values()))
        observation = self._emit(obs)
        if not run.done:
            return dm_env.transition(reward, observation)
        self._last = True
        if run.status in TERMINATIONS:
            return dm_env.termination(reward, observation)
        return dm_env.truncation(reward, observation)

    def observation_spec(self) -> dict[str, specs.Array]:
        return observation_spec(self.k, self.guide is not None)

    def action_spec(self) -> specs.BoundedArray:
        return action_spec(self.action, self.v_max)

    def close(self) -> None:
        self._run = None
        self._last = True

    # ---------------------------------------------------------------- the episode
    @property
    def status(self) -> str | None:
        """The episode's status (SPEC §4) once it has ended, else None."""
        return self._run.status if self._run is not None else None

    def record(self) -> dict:
        """The ended episode's record (SPEC §4), the same as `run_episode` gives."""
        return self.episode().record

    def episode(self) -> Episode:
        """The ended episode: its record, telemetry and events (what `quadplan.outputs.record` draws)."""
        if self._run is None or not self._run.done:
            raise RuntimeError("record() before the episode ended (step until a LAST step)")
        if self._episode is None:
            self._episode = self._run.finish()      # finish() once: it appends the closing event
        return self._episode

    # ---------------------------------------------------------------- helpers
    def _emit(self, obs: Observation) -> dict[str, np.ndarray]:
        self.observation = obs
        self._distance = self._goal_distance(obs)
        out = encode(obs, self.k, self.guide)
        self._t_obs = time.perf_counter()
        return out

    def _goal_distance(self, obs: Observation) -> float:
        return math.hypot(obs.goal[0] - obs.position[0], obs.goal[1] - obs.position[1])

    def _final_observation(self) -> Observation:
        # EpisodeRun returns no observation once it has ended; the agent still gets the final state, in a
        # 3-D world as the 2-D planner it is sees it (its altitude band).
        obs = self._run.observe()
        return planar_view(obs) if self.scenario.dims == 3 else obs


# --------------------------------------------------------------------------- Gymnasium (optional)

_GYM_MISSING = "GymPlanningEnv needs gymnasium: pip install 'quadplan[gym]' (or 'gymnasium>=1.0,<2')"


def _box(spec: specs.Array):
    from gymnasium import spaces

    low = getattr(spec, "minimum", -np.inf)
    high = getattr(spec, "maximum", np.inf)
    return spaces.Box(np.broadcast_to(low, spec.shape).astype(np.float64),
                      np.broadcast_to(high, spec.shape).astype(np.float64), spec.shape, np.float64)


def _make_gym_class():
    try:
        import gymnasium
        from gymnasium import spaces
    except ImportError as e:
        raise ImportError(_GYM_MISSING) from e

    class GymPlanningEnv(gymnasium.Env):
        __doc__ = GYM_DOC

        metadata = {"render_modes": []}

        def __init__(self, scenario: str | Scenario, seed: int | None = None, **options):
            self.env = PlanningEnv(scenario, seed, **options)
            self.observation_space = spaces.Dict({k: _box(s) for k, s in self.env.observation_spec().items()})
            self.action_space = _box(self.env.action_spec())
            self._needs_reset = True

        @property
        def seed(self) -> int:
            return self.env.seed

        @seed.setter
        def seed(self, value: int) -> None:
            self.env.seed = int(value)

        def reset(self, *, seed: int | None = None, options: dict | None = None):
            super().reset(seed=seed)
            if seed is not None:
                self.env.seed = int(seed)
            ts = self.env.reset()
            self._needs_reset = False
            return ts.observation, self._info(ts)

        def step(self, action):
            if self._needs_reset:
                raise RuntimeError("step() before reset(), or after the episode ended: call reset()")
            ts = self.env.step(action)
            terminated = bool(ts.last() and ts.discount == 0.0)
            truncated = bool(ts.last() and not terminated)
            self._needs_reset = bool(ts.last())
            return ts.observation, float(ts.reward), terminated, truncated, self._info(ts)

        def record(self) -> dict:
            """The ended episode's record (SPEC §4)."""
            return self.env.record()

        def episode(self) -> Episode:
            return self.env.episode()

        @property
        def status(self) -> str | None:
            return self.env.status

        def close(self) -> None:
            self.env.close()
            self._needs_reset = True

        def _info(self, ts) -> dict:
            return {"status": self.env.status, "time": float(ts.observation["time"][0]),
                    "reward": dict(self.env.reward_terms), "scenario": self.env.scenario.source}

    GymPlanningEnv.__module__ = __name__
    return GymPlanningEnv


GYM_DOC = """`PlanningEnv` as a `gymnasium.Env`: the same episodes, observations, actions and rewards.

    GymPlanningEnv(scenario, seed=None, **options)

    scenario   a built-in name, a .toml path, FAMILY:SEED, or a bare FAMILY: then every `reset(seed=n)`
               flies the world FAMILY:n with episode seed n, the very episode `quadplan bench
               --scenarios FAMILY --seeds n` flies (so sub-env i of a vector env seeded s flies FAMILY:s+i)
    seed       the episode seed (the gusts); default: N for FAMILY:N, else 0
    options    k (8 obstacles), action ("velocity" | "heading"), v_max (2 m/s), name, reward (Reward),
               config (EpisodeConfig), compiled, condition, guide: see quadplan.env's module docstring

    Observation space: a Dict of float64 Boxes, world frame (m, m/s, rad): position (3,), velocity (3,),
    yaw (1,), time (1,), goal (2,), goal_relative (2,), goal_relative_z (1,) (the goal's altitude - ego
    z), and the k nearest obstacles' rows obstacle_position (k, 2) (centre - ego), obstacle_velocity
    (k, 2), obstacle_size (k, 2) (half extents), obstacle_distance (k,) (to the surface), obstacle_mask
    (k,) (1 real, 0 padding), obstacle_vertical (k, 2) (bottom - ego z, top - ego z), obstacle_vz (k,);
    with guide=True also guide (2,) (a global route's velocity round the static obstacles).
    In a 3-D world the obstacles are those crossing the altitude band (the actions are horizontal).
    `normalisation(env)` gives a centre and a scale per key for a network's input.

    Action space: "velocity": (vx, vy) in [-v_max, v_max]^2 m/s (norm capped at v_max); "heading":
    (heading in [-pi, pi] rad, speed in [0, v_max] m/s). The controller holds the altitude.

    Reward: progress (1 per m closer to the goal) - 0.01 per step, + 10 on success, - 10 on a collision,
    a divergence, the no-progress rule (stuck) or the time limit (timeout); every weight is a field of
    `Reward`. `info["reward"]` has the step's components (progress, time, terminal).

    `reset(seed=n)` sets the episode seed (`env.seed`), `reset()` replays the last one. `step` returns
    (obs, reward, terminated, truncated, info); `info["status"]` is the episode's status once it has
    ended (None before), `info["time"]` the sim time, `info["scenario"]` the world. After the end,
    `reset()`. Registered ids (`gym_ids()`): quadplan/PaperStatic-v0, quadplan/Crossing-v0, ... one per
    built-in and one per family; `gymnasium.make("quadplan.env:quadplan/Crossing-v0")` imports this
    module and makes one.
    """


def _camel(ref: str) -> str:
    return "".join(part.capitalize() for part in ref.split("-"))


def gym_ids() -> dict[str, str]:
    """The Gymnasium ids this module registers, with their scenario: one per built-in
    (`quadplan/PaperStatic-v0`) and one per family (`quadplan/Crossing-v0`, seeded by reset)."""
    from quadplan.worlds.families import REGISTRY as FAMILIES
    from quadplan.worlds.scenario import builtin_names

    return {f"quadplan/{_camel(ref)}-v0": ref for ref in (*builtin_names(), *FAMILIES)}


def register_gym_envs() -> list[str]:
    """Register `gym_ids()` with Gymnasium (done when this module is imported with Gymnasium installed)."""
    import gymnasium

    for env_id, ref in gym_ids().items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="quadplan.env:GymPlanningEnv", kwargs={"scenario": ref})
    return list(gym_ids())


def normalisation(env) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(centre, scale) per observation key, from the env's arena, time limit and v_max: (x - centre) /
    scale is of order one for every key (positions by the arena's half size about its centre, distances
    by its diagonal, velocities by v_max, time by the time limit, yaw by pi; heights relative to the quad
    by the world's height span, `vertical_span`; vertical velocities by v_max or, faster, the fastest
    vertical speed of an obstacle's motion; the guide by v_max). A 3-D arena with a height centres z on
    half of it."""
    inner = getattr(env, "env", env)
    sc = inner.scenario
    half = np.array(sc.arena, dtype=np.float64) / 2.0
    diag = float(np.hypot(*sc.arena))
    v = float(inner.v_max)
    k = inner.k
    span = vertical_span(sc)
    times = np.linspace(0.0, sc.time_limit, 1001)
    vz = max([v] + [float(np.abs(o.velocity3_at(times)[:, 2]).max()) for o in sc.moving_obstacles])
    if sc.arena_height is None:
        position = (np.array([*half, sc.altitude]), np.array([*half, max(sc.altitude, 1.0)]))
    else:
        position = (np.array([*half, sc.arena_height / 2.0]), np.array([*half, sc.arena_height / 2.0]))

    def rows(c, sc_, n):
        return np.broadcast_to(np.asarray(c, dtype=np.float64), (k, n) if n else (k,)).copy(), \
            np.broadcast_to(np.asarray(sc_, dtype=np.float64), (k, n) if n else (k,)).copy()

    return {"position": position,
            "velocity": (np.zeros(3), np.full(3, v)), "yaw": (np.zeros(1), np.full(1, math.pi)),
            "time": (np.zeros(1), np.full(1, sc.time_limit)), "goal": (half.copy(), half.copy()),
            "goal_relative": (np.zeros(2), np.full(2, diag)), "goal_relative_z": (np.zeros(1), np.full(1, span)),
            "obstacle_position": rows(0.0, diag, 2), "obstacle_velocity": rows(0.0, v, 2),
            "obstacle_size": rows(0.0, 1.0, 2), "obstacle_distance": rows(0.0, diag, 0),
            "obstacle_mask": rows(0.0, 1.0, 0), "obstacle_vertical": rows(0.0, span, 2),
            "obstacle_vz": rows(0.0, vz, 0), "guide": (np.zeros(2), np.full(2, v))}


def vertical_span(scenario: Scenario) -> float:
    """m: the height a world spans, the scale of its relative heights: the arena's height, or without one
    the highest of the obstacles' tops (over their motion), the altitude and the start's and goal's."""
    if scenario.arena_height is not None:
        return float(scenario.arena_height)
    times = np.linspace(0.0, scenario.time_limit, 1001)
    return float(max([scenario.altitude, scenario.start_altitude, scenario.goal3[2]]
                     + [float(o.position3_at(times)[:, 2].max()) + o.half_height for o in scenario.obstacles]))


def __getattr__(name: str):
    # GymPlanningEnv is built on first use, so that this module imports without gymnasium.
    if name == "GymPlanningEnv":
        cls = _make_gym_class()
        globals()[name] = cls
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# GymPlanningEnv is left out of __all__: `from quadplan.env import *` must work without gymnasium.
__all__ = ["K_NEAREST", "V_MAX", "MLPPolicy", "PlanningEnv", "PolicyPlanner", "Reward", "action_spec", "encode",
           "gym_ids", "normalisation", "observation_spec", "to_setpoint"]

with contextlib.suppress(ImportError):   # where Gymnasium is installed: gymnasium.make("quadplan/Crossing-v0")
    register_gym_envs()
