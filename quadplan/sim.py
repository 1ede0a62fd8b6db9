"""The episode loop: physics at 500 Hz, controller at its rates, planner at the planner rate.

Every episode: the quadrotor rests on the floor at the start, takes off and climbs to the altitude
under the controller (position mode), then flies the planner's setpoints through the controller and
its four actuators until one of the terminal events below. First event wins:

    success    horizontal distance to the goal below its tolerance
    collision  a MuJoCo contact between the quad's geoms and an obstacle geom
    timeout    sim time reached the scenario's time limit
    stuck      the planner raised PlannerStuck, or no progress: less than `stuck_progress` m closer to
               the goal over any `stuck_window` s of cruise
    diverged   non-finite state, a MuJoCo warning, flipped over (tilt > 90 deg) or left the arena by
               more than 1 m
    error      an exception in the planner (its message is recorded)

The planner only ever sees an `Observation` read from the MuJoCo model and data. The seed drives a
gust disturbance (an Ornstein-Uhlenbeck force on the airframe) so that seeds are distinct trials of the
same scenario; with `gust_std=0` every seed flies the same.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

from quadplan.control import Controller, Target, tilt_of, yaw_of
from quadplan.metrics import episode_record
from quadplan.optimal import optimal_length
from quadplan.planners import Observation, ObstacleState, Planner, PlannerStuck, Setpoint, make_planner
from quadplan.scenario import Scenario
from quadplan.world import World, build_world

STATUSES = ("success", "collision", "timeout", "stuck", "diverged", "error")
DIVERGENCE_EVERY = 25   # physics steps between divergence checks: a diverging state grows over many steps
NEAR_EVERY = 25         # physics steps between clearance checks of every obstacle (20 Hz): those nearer than
#                         near_distance (0.5 m) are then checked every step; at up to 2 m/s the quad moves
#                         0.1 m between checks, so every clearance minimum under 0.4 m is exact to the step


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


class _Terminal(Exception):
    def __init__(self, status: str, message: str | None = None):
        super().__init__(message or status)
        self.status, self.message = status, message


def observe(world: World, goal_tolerance: float, velocities: np.ndarray,
            static_states: tuple[ObstacleState, ...]) -> Observation:
    """The planner's view, read from MuJoCo: ego pose/velocity and every obstacle's state."""
    d, s = world.data, world.scenario
    a, v = world.qpos_adr, world.qvel_adr
    q = d.sensordata[world.quat_adr:world.quat_adr + 4]
    moving = []
    for k, h in enumerate(world.moving):
        st = _obstacle_state(world, h, d.mocap_pos[h.mocap_id, :2].copy(), velocities[k].copy())
        moving.append(st)
    return Observation(
        time=float(d.time), position=d.qpos[a:a + 3].copy(), velocity=d.qvel[v:v + 3].copy(),
        yaw=yaw_of(q), goal=np.asarray(s.goal, dtype=float), goal_tolerance=goal_tolerance,
        arena=tuple(s.arena), altitude=s.altitude, quad_radius=world.quad_radius,
        obstacles=static_states + tuple(moving))


def _obstacle_state(world: World, h, position, velocity) -> ObstacleState:
    """Shape and size from the compiled model's geom, pose as given."""
    m = world.model
    g = h.geom_id
    size = m.geom_size[g]
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
        shape, radius, half = "cylinder", float(size[0]), (0.0, 0.0)
    else:
        shape, radius, half = "box", 0.0, (float(size[0]), float(size[1]))
    xmat = world.data.geom_xmat[g]
    yaw = math.atan2(xmat[3], xmat[0])
    return ObstacleState(name=h.spec.name, shape=shape, position=np.asarray(position, dtype=float),
                         velocity=np.asarray(velocity, dtype=float), radius=radius, half_size=half, yaw=yaw,
                         height=2.0 * float(size[2] if shape == "box" else size[1]), moving=h.mocap_id >= 0)


def run_episode(scenario: Scenario, planner: str | Planner, seed: int = 0,
                config: EpisodeConfig | None = None, planner_params: dict | None = None,
                observer=None) -> Episode:
    """Fly one episode and return its record. Never raises for what happens inside the episode.

    `observer`, if given, is shown the world and planner once (`on_start(world, planner)`), then
    planner ticks (`on_tick(t, obs, setpoint, debug)`) and events (`on_event(t, kind, text)`); it only
    reads, so a recorded episode is the same episode.
    """
    cfg = config or EpisodeConfig()
    planner_name = planner if isinstance(planner, str) else planner.name
    if isinstance(planner, str):
        planner = make_planner(planner, **(planner_params or {}))
    world = build_world(scenario)
    m, d = world.model, world.data
    dt = float(m.opt.timestep)
    ctl = Controller(m, body="quadrotor/quadrotor", actuators=world.actuators,
                     outer_rate=cfg.outer_rate, inner_rate=cfg.inner_rate)
    rng = np.random.default_rng(seed)

    s = scenario
    qa, va = world.qpos_adr, world.qvel_adr
    gyro_adr, quat_adr = world.gyro_adr, world.quat_adr
    tick_every = max(1, round(1.0 / (cfg.planner_rate * dt)))
    outer_every = ctl.outer_every
    tele_every = max(1, round(1.0 / (cfg.telemetry_rate * dt)))
    n_steps = int(math.ceil(s.time_limit / dt - 1e-9))

    static_states = tuple(_obstacle_state(world, h, np.array(h.spec.position, dtype=float), np.zeros(2))
                          for h in world.obstacles if h.mocap_id < 0)
    # Moving obstacles follow their motion spec as a function of sim time: evaluated for every physics
    # step at once. Mocap ids 0..k-1 are exactly the movers (they are the world's only mocap bodies).
    n_movers = len(world.moving)
    if [h.mocap_id for h in world.moving] != list(range(n_movers)):
        raise ValueError("moving obstacles are not the mocap bodies 0..k-1")
    track = world.obstacle_track(np.arange(n_steps + 1) * dt)
    mocap_xy = d.mocap_pos[:n_movers, :2]      # a view: assigning into it moves the bodies
    mover_vel = np.zeros((n_movers, 2))
    obstacle_geoms = [h.geom_id for h in world.obstacles]
    is_moving = [h.mocap_id >= 0 for h in world.obstacles]
    quad_geoms = world.quad_geoms
    geom_to_obstacle = world.geom_to_obstacle
    rotor_act = np.array([m.actuator_actadr[a] for a in world.actuators])
    # The four rotors are consecutive actuators with consecutive activations (one attached airframe):
    # plain slices then replace fancy indexing in the step loop.
    act0, ctrl0 = int(rotor_act[0]), int(world.actuators[0])
    if list(rotor_act) != list(range(act0, act0 + 4)) or world.actuators != list(range(ctrl0, ctrl0 + 4)):
        raise ValueError("rotor actuators are not contiguous")

    min_clear = [math.inf, math.inf]          # static, moving
    near: list[int] = []
    in_contact: set[int] = set()
    collisions = 0
    first_collision = None
    events: list[tuple[float, str, str]] = []
    tick_ms: list[float] = []
    effort = 0.0
    path_length = 0.0
    qpos, act = d.qpos, d.act
    x, y, z = qpos[qa:qa + 3].tolist()      # the quad's position, read once per step
    last_x, last_y = x, y
    gx, gy = s.goal
    gust = np.zeros(3)
    gust_decay = math.exp(-ctl.dt_outer / cfg.gust_tau)
    gust_kick = cfg.gust_std * math.sqrt(1.0 - gust_decay ** 2)
    tele = {k: [] for k in ("t", "pos", "quat", "vel", "vel_sp", "att_sp", "thrust", "movers")}

    def event(kind: str, text: str) -> None:
        now = step * dt
        events.append((now, kind, text))
        if observer is not None:
            observer.on_event(now, kind, text)

    if observer is not None:
        observer.on_start(world, planner)
    stepper = ctl.stepper(d, qa, va, quat_adr, gyro_adr, ctrl0)
    stepper.set_target(Target(z=s.altitude, yaw=s.start_heading, position=tuple(s.start)))
    cruising = False
    progress = deque()                        # (t, goal distance) at planner ticks during cruise
    status, message, error, t_goal = None, None, None, None
    step = 0
    event("takeoff", f"take-off from ({s.start[0]:.2f}, {s.start[1]:.2f}) to {s.altitude:.2f} m")

    wall0 = time.perf_counter()
    try:
        planner.reset(observe(world, s.goal_tolerance, mover_vel, static_states))
    except Exception as e:  # a planner that cannot even start is an episode error, not a crash
        status, error = "error", _one_line(e)
    while status is None:
        try:
            t = step * dt
            if n_movers:
                mocap_xy[:] = track[step]

            xy_dist = math.hypot(gx - x, gy - y)
            if xy_dist < s.goal_tolerance:
                t_goal = t
                raise _Terminal("success")
            if step >= n_steps:
                raise _Terminal("timeout", f"time limit {s.time_limit:g} s reached")

            if not cruising and abs(z - s.altitude) < cfg.takeoff_tolerance:
                cruising = True
                event("cruise", f"reached {s.altitude:.2f} m, planner {planner_name} takes over")
            if cruising and step % tick_every == 0:
                if n_movers and step:      # the velocity over the last physics step, as observed
                    mover_vel = (track[step] - track[step - 1]) / dt
                obs = observe(world, s.goal_tolerance, mover_vel, static_states)
                w0 = time.perf_counter()
                try:
                    sp = planner.plan(obs)
                except PlannerStuck as e:
                    raise _Terminal("stuck", _one_line(e)) from None
                tick_ms.append((time.perf_counter() - w0) * 1e3)
                if not isinstance(sp, Setpoint):
                    raise TypeError(f"planner returned {type(sp).__name__}, not a Setpoint")
                stepper.set_target(Target(z=s.altitude, yaw=s.start_heading, position=sp.position)
                                   if sp.position is not None
                                   else Target(z=s.altitude, yaw=s.start_heading, velocity=sp.velocity))
                if observer is not None:
                    observer.on_tick(t, obs, sp, planner.debug())
                progress.append((t, xy_dist))
                while progress and progress[0][0] < t - cfg.stuck_window:
                    old = progress.popleft()
                    if old[1] - xy_dist < cfg.stuck_progress:
                        raise _Terminal("stuck", f"less than {cfg.stuck_progress:g} m of progress towards "
                                                 f"the goal in {cfg.stuck_window:g} s")

            if step % outer_every == 0:
                gust = gust_decay * gust + gust_kick * rng.standard_normal(3)
                gust[2] = 0.0
                d.xfrc_applied[world.quad_body, 0:3] = gust
            if step % NEAR_EVERY == 0:
                _update_near(world, near, cfg.near_distance, obstacle_geoms, is_moving, min_clear)

            stepper.step()
            mujoco.mj_step(m, d)
            step += 1

            effort += sum(act[act0:act0 + 4].tolist()) * dt
            x, y, z = qpos[qa:qa + 3].tolist()
            path_length += math.hypot(x - last_x, y - last_y)
            last_x, last_y = x, y
            for i in near:
                c = mujoco.mj_geomDistance(m, d, world.quad_geom, obstacle_geoms[i], 10.0, None)
                k = 1 if is_moving[i] else 0
                if c < min_clear[k]:
                    min_clear[k] = c

            if d.ncon or in_contact:
                touching = _obstacle_contacts(d, quad_geoms, geom_to_obstacle) if d.ncon else set()
                for i in sorted(touching - in_contact):      # a new contact event per obstacle touched
                    collisions += 1
                    if first_collision is None:
                        name = world.obstacles[i].spec.name
                        first_collision = {"time": step * dt, "position": [x, y], "obstacle": name}
                        event("collision", f"hit {name} at ({x:.2f}, {y:.2f})")
                in_contact = touching
                if first_collision is not None and cfg.stop_on_collision:
                    raise _Terminal("collision")

            if step % tele_every == 0:
                _log(tele, d, world, qa, va, quat_adr, stepper, rotor_act)
            if step % DIVERGENCE_EVERY == 0:
                _check_divergence(d, qa, s)
        except _Terminal as term:
            status, message = term.status, term.message
        except Exception as e:  # a planner bug: recorded, the caller's sweep goes on
            status, error = "error", _one_line(e)
        if status is not None and first_collision is not None:
            # Flying on after a contact (stop_on_collision=False) ends later; the first event wins.
            status, message = "collision", f"contact with {first_collision['obstacle']}"
    wall = time.perf_counter() - wall0

    if status == "success":
        event("goal", f"goal reached at t = {t_goal:.2f} s")
    elif status in ("stuck", "timeout", "diverged", "error"):
        event(status, message or error or status)
    _log(tele, d, world, qa, va, quat_adr, stepper, rotor_act)

    record = episode_record(
        scenario=s, planner=planner_name, seed=seed, status=status, message=message, error=error,
        time_to_goal=t_goal, sim_time=step * dt, wall_time=wall, path_length=path_length,
        optimal_length=optimal_length(s, world.quad_radius),
        clearance_static=min_clear[0] if not all(is_moving) else None,
        clearance_moving=min_clear[1] if any(is_moving) else None,
        collisions=collisions, first_collision=first_collision, tick_ms=tick_ms, control_effort=effort,
        final_position=d.qpos[qa:qa + 3], goal=s.goal, config=asdict(cfg))
    telemetry = {k: np.asarray(v, dtype=float) for k, v in tele.items()}
    telemetry["movers"] = telemetry["movers"].reshape(len(tele["t"]), len(world.moving), 2)
    return Episode(record=record, telemetry=telemetry, events=events)


def _update_near(world, near, near_distance, geoms, is_moving, min_clear):
    """Every NEAR_EVERY steps: clearance to every obstacle, and which ones are near enough to be
    checked at every physics step (so that the minimum is exact where it matters)."""
    near.clear()
    m, d = world.model, world.data
    for i, g in enumerate(geoms):
        c = mujoco.mj_geomDistance(m, d, world.quad_geom, g, 10.0, None)
        k = 1 if is_moving[i] else 0
        if c < min_clear[k]:
            min_clear[k] = c
        if c < near_distance:
            near.append(i)


def _obstacle_contacts(d, quad_geoms, geom_to_obstacle) -> set[int]:
    """Indices of the obstacles the quad touches in the current contact list."""
    touching = set()
    pairs = d.contact.geom[:d.ncon]
    for g1, g2 in pairs:
        if g1 in quad_geoms and g2 in geom_to_obstacle:
            touching.add(geom_to_obstacle[g2])
        elif g2 in quad_geoms and g1 in geom_to_obstacle:
            touching.add(geom_to_obstacle[g1])
    return touching


def _check_divergence(d, qa: int, s: Scenario) -> None:
    """Non-finite state, MuJoCo warnings, flipped over, or out of the arena (every DIVERGENCE_EVERY steps)."""
    qpos = d.qpos[qa:qa + 7]
    if not (np.isfinite(qpos).all() and np.isfinite(d.qvel).all()):
        raise _Terminal("diverged", "non-finite state")
    warnings = d.warning.number
    if warnings.any():
        raise _Terminal("diverged", f"MuJoCo warning {mujoco.mjtWarning(int(np.argmax(warnings > 0))).name}")
    if tilt_of(qpos[3:7]) > math.pi / 2:
        raise _Terminal("diverged", "flipped over")
    x, y = qpos[0], qpos[1]
    if not (-1.0 <= x <= s.arena[0] + 1.0 and -1.0 <= y <= s.arena[1] + 1.0):
        raise _Terminal("diverged", f"left the arena at ({x:.2f}, {y:.2f})")


def _log(tele, d, world, qa, va, quat_adr, stepper, rotor_act) -> None:
    # Lists of floats: cheap to append at 50 Hz; turned into arrays once at the end of the episode.
    tele["t"].append(float(d.time))
    tele["pos"].append(d.qpos[qa:qa + 3].tolist())
    tele["quat"].append(d.sensordata[quat_adr:quat_adr + 4].tolist())
    tele["vel"].append(d.qvel[va:va + 3].tolist())
    tele["vel_sp"].append(stepper.last_vel_sp)
    tele["att_sp"].append(stepper.attitude_setpoint)
    tele["thrust"].append(d.act[rotor_act].tolist())
    tele["movers"].append([d.mocap_pos[h.mocap_id, :2].tolist() for h in world.moving])


def _one_line(e: BaseException) -> str:
    text = f"{type(e).__name__}: {e}" if not isinstance(e, PlannerStuck) else str(e)
    return " ".join(text.split())[:500]
