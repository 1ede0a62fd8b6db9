"""The episode loop: physics at 500 Hz, controller at its rates, planner at the planner rate.

Every episode: the quadrotor rests on the floor at the start, takes off and climbs to the altitude
under the controller (position mode), then flies the planner's setpoints through the controller and
its four actuators until one of the terminal events below. First event wins:

    success    distance to the goal below its tolerance (horizontal; in 3-D for a goal with an altitude)
    collision  a MuJoCo contact between the quad's geoms and an obstacle geom
    timeout    sim time reached the scenario's time limit
    stuck      the planner raised PlannerStuck, or no progress: less than `stuck_progress` m closer to
               the goal over any `stuck_window` s of cruise
    diverged   non-finite state, a MuJoCo warning, flipped over (tilt > 90 deg) or left the arena by
               more than 1 m (sideways, or above the height of an open 3-D arena)
    error      the planner raised (its message is recorded; SystemExit and KeyboardInterrupt raised by
               planner code included)

The planner only ever sees an `Observation` read from the MuJoCo model and data. The seed drives a
gust disturbance (an Ornstein-Uhlenbeck force on the airframe) so that seeds are distinct trials of the
same scenario; with `gust_std=0` every seed flies the same.

The module in the order of the block diagram:

    Physics          named accessors on the world's MuJoCo model and data (ids resolved once)
    _PySegment       the physics segment between two planner ticks (the take-off climb, then cruise):
                     movers, gusts, controller, mj_step and the tallies (effort, path length,
                     clearance, contact events, telemetry): the readable reference
    _CSegment        its compiled twin (quadplan/flight/_fastctl.c): the same operations in the same order, the
                     steps between two ticks without returning to Python, its configuration and
                     telemetry the named structures of quadplan/flight/segment_layout.py; flown whenever it
                     was built against this MuJoCo, unless the process's backend is python
                     (quadplan.kernels.BACKEND: QUADPLAN_BACKEND=python or QUADPLAN_PURE_PYTHON=1)
    terminal checks  one function per status: _success, _timeout, _collision (in the segment),
                     _diverged, _stuck
    EpisodeRun       the steppable episode: start, then next_tick / apply per planner tick, finish
    run_episode      the planner's loop on an EpisodeRun
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from dataclasses import asdict, dataclass, field, replace

import mujoco
import numpy as np

from quadplan.common.text import fold, one_line
from quadplan.flight import segment_layout
from quadplan.flight.conditions import DEFAULTS as CONDITION_DEFAULTS
from quadplan.flight.conditions import Condition, parse_condition
from quadplan.flight.control import Controller, Target, _fastctl, compiled_flight, tilt_of, yaw_of
from quadplan.flight.metrics import episode_record, flight_figures
from quadplan.flight.schema import STATUSES  # noqa: F401 - defined once, with the record's schema
from quadplan.flight.sensing import Sensor
from quadplan.planners import Observation, ObstacleState, Planner, PlannerStuck, Setpoint, make_planner
from quadplan.planners.base import planar_view
from quadplan.planners.params import format_value
from quadplan.worlds.difficulty import difficulty
from quadplan.worlds.optimal import optimal_length, optimal_length_method
from quadplan.worlds.scenario import Scenario
from quadplan.worlds.world import World, build_world

DIVERGENCE_EVERY = 25   # physics steps between divergence checks: a diverging state grows over many steps
NEAR_EVERY = 25         # physics steps between clearance checks of every obstacle (20 Hz): those nearer than
#                         near_distance (0.5 m) are then checked every step; at up to 2 m/s the quad moves
#                         0.1 m between checks, so every clearance minimum under 0.4 m is exact to the step
TELEMETRY = segment_layout.TELEMETRY    # t, pos, quat, vel, vel_sp, att_sp, thrust, movers


@dataclass(frozen=True)
class EpisodeConfig:
    """Everything about an episode that is not the scenario, the planner or the seed."""

    planner_rate: float = 20.0        # Hz
    outer_rate: float = 100.0         # Hz, controller position/velocity loop
    inner_rate: float = 500.0         # Hz, controller attitude/rate loop
    takeoff_tolerance: float = 0.05   # m: cruise starts when the altitude error is below this
    stop_on_collision: bool = True    # False: keep flying after a contact and count contact events
    stuck_window: float = 10.0        # s
    stuck_progress: float = 0.5       # m
    gust_std: float = 0.05            # N, stationary std of the gust force per horizontal axis
    gust_tau: float = 1.0             # s, gust correlation time
    telemetry_rate: float = 50.0      # Hz, logged trajectory for figures and recordings
    near_distance: float = 0.5        # m: obstacles nearer than this get their clearance every step


@dataclass
class Episode:
    """The outcome of one episode: the record (SPEC §4) and what figures and recordings need."""

    record: dict
    telemetry: dict[str, np.ndarray]
    events: list[tuple[float, str, str]] = field(default_factory=list)


# --------------------------------------------------------------------------- world and physics access

class Physics:
    """Named accessors on one world's MuJoCo model and data, as dm_control's `Physics`.

    Ids and addresses are resolved once here. The accessors return lists of floats: the step loop's
    scalar arithmetic is faster on those than on numpy scalars."""

    def __init__(self, world: World):
        m, d = world.model, world.data
        self.world, self.model, self.data = world, m, d
        self.dt = float(m.opt.timestep)
        self.qa, self.va = world.qpos_adr, world.qvel_adr
        self.quat_adr, self.gyro_adr = world.quat_adr, world.gyro_adr
        self.quad_body, self.quad_geom, self.quad_geoms = world.quad_body, world.quad_geom, world.quad_geoms
        self.obstacle_geoms = list(world.collision_geoms)     # the obstacles, then a solid ceiling
        self.is_moving = [h.mocap_id >= 0 for h in world.obstacles] + [False] * (len(self.obstacle_geoms)
                                                                                 - len(world.obstacles))
        self.geom_to_obstacle = world.geom_to_obstacle
        # Mocap ids 0..k-1 are exactly the movers (the world's only mocap bodies), and the four rotors are
        # consecutive actuators with consecutive activations (one attached airframe): plain slices then
        # replace fancy indexing in the step loop.
        self.n_movers = len(world.moving)
        if [h.mocap_id for h in world.moving] != list(range(self.n_movers)):
            raise ValueError("moving obstacles are not the mocap bodies 0..k-1")
        rotor_act = [int(m.actuator_actadr[a]) for a in world.actuators]
        self.act0, self.ctrl0 = rotor_act[0], int(world.actuators[0])
        if (rotor_act != list(range(self.act0, self.act0 + 4))
                or world.actuators != list(range(self.ctrl0, self.ctrl0 + 4))):
            raise ValueError("rotor actuators are not contiguous")
        self._mocap = d.mocap_pos[:self.n_movers]             # a view: assigning into it moves the bodies

    def time(self) -> float:
        return float(self.data.time)

    def position(self) -> list[float]:
        return self.data.qpos[self.qa:self.qa + 3].tolist()

    def velocity(self) -> list[float]:
        return self.data.qvel[self.va:self.va + 3].tolist()

    def quat(self) -> list[float]:
        return self.data.sensordata[self.quat_adr:self.quat_adr + 4].tolist()

    def thrusts(self) -> list[float]:
        return self.data.act[self.act0:self.act0 + 4].tolist()

    def movers(self) -> list[list[float]]:
        return self._mocap.tolist()

    def set_movers(self, xyz) -> None:
        self._mocap[:] = xyz

    def set_gust(self, force) -> None:
        self.data.xfrc_applied[self.quad_body, 0:3] = force

    def clearance(self, i: int) -> float:
        """Signed distance between the quad's collision geom and obstacle i's surface."""
        return mujoco.mj_geomDistance(self.model, self.data, self.quad_geom, self.obstacle_geoms[i], 10.0, None)

    def has_contacts(self) -> bool:
        return self.data.ncon > 0

    def obstacle_contacts(self) -> set[int]:
        """Indices of the obstacles the quad touches in the current contact list."""
        touching, quad, obstacle_of = set(), self.quad_geoms, self.geom_to_obstacle
        for g1, g2 in self.data.contact.geom[:self.data.ncon]:
            if g1 in quad and g2 in obstacle_of:
                touching.add(obstacle_of[g2])
            elif g2 in quad and g1 in obstacle_of:
                touching.add(obstacle_of[g1])
        return touching

    def step(self) -> None:
        mujoco.mj_step(self.model, self.data)


def observe(world: World, goal_tolerance: float, velocities: np.ndarray,
            static_states: tuple[ObstacleState, ...], mover_shapes: list[dict] | None = None) -> Observation:
    """The planner's view, read from MuJoCo: ego pose/velocity and every obstacle's state.

    `mover_shapes`: the movers' `_shape_of` (read once per episode: movers never turn or resize), else
    read now."""
    d, s = world.data, world.scenario
    a, v = world.qpos_adr, world.qvel_adr
    moving = ()
    if world.moving:
        if mover_shapes is None:
            mover_shapes = [_shape_of(world, h) for h in world.moving]
        pos = d.mocap_pos[[h.mocap_id for h in world.moving]]
        vel = np.asarray(velocities, dtype=float)
        # Fresh (n, 2) arrays whose rows are handed out: quadplan.planners.packing.states takes them whole.
        xy, vxy, z, vz = pos[:, :2].copy(), vel[:, :2].copy(), pos[:, 2].tolist(), vel[:, 2].tolist()
        moving = tuple(ObstacleState(position=xy[k], velocity=vxy[k], z=z[k], vz=vz[k], **shape)
                       for k, shape in enumerate(mover_shapes))
    return Observation(
        time=float(d.time), position=d.qpos[a:a + 3].copy(), velocity=d.qvel[v:v + 3].copy(),
        yaw=yaw_of(d.sensordata[world.quat_adr:world.quat_adr + 4].tolist()), goal=np.array(s.goal, dtype=float),
        goal_tolerance=goal_tolerance, arena=tuple(s.arena), altitude=s.altitude, quad_radius=world.quad_radius,
        obstacles=static_states + moving, goal_z=s.goal_z, arena_height=s.arena_height, ceiling=s.ceiling,
        quad_half_height=world.quad_half_height, dims=s.dims)


def _shape_of(world: World, h) -> dict:
    """An obstacle's ObstacleState fields but its pose: shape and size from the compiled model's geom."""
    m = world.model
    g = h.geom_id
    size = m.geom_size[g]
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
        shape, radius, half, height = "cylinder", float(size[0]), (0.0, 0.0), 2.0 * float(size[1])
    elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
        shape, radius, half, height = "sphere", float(size[0]), (0.0, 0.0), 2.0 * float(size[0])
    else:
        shape, radius, half, height = "box", 0.0, (float(size[0]), float(size[1])), 2.0 * float(size[2])
    xmat = world.data.geom_xmat[g]
    return dict(name=h.spec.name, shape=shape, radius=radius, half_size=half, yaw=math.atan2(xmat[3], xmat[0]),
                height=height, moving=h.mocap_id >= 0)


def _obstacle_state(world: World, h, position, velocity) -> ObstacleState:
    """Shape and size from the compiled model's geom, pose as given (at its height)."""
    return ObstacleState(position=np.asarray(position, dtype=float), velocity=np.asarray(velocity, dtype=float),
                         z=float(h.z), **_shape_of(world, h))


# --------------------------------------------------------------------------- the physics segment

class _PySegment:
    """The physics steps between two planner ticks, and the episode's tallies, in Python.

    `advance()` runs steps until the next stop and says why:
        "tick"      a planner tick is due at `step` (before its physics): set the controller's target,
                    then advance again
        "cruise"    the take-off climb ended at `step`; advance again (a tick may be due at once)
        "pause"     `step` is the one `pause_at` named (a change to the model is due before its physics,
                    e.g. a rotor that weakens); advance again
        "success", "timeout", "collision", "diverged"   terminal (`detail` says why it diverged)
    The readable reference: the compiled segment (quadplan/flight/_fastctl.c) repeats it operation for
    operation, and the tests compare whole episodes flown by either."""

    def __init__(self, phys: Physics, stepper, track: np.ndarray, rng: np.random.Generator, cfg: EpisodeConfig,
                 scenario: Scenario, n_steps: int, tick_every: int, outer_every: int, dt_outer: float):
        self.phys, self._stepper, self._track, self._rng = phys, stepper, track, rng
        self._goal, self._tol, self._alt = _goal_of(scenario), scenario.goal_tolerance, scenario.start_altitude
        self._arena = (*scenario.arena, _arena_top(scenario))
        self._takeoff_tol, self._near_distance = cfg.takeoff_tolerance, cfg.near_distance
        self._stop_on_collision = cfg.stop_on_collision
        self._n_steps, self._tick_every, self._outer_every = n_steps, tick_every, outer_every
        self._tele_every = _telemetry_every(cfg, phys.dt)
        self._gust = np.zeros(3)
        self._gust_decay, self._gust_kick = _gust_constants(cfg, dt_outer)
        self.step, self.cruising, self._pre_done = 0, False, False
        self._pause_step = -1
        self.x, self.y, self.z = phys.position()      # the quad's position, read once per step
        self._last_x, self._last_y, self._last_z = self.x, self.y, self.z
        # The tallies (metrics accumulation): inline, at 500 Hz a call per quantity costs more than it.
        self.effort, self.path_length, self.path_length_3d = 0.0, 0.0, 0.0
        self.min_clear = [math.inf, math.inf]         # static, moving
        self.collisions, self.first_hit = 0, None     # first_hit: (obstacle index, step, x, y)
        self.detail = None                            # why it diverged: (kind, *values)
        self._near: list[int] = []
        self._in_contact: set[int] = set()
        self._tele = {k: [] for k in TELEMETRY}

    def advance(self) -> str:
        if self._pre_done:              # the tick's setpoint is set: fly this step's physics
            self._pre_done = False
            why = self._physics_step()
            if why:
                return why
        while True:
            why = self._pre_step() or self._physics_step()
            if why:
                return why

    def pause_at(self, step: int) -> None:
        """`advance()` stops once with "pause" at the start of `step` (before its checks and physics)."""
        self._pause_step = step

    def _pre_step(self) -> str | None:
        """The start of a step: movers to their place, then the checks that end or pause the segment."""
        s = self.step
        if self.phys.n_movers:
            self.phys.set_movers(self._track[s])
        if s == self._pause_step:
            self._pause_step = -1
            return "pause"
        if _success(self.x, self.y, self.z, self._goal, self._tol):
            return "success"
        if _timeout(s, self._n_steps):
            return "timeout"
        if not self.cruising and abs(self.z - self._alt) < self._takeoff_tol:
            self.cruising = True
            return "cruise"
        if self.cruising and s % self._tick_every == 0:
            self._pre_done = True
            return "tick"
        return None

    def _physics_step(self) -> str | None:
        """Gust, controller, mj_step, then the tallies and the checks on the new state."""
        s, ph = self.step, self.phys
        if s % self._outer_every == 0:      # the gust changes at the controller's outer rate
            gust = self._gust = self._gust_decay * self._gust + self._gust_kick * self._rng.standard_normal(3)
            gust[2] = 0.0
            ph.set_gust(gust)
        if s % NEAR_EVERY == 0:
            self._update_near()
        self._stepper.step()
        ph.step()
        self.step = s = s + 1
        self._tally()
        if self._collision():
            return "collision"
        if s % self._tele_every == 0:
            self.log()
        if s % DIVERGENCE_EVERY == 0:
            self.detail = _diverged(ph, self._arena)
            if self.detail:
                return "diverged"
        return None

    def _tally(self) -> None:
        """Control effort, path length and the near obstacles' clearances after a step."""
        ph = self.phys
        t0, t1, t2, t3 = ph.thrusts()
        self.effort += (t0 + t1 + t2 + t3) * ph.dt
        self.x, self.y, self.z = ph.position()
        dx, dy, dz = self.x - self._last_x, self.y - self._last_y, self.z - self._last_z
        self.path_length += math.sqrt(dx * dx + dy * dy)   # not math.hypot: C's libm would differ in the last bit
        self.path_length_3d += math.sqrt(dx * dx + dy * dy + dz * dz)
        self._last_x, self._last_y, self._last_z = self.x, self.y, self.z
        for i in self._near:
            self._clearance(i)

    def _clearance(self, i: int) -> float:
        c = self.phys.clearance(i)
        k = 1 if self.phys.is_moving[i] else 0
        if c < self.min_clear[k]:
            self.min_clear[k] = c
        return c

    def _update_near(self) -> None:
        """Every NEAR_EVERY steps: clearance to every obstacle, and which ones are near enough to be
        checked at every physics step (so that the minimum is exact where it matters)."""
        self._near = [i for i in range(len(self.phys.obstacle_geoms)) if self._clearance(i) < self._near_distance]

    def final_clearances(self) -> None:
        """Every obstacle's clearance at the terminal step (far ones were last seen up to NEAR_EVERY
        steps earlier)."""
        for i in range(len(self.phys.obstacle_geoms)):
            self._clearance(i)

    def _collision(self) -> bool:
        """A new contact event per obstacle touched anew; True when the episode stops on it."""
        ph = self.phys
        if not (ph.has_contacts() or self._in_contact):
            return False
        touching = ph.obstacle_contacts() if ph.has_contacts() else set()
        for i in sorted(touching - self._in_contact):
            self.collisions += 1
            if self.first_hit is None:
                self.first_hit = (i, self.step, self.x, self.y)
        self._in_contact = touching
        return self.first_hit is not None and self._stop_on_collision

    def log(self) -> None:
        """One telemetry sample. Lists of floats: cheap to append at 50 Hz, arrays once at the end."""
        ph, st, tele = self.phys, self._stepper, self._tele
        tele["t"].append(ph.time())
        tele["pos"].append(ph.position())
        tele["quat"].append(ph.quat())
        tele["vel"].append(ph.velocity())
        tele["vel_sp"].append(st.last_vel_sp)
        tele["att_sp"].append(st.attitude_setpoint)
        tele["thrust"].append(ph.thrusts())
        tele["movers"].append(ph.movers())

    def telemetry(self) -> dict[str, np.ndarray]:
        out = {k: np.asarray(v, dtype=float) for k, v in self._tele.items()}
        out["movers"] = out["movers"].reshape(len(out["t"]), self.phys.n_movers, 3)
        return out


def _goal_of(scenario: Scenario) -> tuple[float, float, float | None]:
    """The goal the segment checks: (x, y, z), z None when it is reached horizontally."""
    return (*scenario.goal, scenario.goal_z)


def _arena_top(scenario: Scenario) -> float:
    """Above this by 1 m the flight has diverged: an open 3-D arena's height (inf without one)."""
    return math.inf if scenario.arena_height is None else scenario.arena_height


def _telemetry_every(cfg: EpisodeConfig, dt: float) -> int:
    return max(1, round(1.0 / (cfg.telemetry_rate * dt)))


def _gust_constants(cfg: EpisodeConfig, dt_outer: float) -> tuple[float, float]:
    """Decay and kick of the gust's Ornstein-Uhlenbeck update at the outer rate (stationary std gust_std)."""
    decay = math.exp(-dt_outer / cfg.gust_tau)
    return decay, cfg.gust_std * math.sqrt(1.0 - decay ** 2)


def _bind_compiled_segment():
    """The compiled segment's type when it can run here: the extension was built with MuJoCo's headers,
    and the library the mujoco package loaded has their version. Its functions are handed to the
    extension by address, found with ctypes in that very file (loading it again returns the loaded copy)."""
    if _fastctl is None or not hasattr(_fastctl, "Segment"):
        return None
    import ctypes
    import glob

    here = os.path.dirname(mujoco.__file__)
    libs = sorted(glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib"))
                  + glob.glob(os.path.join(here, "mujoco.dll")))
    try:
        lib = ctypes.CDLL(libs[0])
        addresses = [ctypes.cast(getattr(lib, f), ctypes.c_void_p).value
                     for f in ("mj_version", "mj_step", "mj_geomDistance")]
    except (IndexError, OSError, AttributeError):
        return None
    return _fastctl.Segment if _fastctl.bind_mujoco(*addresses) else None


_Segment = _bind_compiled_segment()

if _Segment is not None:
    class _CSegment(_Segment):
        """The compiled segment (quadplan/flight/_fastctl.c) with _PySegment's constructor and telemetry()."""

        def __init__(self, phys: Physics, stepper, track: np.ndarray, rng: np.random.Generator, cfg: EpisodeConfig,
                     scenario: Scenario, n_steps: int, tick_every: int, outer_every: int, dt_outer: float):
            decay, kick = _gust_constants(cfg, dt_outer)
            config = segment_layout.pack(
                segment_layout.SegmentConfig, qpos_adr=phys.qa, qvel_adr=phys.va, quat_adr=phys.quat_adr,
                act_adr=phys.act0, quad_body=phys.quad_body, quad_geom=phys.quad_geom, n_movers=phys.n_movers,
                n_steps=n_steps, tick_every=tick_every, outer_every=outer_every,
                tele_every=_telemetry_every(cfg, phys.dt), stop_on_collision=int(cfg.stop_on_collision),
                dt=phys.dt, goal=scenario.goal3, goal_3d=int(scenario.goal_z is not None),
                goal_tolerance=scenario.goal_tolerance, altitude=scenario.start_altitude,
                takeoff_tolerance=cfg.takeoff_tolerance, near_distance=cfg.near_distance, gust_decay=decay,
                gust_kick=kick, arena=scenario.arena, arena_top=_arena_top(scenario))
            super().__init__(phys.model, phys.data, stepper, rng, np.ascontiguousarray(track, dtype=float),
                             sorted(phys.quad_geoms), phys.obstacle_geoms, [int(b) for b in phys.is_moving], config)
            self.phys = phys

        def telemetry(self) -> dict[str, np.ndarray]:
            rows = np.frombuffer(self.telemetry_rows(), dtype=segment_layout.telemetry_dtype(self.phys.n_movers))
            return {k: np.ascontiguousarray(rows[k]) for k in TELEMETRY}
else:
    _CSegment = None


# --------------------------------------------------------------------------- terminal checks

def _success(x: float, y: float, z: float, goal, tolerance: float) -> bool:
    dx, dy, dz = goal[0] - x, goal[1] - y, (0.0 if goal[2] is None else goal[2] - z)
    return math.sqrt(dx * dx + dy * dy + dz * dz) < tolerance


def _timeout(step: int, n_steps: int) -> bool:
    return step >= n_steps


def _diverged(ph: Physics, arena) -> tuple | None:
    """Non-finite state, MuJoCo warnings, flipped over, or out of the arena: (kind, *values), else None."""
    d = ph.data
    qpos = d.qpos[ph.qa:ph.qa + 7]
    if not (np.isfinite(qpos).all() and np.isfinite(d.qvel).all()):
        return ("non-finite",)
    warnings = d.warning.number
    if warnings.any():
        return ("warning", int(np.argmax(warnings > 0)))
    if tilt_of(qpos[3:7]) > math.pi / 2:
        return ("flipped",)
    x, y, z = qpos[0], qpos[1], qpos[2]
    inside = -1.0 <= x <= arena[0] + 1.0 and -1.0 <= y <= arena[1] + 1.0
    if not (inside and z <= arena[2] + 1.0):
        return ("arena", float(x), float(y), float(z), not inside)
    return None


def _divergence_message(detail: tuple) -> str:
    kind = detail[0]
    if kind == "non-finite":
        return "non-finite state"
    if kind == "warning":
        return f"MuJoCo warning {mujoco.mjtWarning(detail[1]).name}"
    if kind == "flipped":
        return "flipped over"
    where = f"({detail[1]:.2f}, {detail[2]:.2f})"
    if detail[4]:
        return f"left the arena at {where}"
    return f"left the arena above its height at {where}, z = {detail[3]:.2f}"


def _stuck(progress: deque, t: float, goal_distance: float, cfg: EpisodeConfig) -> str | None:
    """Less than stuck_progress m closer to the goal over any stuck_window s of cruise: the message."""
    progress.append((t, goal_distance))
    while progress and progress[0][0] < t - cfg.stuck_window:
        old = progress.popleft()
        if old[1] - goal_distance < cfg.stuck_progress:
            return f"less than {cfg.stuck_progress:g} m of progress towards the goal in {cfg.stuck_window:g} s"
    return None


# --------------------------------------------------------------------------- the steppable episode

class EpisodeRun:
    """One episode, driven one planner tick at a time (by `run_episode`, or by an RL environment):

        run = EpisodeRun(scenario, "my-planner", seed=0)
        obs = run.start()                       # the world at t = 0: what planner.reset gets
        while (obs := run.next_tick()) is not None:   # physics up to the next tick; None once terminal
            run.apply(setpoint_for(obs))        # the tick's setpoint becomes the controller's target
        episode = run.finish()                  # the record (SPEC §4), telemetry and events

    `end_with(status, message, error)` ends it from outside (the planner raised, or declared itself
    stuck); `done` and `status` say where it stands. The first terminal event wins. `planner`, if
    given, is what the observer's `on_start` is shown and where the record's `planner_params` come
    from. `compiled`: None follows the process's backend (quadplan.kernels.BACKEND: the compiled physics
    segment and controller when they were built, unless the backend is python); True requires them,
    False flies the pure-Python reference (controller included): for tests that fly both in one process.

    `condition` (a `quadplan.flight.conditions.Condition`, a spec or a label; default `oracle`, SPEC §6): what
    the planner senses (a `quadplan.flight.sensing.Sensor` between the true observation and the planner; none
    when the condition changes nothing observed), the steady wind (MuJoCo's fluid model, in the world),
    the gust strength (`wind.gust` is `config.gust_std`: a condition that sets it wins, else the
    config's value becomes the condition's, so `gust_std=0` episodes are labelled `wind.gust=0`) and
    a weak rotor (its actuator gain scaled at the first physics step at or after `rotor.time`; the
    controller is not told). `condition` and `conditions` in the record are the label and the keys.
    The observer's `on_tick` is shown the planner's view, with the tick's true time; `truth` holds
    the last true observation. Under a sensor, an observer with `on_truth(t, truth, visible)` is also
    shown the tick's true observation and which of its obstacles passed visibility and dropout (what
    was captured now, before the latency), e.g. to draw what the planner saw against the truth.
    """

    def __init__(self, scenario: Scenario, planner_label: str, seed: int = 0, config: EpisodeConfig | None = None,
                 observer=None, planner: Planner | None = None, *, planner_params: dict | None = None,
                 compiled: bool | None = None, condition: Condition | str | None = None):
        self.scenario, self.label, self.seed = scenario, planner_label, seed
        self.condition, self.config = _resolve_gust(parse_condition(condition), config or EpisodeConfig())
        self.truth: Observation | None = None
        self._sensor: Sensor | None = None
        self.observer, self.planner = observer, planner
        self.planner_params = dict(planner_params if planner_params is not None
                                   else getattr(planner, "spec_params", {}))
        self._compiled = compiled
        self.done, self.status, self.message, self.error = False, None, None, None
        self.events: list[tuple[float, str, str]] = []
        self.tick_ms: list[float] = []
        self.time_to_goal, self.first_collision = None, None
        self._obs, self._wall0, self._wall, self._tick_time = None, None, 0.0, 0.0
        self._progress = deque()                 # (t, goal distance) at planner ticks during cruise
        self._cruise_time = None                 # s: when the planner took over
        self._dims = int(getattr(planner, "dims", 2))

    def start(self) -> Observation:
        """Build the world (the quad resting at the start) and return the t = 0 observation."""
        cfg, s, cond = self.config, self.scenario, self.condition
        self.world = world = build_world(s, wind=cond["wind.velocity"])
        self.phys = ph = Physics(world)
        ctl = Controller(world.model, body="quadrotor/quadrotor", actuators=world.actuators,
                         outer_rate=cfg.outer_rate, inner_rate=cfg.inner_rate)
        self._n_steps = n_steps = int(math.ceil(s.time_limit / ph.dt - 1e-9))
        tick_every = max(1, round(1.0 / (cfg.planner_rate * ph.dt)))
        # Moving obstacles follow their motion spec as a function of sim time: evaluated for every
        # physics step at once.
        self._track = world.obstacle_track(np.arange(n_steps + 1) * ph.dt)
        self._mover_vel = np.zeros((ph.n_movers, 3))
        self._static = tuple(_obstacle_state(world, h, np.array(h.spec.position, dtype=float), np.zeros(2))
                             for h in world.obstacles if h.mocap_id < 0)
        self._mover_shapes = [_shape_of(world, h) for h in world.moving]
        if self.observer is not None:
            self.observer.on_start(world, self.planner)
        compiled = compiled_flight() if self._compiled is None else self._compiled
        if self._compiled and _CSegment is None:
            raise RuntimeError("the compiled physics segment is not available (quadplan.flight._fastctl not built with "
                               "MuJoCo's headers, or another MuJoCo version at run time)")
        self._stepper = ctl.stepper(world.data, ph.qa, ph.va, ph.quat_adr, ph.gyro_adr, ph.ctrl0, compiled=compiled)
        self._stepper.set_target(Target(z=s.start_altitude, yaw=s.start_heading, position=tuple(s.start)))
        # The compiled controller without the compiled segment (built without MuJoCo's headers, or
        # another MuJoCo at run time) flies in the Python segment.
        segment = _CSegment if compiled and _CSegment is not None else _PySegment
        self._seg = segment(ph, self._stepper, self._track, np.random.default_rng(self.seed), cfg, s, n_steps,
                            tick_every, ctl.outer_every, ctl.dt_outer)
        self._rotor_step = None
        if cond["rotor.factor"] != 1.0:      # the first physics step at or after rotor.time
            self._rotor_step = min(int(math.ceil(cond["rotor.time"] / ph.dt - 1e-9)), n_steps)
            self._seg.pause_at(self._rotor_step)
        if not cond.senses_everything:
            handles = [h for h in world.obstacles if h.mocap_id < 0] + world.moving   # the observation's order
            self._sensor = Sensor(cond, world, [h.geom_id for h in handles], cfg.planner_rate, self.seed)
        self._event("takeoff", f"take-off from ({s.start[0]:.2f}, {s.start[1]:.2f}) to {s.start_altitude:.2f} m")
        self._wall0 = time.perf_counter()
        self.truth = obs = self.observe()
        if self._sensor is None:
            return self._planner_view(obs)
        view = self._sensor.reset_view(obs)
        if hasattr(self.observer, "on_truth"):   # what the planner saw at take-off (FCD's one-off map)
            self.observer.on_truth(0.0, self.truth, self._sensor.last_visible)
        return self._planner_view(view)

    def next_tick(self) -> Observation | None:
        """Fly the physics (the take-off climb, then cruise) up to the next planner tick and return its
        observation; None once the episode has ended."""
        if self.done:
            return None
        if self._obs is not None:
            raise RuntimeError("apply() the last tick's setpoint before asking for the next tick")
        try:
            while (why := self._seg.advance()) != "tick":
                self._note_first_collision()
                if why == "pause":
                    self._weaken_rotor()
                    continue
                if why == "cruise":
                    self._event("cruise",
                                f"reached {self.scenario.start_altitude:.2f} m, planner {self.label} takes over")
                    self._cruise_time = self._seg.step * self.phys.dt
                    continue
                self._terminal(why)
                return None
            self._note_first_collision()
            step = self._seg.step
            if self.phys.n_movers and step:      # the velocity over the last physics step, as observed
                self._mover_vel = (self._track[step] - self._track[step - 1]) / self.phys.dt
            self.truth = obs = self.observe()
            self._obs = self._planner_view(obs if self._sensor is None else self._sensor.tick_view(obs))
            self._tick_time = step * self.phys.dt
        except Exception as e:  # noqa: BLE001 - e.g. an observer that failed: recorded, the sweep goes on
            self.end_with("error", error=_one_line(e))
            return None
        return self._obs

    def apply(self, setpoint: Setpoint, debug: dict | None = None, *, tick_ms: float | None = None) -> None:
        """The tick's setpoint becomes the controller's target (altitude and heading held); then the
        stuck-progress check and the observer's `on_tick`. `tick_ms`: the planner's wall time, for
        the record's planner_tick_* figures."""
        obs, self._obs = self._obs, None
        if obs is None:
            raise RuntimeError("apply() without a pending tick (call next_tick() first)")
        if self.done:
            return
        s = self.scenario
        try:
            if tick_ms is not None:
                self.tick_ms.append(tick_ms)
            if not isinstance(setpoint, Setpoint):
                raise TypeError(f"planner returned {type(setpoint).__name__}, not a Setpoint")
            self._stepper.set_target(_target(setpoint, s.altitude, s.start_heading))
            if self.observer is not None:
                self.observer.on_tick(self._tick_time, obs, setpoint, debug)
                if self._sensor is not None and hasattr(self.observer, "on_truth"):
                    self.observer.on_truth(self._tick_time, self.truth, self._sensor.last_visible)
            x, y, z = self.phys.position()
            gz = 0.0 if s.goal_z is None else s.goal_z - z
            why = _stuck(self._progress, self._seg.step * self.phys.dt,
                         math.hypot(s.goal[0] - x, s.goal[1] - y) if s.goal_z is None
                         else math.hypot(s.goal[0] - x, s.goal[1] - y, gz), self.config)
            if why:
                self.end_with("stuck", why)
        except Exception as e:  # noqa: BLE001 - a planner's bad answer: recorded, the sweep goes on
            self.end_with("error", error=_one_line(e))

    def end_with(self, status: str, message: str | None = None, error: str | None = None) -> None:
        """End the episode now with `status` (a no-op once it has ended: the first event wins)."""
        if self.done:
            return
        if status not in STATUSES:
            raise ValueError(f"unknown status {status!r}")
        if self.first_collision is not None:
            # Flying on after a contact (stop_on_collision=False) ends later; the first event wins.
            status, message = "collision", f"contact with {self.first_collision['obstacle']}"
        self.status, self.message, self.error = status, message, error
        self.done = True
        self._wall = time.perf_counter() - self._wall0 if self._wall0 is not None else 0.0
        self._obs = None
        if self._seg.step > 0:     # far obstacles were last measured up to NEAR_EVERY steps ago
            self._seg.final_clearances()

    def finish(self) -> Episode:
        """The final telemetry sample, the closing event and the record (SPEC §4)."""
        if not self.done:
            raise RuntimeError("finish() before the episode ended (next_tick() returned None, or end_with())")
        if self.status == "success":
            self._event("goal", f"goal reached at t = {self.time_to_goal:.2f} s")
        elif self.status in ("stuck", "timeout", "diverged", "error"):
            self._event(self.status, self.message or self.error or self.status)
        self._seg.log()
        seg, ph, s = self._seg, self.phys, self.scenario
        telemetry = seg.telemetry()
        record = episode_record(
            scenario=s, planner=self.label, seed=self.seed, planner_params=self.planner_params,
            condition=self.condition.label, conditions=_json_conditions(self.condition),
            status=self.status, message=self.message, error=self.error, time_to_goal=self.time_to_goal,
            sim_time=seg.step * ph.dt, wall_time=self._wall, path_length=seg.path_length,
            optimal_length=optimal_length(s, self.world.quad_radius),
            clearance_static=seg.min_clear[0] if not all(ph.is_moving) else None,
            clearance_moving=seg.min_clear[1] if any(ph.is_moving) else None,
            collisions=seg.collisions, first_collision=self.first_collision, tick_ms=self.tick_ms,
            control_effort=seg.effort, final_position=ph.position(), goal=s.goal, config=asdict(self.config),
            path_length_3d=seg.path_length_3d, optimal_length_method=optimal_length_method(s),
            flight=flight_figures(telemetry["t"], telemetry["pos"], telemetry["vel"], self._cruise_time),
            difficulty=difficulty(s, self.world.quad_radius))
        return Episode(record=record, telemetry=telemetry, events=self.events)

    def observe(self) -> Observation:
        """The true observation now (moving obstacles at their last velocity), e.g. after the end, when
        `next_tick` returns none."""
        return observe(self.world, self.scenario.goal_tolerance, self._mover_vel, self._static, self._mover_shapes)

    # ---------------------------------------------------------------- helpers

    def _planner_view(self, obs: Observation) -> Observation:
        """What the planner is shown: a 2-D planner in a 3-D world sees its altitude band only."""
        if self._dims == 2 and self.scenario.dims == 3:
            return planar_view(obs)
        return obs

    def _weaken_rotor(self) -> None:
        """The weak rotor from this physics step on: its actuator's gain (and bias) scaled in the model."""
        cond, m = self.condition, self.world.model
        k = int(cond["rotor.index"])
        a = self.world.actuators[k - 1]
        m.actuator_gainprm[a] *= cond["rotor.factor"]
        m.actuator_biasprm[a] *= cond["rotor.factor"]
        self._event("rotor", f"rotor {k} at {cond['rotor.factor'] * 100:g} % of its thrust")

    def _event(self, kind: str, text: str, at: float | None = None) -> None:
        now = self._seg.step * self.phys.dt if at is None else at
        self.events.append((now, kind, text))
        if self.observer is not None:
            self.observer.on_event(now, kind, text)

    def _note_first_collision(self) -> None:
        """The segment's first contact event, as the record's first_collision and an event at its time."""
        hit = self._seg.first_hit
        if hit is None or self.first_collision is not None:
            return
        i, step, x, y = hit
        name = self.world.collision_names[i]
        self.first_collision = {"time": step * self.phys.dt, "position": [x, y], "obstacle": name}
        self._event("collision", f"hit {name} at ({x:.2f}, {y:.2f})", at=step * self.phys.dt)

    def _terminal(self, why: str) -> None:
        if why == "success":
            self.time_to_goal = self._seg.step * self.phys.dt
            self.end_with("success")
        elif why == "timeout":
            self.end_with("timeout", f"time limit {self.scenario.time_limit:g} s reached")
        elif why == "diverged":
            self.end_with("diverged", _divergence_message(self._seg.detail))
        else:
            self.end_with(why)


def run_episode(scenario: Scenario, planner: str | Planner, seed: int = 0,
                config: EpisodeConfig | None = None, planner_params: dict | None = None,
                observer=None, *, compiled: bool | None = None, condition: Condition | str | None = None) -> Episode:
    """Fly one episode and return its record. Never raises for what happens inside the episode.

    `condition`: a `quadplan.flight.conditions.Condition`, spec or label (default `oracle`); see `EpisodeRun`.

    `observer`, if given, is shown the world and planner once (`on_start(world, planner)`), then
    planner ticks (`on_tick(t, obs, setpoint, debug)`) and events (`on_event(t, kind, text)`); it only
    reads, so a recorded episode is the same episode.
    """
    if isinstance(planner, str):
        planner = make_planner(planner, **(planner_params or {}))
    run = EpisodeRun(scenario, getattr(planner, "label", planner.name), seed, config, observer, planner,
                     compiled=compiled, condition=condition)
    obs = run.start()
    try:
        planner.seed(seed)
        planner.reset(obs)
    except BaseException as e:  # noqa: BLE001 - a planner that cannot even start is an episode error
        run.end_with("error", error=_planner_error(e))
    while (obs := run.next_tick()) is not None:
        try:
            w0 = time.perf_counter()
            sp = planner.plan(obs)
            ms = (time.perf_counter() - w0) * 1e3
            debug = planner.debug() if observer is not None else None
        except PlannerStuck as e:
            run.end_with("stuck", _one_line(e))
        except BaseException as e:  # noqa: BLE001 - whatever planner code raises (SystemExit too) ends its episode
            run.end_with("error", error=_planner_error(e))
        else:
            run.apply(sp, debug, tick_ms=ms)
    return run.finish()


def _target(setpoint: Setpoint, altitude: float, yaw: float) -> Target:
    """The controller's target for a setpoint: a 2-D one holds the altitude; a 3-D position holds its
    height; a 3-D velocity climbs at its vz; a trajectory's velocity and acceleration are feed-forward."""
    p, v, a = setpoint.position, setpoint.velocity, setpoint.acceleration
    vz = None if v is None or len(v) == 2 else float(v[2])
    if p is None:
        return Target(z=altitude, yaw=yaw, velocity=(v[0], v[1]), vz=vz)
    z = altitude if len(p) == 2 else float(p[2])
    if v is None:
        return Target(z=z, yaw=yaw, position=(p[0], p[1]))
    acc = None if a is None else (float(a[0]), float(a[1]), float(a[2]) if len(a) == 3 else 0.0)
    return Target(z=z, yaw=yaw, position=(p[0], p[1]), velocity=(v[0], v[1]), vz=vz, acceleration=acc)


def _json_conditions(cond: Condition) -> dict:
    """The condition's keys as the record holds them: JSON has no inf, so an unlimited range is null (as
    the durable log writes it, and as the report reads it back)."""
    return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in cond.as_dict().items()}


def _resolve_gust(cond: Condition, cfg: EpisodeConfig) -> tuple[Condition, EpisodeConfig]:
    """One gust strength for the condition and the config: a condition that sets `wind.gust` wins (the
    config takes its value); else a config's non-default `gust_std` (`quadplan run --gust`) is written
    into the condition (`oracle` with gust_std=0 is `wind.gust=0`)."""
    default = CONDITION_DEFAULTS["wind.gust"]
    if cond["wind.gust"] != default:
        if cfg.gust_std != cond["wind.gust"]:
            cfg = replace(cfg, gust_std=float(cond["wind.gust"]))
    elif cfg.gust_std != default:
        cond = parse_condition(f"{cond.label},wind.gust={format_value(float(cfg.gust_std))}")
    return cond, cfg


def _planner_error(e: BaseException) -> str:
    """One line for what the planner raised. Sweeps run episodes in workers that ignore SIGINT, so a
    KeyboardInterrupt there is the planner's own, as is a SystemExit."""
    return _one_line(e) if str(e) else f"{type(e).__name__} raised by the planner"


def _one_line(e: BaseException) -> str:
    return fold(e) if isinstance(e, PlannerStuck) else one_line(e)   # a planner's own "stuck" reason as it said it
