"""A trained policy as a planner: the observation encoding policies see, the action mapping, and
policies as files (an MLP in numpy), so a policy trained in `quadplan.env` enters a sweep like any
planner and runs without a deep-learning library.

`encode(obs, k)` is the observation dict of `quadplan.env` (its module docstring documents every key);
`to_setpoint` turns an action into the controller's setpoint; `PolicyPlanner` runs any callable
`observation dict -> action`; `MLPPolicy` is the `.npz` network format (`PolicyPlanner.load`).
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable

import numpy as np

from quadplan.flight.control import Gains
from quadplan.planners.base import SPEED, Observation, Planner, PlannerStuck, Setpoint

K_NEAREST = 8
V_MAX = Gains().v_max_xy    # m/s: the controller's own velocity limit (position mode)
ACTIONS = ("velocity", "heading")
_VECTOR_KEYS = (("position", 3), ("velocity", 3), ("yaw", 1), ("time", 1), ("goal", 2), ("goal_relative", 2),
                ("goal_relative_z", 1))
_OBSTACLE_KEYS = (("obstacle_position", 2), ("obstacle_velocity", 2), ("obstacle_size", 2),
                  ("obstacle_distance", 0), ("obstacle_mask", 0), ("obstacle_vertical", 2), ("obstacle_vz", 0))


# The optional `guide` (option guide=True): the velocity along a global route round the static obstacles
# seen so far (`route.StaticRoute`), inflated by the quad's radius plus GUIDE_MARGIN (twice the grid
# planners' margin) and replanned from where the quad is whenever it is GUIDE_REPLAN off it, i.e. at every
# tick, so that the guide is a function of where the quad is, not of where it was.
GUIDE_MARGIN = 0.3
GUIDE_REPLAN = 0.01


def _shapes(k: int, guide: bool = False) -> dict[str, tuple[int, ...]]:
    out = {key: (n,) for key, n in _VECTOR_KEYS}
    out.update({key: (k, n) if n else (k,) for key, n in _OBSTACLE_KEYS})
    if guide:
        out["guide"] = (2,)
    return out


class Guide:
    """The observation's `guide`: the velocity (m/s, at the planners' default cruise speed, slower near
    the goal) along a Theta* route round the static obstacles seen so far (GUIDE_MARGIN, GUIDE_REPLAN);
    (0, 0) when the static map leaves no way to the goal. One per episode: `reset()` forgets the map."""

    def __init__(self):
        from quadplan.planners.route import StaticRoute  # here: the route's modules import the registry

        self.route = StaticRoute(GUIDE_MARGIN, replan_distance=GUIDE_REPLAN, name="guide")

    def reset(self) -> None:
        self.route.reset()

    def __call__(self, obs: Observation) -> np.ndarray:
        try:
            return self.route.velocity(obs, SPEED.default)
        except PlannerStuck:
            return np.zeros(2)


def _half_extents(o) -> tuple[float, float]:
    if o.shape == "cylinder":
        return o.radius, o.radius
    c, s = abs(math.cos(o.yaw)), abs(math.sin(o.yaw))
    hx, hy = o.half_size
    return c * hx + s * hy, s * hx + c * hy


def encode(obs: Observation, k: int = K_NEAREST, guide: Guide | None = None) -> dict[str, np.ndarray]:
    """The observation dict (quadplan.env's module docstring lists its keys) of one planner tick, with the
    key `guide` when a `Guide` is given; fresh arrays every call."""
    xy = np.asarray(obs.position[:2], dtype=np.float64)
    z = float(obs.position[2])
    goal = np.asarray(obs.goal, dtype=np.float64)
    out = {"position": np.array(obs.position, dtype=np.float64), "velocity": np.array(obs.velocity, dtype=np.float64),
           "yaw": np.array([obs.yaw], dtype=np.float64), "time": np.array([obs.time], dtype=np.float64),
           "goal": goal.copy(), "goal_relative": goal - xy, "goal_relative_z": np.array([obs.goal3[2] - z])}
    rows = {key: np.zeros(shape) for key, shape in _shapes(k).items() if key.startswith("obstacle_")}
    if obs.obstacles and k:
        dist = np.array([float(o.distance(xy)) for o in obs.obstacles])
        for row, i in enumerate(np.argsort(dist, kind="stable")[:k]):   # stable: ties in scenario order
            o = obs.obstacles[i]
            rows["obstacle_position"][row] = np.asarray(o.position, dtype=np.float64) - xy
            rows["obstacle_velocity"][row] = o.velocity
            rows["obstacle_size"][row] = _half_extents(o)
            rows["obstacle_distance"][row] = dist[i]
            rows["obstacle_mask"][row] = 1.0
            rows["obstacle_vertical"][row] = (o.bottom - z, o.top - z)
            rows["obstacle_vz"][row] = o.vz
    out.update(rows)
    if guide is not None:
        out["guide"] = np.array(guide(obs), dtype=np.float64)
    return out


def to_setpoint(action, kind: str = "velocity", v_max: float = V_MAX) -> Setpoint:
    """The controller's velocity setpoint for an action, clipped to its spec (see the module docstring)."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (2,):
        raise ValueError(f"an action has shape (2,), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"non-finite action {a.tolist()}")
    if kind == "heading":
        theta = min(max(float(a[0]), -math.pi), math.pi)
        return Setpoint.heading(theta, min(max(float(a[1]), 0.0), v_max))
    if kind != "velocity":
        raise ValueError(f"action must be one of {', '.join(ACTIONS)}, got {kind!r}")
    vx, vy = (min(max(float(v), -v_max), v_max) for v in a)
    n = math.hypot(vx, vy)
    if n > v_max:                       # the box allows sqrt(2) v_max along a diagonal: cap the speed
        vx, vy = vx * v_max / n, vy * v_max / n
    return Setpoint(velocity=(vx, vy))


def _check_action_options(k: int, action: str, v_max: float) -> None:
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise ValueError(f"k must be a non-negative integer, got {k!r}")
    if action not in ACTIONS:
        raise ValueError(f"action must be one of {', '.join(ACTIONS)}, got {action!r}")
    if not (isinstance(v_max, int | float) and math.isfinite(v_max) and v_max > 0):
        raise ValueError(f"v_max must be a positive number, got {v_max!r}")


class PolicyPlanner(Planner):
    """A policy (callable: `encode`'s observation dict -> action) as a planner.

    `name` (default: the class's, "policy") is the record's planner label; `k`, `action`, `v_max` and
    `guide` (the observation's `guide` key) must be those the policy was trained with (class attributes,
    so a subclass can set them). A policy
    with a `reset()` method has it called at the start of every episode. A policy that raises, or
    returns a non-finite action, ends its episode with status `error` as any planner would."""

    name = "policy"
    description = "a policy (observation dict -> action) through quadplan.env's encoding"
    params = ()
    k: int = K_NEAREST
    action: str = "velocity"
    v_max: float = V_MAX
    guide: bool = False

    def __init__(self, policy: Callable[[dict[str, np.ndarray]], object], name: str | None = None, *,
                 k: int | None = None, action: str | None = None, v_max: float | None = None,
                 guide: bool | None = None):
        super().__init__()
        if not callable(policy):
            raise TypeError(f"policy must be callable, got {type(policy).__name__}")
        self.policy = policy
        if name is not None:
            self.name = name
        self.k = self.k if k is None else k
        self.action = self.action if action is None else action
        self.v_max = self.v_max if v_max is None else v_max
        self.guide = bool(self.guide if guide is None else guide)
        _check_action_options(self.k, self.action, self.v_max)
        self._guide = Guide() if self.guide else None

    @classmethod
    def load(cls, path, name: str | None = None) -> PolicyPlanner:
        """A planner flying the policy file at `path` (`MLPPolicy`'s .npz format), with the options it was
        trained with."""
        policy = MLPPolicy.load(path)
        return cls(policy, name, **policy.options)

    def reset(self, obs: Observation) -> None:
        if self._guide is not None:
            self._guide.reset()
        if callable(getattr(self.policy, "reset", None)):
            self.policy.reset()

    def plan(self, obs: Observation) -> Setpoint:
        return to_setpoint(self.policy(encode(obs, self.k, self._guide)), self.action, self.v_max)


# --------------------------------------------------------------------------- a policy as a file

MLP_FORMAT = "quadplan-mlp-1"
ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0)}
FRAMES = ("world", "goal")
# The observation's horizontal vectors, turned with the frame (sizes, distances and masks are not).
ROTATED = ("goal_relative", "velocity", "obstacle_position", "obstacle_velocity", "guide")


def goal_angle(ob: dict) -> float:
    """rad: the direction of the goal from the quad, the goal frame's +x."""
    g = ob["goal_relative"]
    return math.atan2(float(g[1]), float(g[0]))


def rotated(ob: dict, angle: float) -> dict:
    """`ob` with ROTATED's vectors expressed in a frame turned by `angle` (their first two components)."""
    c, s = math.cos(angle), math.sin(angle)
    out = dict(ob)
    for key in ROTATED:
        if key in ob:
            v = np.array(ob[key], dtype=np.float64)
            x, y = v[..., 0].copy(), v[..., 1].copy()
            v[..., 0], v[..., 1] = c * x + s * y, -s * x + c * y
            out[key] = v
    return out


def turn(action, angle: float, kind: str = "velocity") -> np.ndarray:
    """An action given in a frame turned by `angle`, in the world frame."""
    a = np.array(action, dtype=np.float64)
    if kind == "heading":
        a[0] = math.remainder(a[0] + angle, 2 * math.pi)
        return a
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * a[0] - s * a[1], s * a[0] + c * a[1]])


def policy_input(ob: dict, keys, centre, scale, frame: str = "world") -> np.ndarray:
    """A network's input: in `frame` ("goal": the goal straight ahead along +x), the observation's `keys`
    flattened, concatenated, centred and scaled."""
    if frame == "goal":
        ob = rotated(ob, goal_angle(ob))
    x = np.concatenate([np.ravel(ob[key]) for key in keys])
    return (x - centre) / scale


class MLPPolicy:
    """A multilayer perceptron over `encode`'s observation, in numpy: what a trained network becomes to
    run in a sweep (no deep-learning library at run time).

    The `.npz` format ("quadplan-mlp-1"): `format`; `activation` ("tanh" | "relu", between layers, none
    after the last); `w0, b0, w1, b1, ...` (w_i of shape (inputs, outputs)); `obs_keys` (the observation
    keys, flattened and concatenated in this order); `obs_centre`, `obs_scale` (the input is
    (x - centre) / scale); `action_centre`, `action_scale` (the action is centre + scale * clip(y, -1,
    1) of the last layer's y); `action` ("velocity" | "heading"), `k` and `v_max`, the env options the
    policy was trained with; optionally `frame` ("world", the default, or "goal": the network sees the
    observation's horizontal vectors, ROTATED, in the frame whose +x points at the goal, and its action
    is in that frame too, turned back to the world's before it is flown). A policy whose `obs_keys` hold
    `guide` is flown with the observation's guide (`guide` is True)."""

    def __init__(self, weights, biases, *, activation: str = "tanh", obs_keys, obs_centre, obs_scale,
                 action_centre, action_scale, action: str = "velocity", k: int = K_NEAREST, v_max: float = V_MAX,
                 frame: str = "world"):
        if frame not in FRAMES:
            raise ValueError(f"frame must be one of {', '.join(FRAMES)}, got {frame!r}")
        self.frame = frame
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {', '.join(ACTIVATIONS)}, got {activation!r}")
        self.weights = [np.asarray(w, dtype=np.float64) for w in weights]
        self.biases = [np.asarray(b, dtype=np.float64) for b in biases]
        if not self.weights or len(self.weights) != len(self.biases):
            raise ValueError("an MLP needs as many bias vectors as weight matrices, and at least one layer")
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if w.ndim != 2 or b.shape != (w.shape[1],) or (i and w.shape[0] != self.weights[i - 1].shape[1]):
                raise ValueError(f"layer {i}: weights {w.shape} and biases {b.shape} do not chain")
        self.activation = activation
        self.obs_keys = tuple(str(x) for x in obs_keys)
        self.obs_centre, self.obs_scale = (np.asarray(a, dtype=np.float64) for a in (obs_centre, obs_scale))
        self.action_centre, self.action_scale = (np.asarray(a, dtype=np.float64) for a in (action_centre, action_scale))
        if self.obs_centre.shape != (self.weights[0].shape[0],) or self.obs_scale.shape != self.obs_centre.shape:
            raise ValueError(f"obs_centre/obs_scale must have the first layer's {self.weights[0].shape[0]} inputs")
        if self.action_centre.shape != (2,) or self.action_scale.shape != (2,) or self.weights[-1].shape[1] != 2:
            raise ValueError("the last layer, action_centre and action_scale must have 2 entries (an action)")
        self.action, self.k, self.v_max = str(action), int(k), float(v_max)
        _check_action_options(self.k, self.action, self.v_max)
        self.guide = "guide" in self.obs_keys

    @property
    def options(self) -> dict:
        """The env options the policy was trained with, as `PolicyPlanner` takes them (k, action, v_max,
        guide)."""
        return {"k": self.k, "action": self.action, "v_max": self.v_max, "guide": self.guide}

    def features(self, ob: dict) -> np.ndarray:
        """The network's input: the observation's keys (in the policy's frame) flattened, centred and scaled."""
        return policy_input(ob, self.obs_keys, self.obs_centre, self.obs_scale, self.frame)

    def __call__(self, ob: dict) -> np.ndarray:
        a = self.network(self.features(ob))
        return turn(a, goal_angle(ob), self.action) if self.frame == "goal" else a

    def network(self, x: np.ndarray) -> np.ndarray:
        """The action, in the policy's frame, for a network input `x` (`features`)."""
        act = ACTIVATIONS[self.activation]
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = x @ w + b
            if i < len(self.weights) - 1:
                x = act(x)
        return self.action_centre + self.action_scale * np.clip(x, -1.0, 1.0)

    def save(self, path) -> None:
        arrays = {f"w{i}": w for i, w in enumerate(self.weights)} | {f"b{i}": b for i, b in enumerate(self.biases)}
        np.savez(path, format=np.array(MLP_FORMAT), activation=np.array(self.activation),
                 obs_keys=np.array(self.obs_keys), obs_centre=self.obs_centre, obs_scale=self.obs_scale,
                 action_centre=self.action_centre, action_scale=self.action_scale, action=np.array(self.action),
                 k=np.array(self.k), v_max=np.array(self.v_max), frame=np.array(self.frame), **arrays)

    @classmethod
    def load(cls, path) -> MLPPolicy:
        """Read a policy file (the format above); ValueError naming the file for anything else."""
        from quadplan.common import safeio

        try:
            with np.load(io.BytesIO(safeio.read_bounded(path, 256 * 2**20, "policy file")),
                         allow_pickle=False) as z:
                if str(z["format"]) != MLP_FORMAT:
                    raise ValueError(f"format {str(z['format'])!r}, expected {MLP_FORMAT!r}")
                n = sum(1 for key in z.files if key.startswith("w") and key[1:].isdigit())
                return cls([z[f"w{i}"] for i in range(n)], [z[f"b{i}"] for i in range(n)],
                           activation=str(z["activation"]), obs_keys=[str(x) for x in z["obs_keys"]],
                           obs_centre=z["obs_centre"], obs_scale=z["obs_scale"], action_centre=z["action_centre"],
                           action_scale=z["action_scale"], action=str(z["action"]), k=int(z["k"]),
                           v_max=float(z["v_max"]), frame=str(z["frame"]) if "frame" in z.files else "world")
        except (KeyError, OSError, ValueError) as e:
            raise ValueError(f"{path}: not a quadplan policy file: {' '.join(str(e).split())}") from None
