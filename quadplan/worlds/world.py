"""Scenario -> MJCF -> compiled MuJoCo world, and the obstacles' prescribed motion.

The world is composed with `dm_control.mjcf`: an arena (floor, boundary markers), the quadrotor from
assets/quadrotor.xml attached at the start pose, static obstacles as world geoms and moving obstacles
as mocap bodies (kinematic: they push the quadrotor but are not pushed, and they do not collide with
static geometry). A 3-D world's obstacles sit at their own height, spheres are sphere geoms, and a
solid ceiling (`arena.ceiling`) is a thin slab whose contacts are collisions like an obstacle's. After
composition only the plain `mujoco` API is used, with ids resolved once.
"""

from __future__ import annotations

import copy
import functools
import math
import os
from dataclasses import dataclass

import mujoco
import numpy as np

from quadplan.flight.airframe import asset_path
from quadplan.worlds.scenario import Obstacle, Scenario

os.environ.setdefault("MUJOCO_GL", "disable")  # dm_control probes for a display on import
from dm_control import mjcf  # noqa: E402

QUAD = "quadrotor"          # the attached model's name: its elements are prefixed "quadrotor/"
FREEJOINT = "quadrotor-free"
GROUND_CLEARANCE = 0.045    # m: body origin height when resting on the floor (collision half-height 0.04)
OBSTACLE_RGBA = {False: (0.55, 0.55, 0.6, 1.0), True: (0.95, 0.75, 0.1, 1.0)}
CEILING = "ceiling"         # the solid ceiling's geom, and its name in a collision record
CEILING_THICKNESS = 0.05    # m, the slab above the arena's height


@dataclass
class ObstacleHandle:
    """One obstacle's spec and where it lives in the compiled model."""

    spec: Obstacle
    geom_id: int
    mocap_id: int          # -1 for static obstacles
    z: float               # centre height of its body


class World:
    """A compiled scenario: the MuJoCo model and data, and the ids the episode loop needs."""

    def __init__(self, scenario: Scenario, model: mujoco.MjModel):
        self.scenario = scenario
        self.model = model
        self.data = mujoco.MjData(model)
        m = model
        self.quad_body = m.body(f"{QUAD}/{QUAD}").id
        self.quad_geom = m.geom(f"{QUAD}/collision").id
        self.quad_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] == self.quad_body}
        self.actuators = [m.actuator(f"{QUAD}/rotor{i}").id for i in range(1, 5)]
        self.gyro_adr = int(m.sensor(f"{QUAD}/body_gyro").adr[0])
        self.quat_adr = int(m.sensor(f"{QUAD}/body_quat").adr[0])
        joint = m.joint(f"{QUAD}/{FREEJOINT}/").id
        self.qpos_adr = int(m.jnt_qposadr[joint])
        self.qvel_adr = int(m.jnt_dofadr[joint])
        self.quad_radius = float(m.geom_size[self.quad_geom, 0])
        # The collision cylinder's vertical half-extent (0.04 m): the quad is flat, not a ball.
        self.quad_half_height = float(m.geom_size[self.quad_geom, 1])
        self.obstacles: list[ObstacleHandle] = []
        for ob in scenario.obstacles:
            geom = m.geom(f"obstacle:{ob.name}").id
            mocap = int(m.body_mocapid[m.geom_bodyid[geom]]) if ob.moving else -1
            self.obstacles.append(ObstacleHandle(ob, geom, mocap, ob.center_z))
        self.moving = [h for h in self.obstacles if h.mocap_id >= 0]
        # What a contact can hit: the obstacles, then a solid ceiling (static, never observed as one).
        self.collision_geoms = [h.geom_id for h in self.obstacles]
        self.collision_names = [h.spec.name for h in self.obstacles]
        if scenario.ceiling:
            self.collision_geoms.append(m.geom(CEILING).id)
            self.collision_names.append(CEILING)
        self.geom_to_obstacle = {g: i for i, g in enumerate(self.collision_geoms)}
        self.reset()

    def reset(self) -> None:
        """Quad resting on the floor at the start pose, rotors idle, obstacles at their t = 0 poses."""
        m, d, s = self.model, self.data, self.scenario
        mujoco.mj_resetData(m, d)
        a = self.qpos_adr
        d.qpos[a:a + 3] = (s.start[0], s.start[1], GROUND_CLEARANCE)
        d.qpos[a + 3:a + 7] = (math.cos(s.start_heading / 2), 0.0, 0.0, math.sin(s.start_heading / 2))
        self.move_obstacles(0.0)
        mujoco.mj_forward(m, d)

    def obstacle_track(self, times) -> np.ndarray:
        """Centres (len(times), n_moving, 3) of the moving obstacles at the given times, in one
        vectorised evaluation of their motion specs (the episode loop precomputes its steps)."""
        times = np.asarray(times, dtype=float)
        if not self.moving:
            return np.zeros((len(times), 0, 3))
        return np.stack([np.asarray(h.spec.position3_at(times)) for h in self.moving], axis=1)

    def move_obstacles(self, t: float) -> None:
        """Put every moving obstacle where its motion spec says it is at sim time t."""
        mocap_pos = self.data.mocap_pos
        for h in self.moving:
            mocap_pos[h.mocap_id] = h.spec.position3_at(t)


def build_world(scenario: Scenario, wind=(0.0, 0.0)) -> World:
    """The scenario's world with a fresh MjData and a private copy of its compiled model.

    `wind` (m/s, horizontal): a steady wind through MuJoCo's fluid model (`compose_mjcf`)."""
    return World(scenario, copy.copy(_compiled(scenario, _wind(wind))))


def _wind(wind) -> tuple[float, float]:
    wx, wy = (float(v) for v in wind)
    return (wx, wy)


@functools.lru_cache(maxsize=64)
def _compiled(scenario: Scenario, wind: tuple[float, float] = (0.0, 0.0)) -> mujoco.MjModel:
    # Composing and compiling costs ~25 ms, as much as a short episode; a sweep flies every scenario
    # with every planner, so each process compiles a scenario once and copies the model (~0.2 ms).
    return mjcf.Physics.from_mjcf_model(compose_mjcf(scenario, wind)).model.ptr


AIR_DENSITY = 1.2           # kg/m^3, sea level
AIR_VISCOSITY = 1.8e-5      # Pa s


def compose_mjcf(scenario: Scenario, wind=(0.0, 0.0)) -> mjcf.RootElement:
    """The scenario as an MJCF model (also useful to save with `mjcf.export_with_assets`).

    A non-zero `wind` [x, y] m/s turns on MuJoCo's fluid model: `<option wind="x y 0" density="1.2"
    viscosity="1.8e-5"/>` and `fluidshape="ellipsoid"` on the airframe's collision geom (the one shape
    that envelops hull, arms and rotors; its ellipsoid is 0.27 x 0.27 x 0.04 m), so that the body
    takes the ellipsoid model's drag and lift from the relative wind instead of the inertia-box model.
    Moving obstacles are mocap bodies (no degrees of freedom): the air moves nothing else. Without
    wind nothing of this is written, so calm worlds are exactly what they were."""
    wx, wy = _wind(wind)
    sx, sy = scenario.arena
    root = mjcf.RootElement(model=scenario.name)
    root.compiler.angle = "radian"
    root.option.timestep = 0.002
    root.option.integrator = "Euler"
    root.statistic.center = (sx / 2, sy / 2, 1.0)
    root.statistic.extent = max(sx, sy)
    root.visual.headlight.diffuse = (0.6, 0.6, 0.6)
    root.visual.headlight.ambient = (0.3, 0.3, 0.3)
    root.asset.add("texture", name="grid", type="2d", builtin="checker", width=256, height=256,
                   rgb1=(0.22, 0.3, 0.36), rgb2=(0.18, 0.25, 0.3), mark="edge", markrgb=(0.5, 0.55, 0.6))
    root.asset.add("material", name="floor", texture="grid", texrepeat=(sx, sy), texuniform=False)
    root.worldbody.add("light", pos=(sx / 2, sy / 2, 6.0), dir=(0, 0, -1), directional=True)
    root.worldbody.add("geom", name="floor", type="plane", size=(sx / 2 + 1, sy / 2 + 1, 0.05),
                       pos=(sx / 2, sy / 2, 0), material="floor")
    # Boundary markers: visual only, the planners keep the quad inside the arena.
    for i, (cx, cy, hx, hy) in enumerate([(sx / 2, 0, sx / 2, 0.02), (sx / 2, sy, sx / 2, 0.02),
                                          (0, sy / 2, 0.02, sy / 2), (sx, sy / 2, 0.02, sy / 2)]):
        root.worldbody.add("geom", name=f"boundary-{i}", type="box", size=(hx, hy, 0.02), pos=(cx, cy, 0.02),
                           contype=0, conaffinity=0, rgba=(0.9, 0.9, 0.9, 1))
    gx, gy = scenario.goal
    if scenario.goal_z is None:   # reached horizontally: a disc on the floor
        root.worldbody.add("site", name="goal", type="cylinder", size=(scenario.goal_tolerance, 0.005),
                           pos=(gx, gy, 0.005), rgba=(0.1, 0.9, 0.2, 0.5))
    else:                         # reached in 3-D: the ball it is reached in
        root.worldbody.add("site", name="goal", type="sphere", size=(scenario.goal_tolerance,),
                           pos=(gx, gy, scenario.goal_z), rgba=(0.1, 0.9, 0.2, 0.4))
    if scenario.ceiling:
        root.worldbody.add("geom", name=CEILING, type="box", size=(sx / 2 + 1, sy / 2 + 1, CEILING_THICKNESS / 2),
                           pos=(sx / 2, sy / 2, scenario.arena_height + CEILING_THICKNESS / 2),
                           rgba=(0.7, 0.8, 0.9, 0.15), contype=1, conaffinity=1)

    quad = mjcf.from_path(str(asset_path()))
    # The free joint moves to the attachment frame (it must be top level) and the airframe body sits
    # at the frame's origin, so the joint's qpos is the airframe's pose.
    quad.find("joint", "root").remove()
    quad.find("body", QUAD).pos = (0.0, 0.0, 0.0)
    for key in quad.keyframe.all_children():
        key.remove()
    if wx or wy:
        root.option.wind = (wx, wy, 0.0)
        for model in (root, quad):       # the airframe's own option says still air: they must agree
            model.option.density = AIR_DENSITY
            model.option.viscosity = AIR_VISCOSITY
        quad.find("geom", "collision").fluidshape = "ellipsoid"
    frame = root.worldbody.attach(quad)
    frame.add("freejoint", name=FREEJOINT)

    for ob in scenario.obstacles:
        _add_obstacle(root, ob)
    return root


def _add_obstacle(root: mjcf.RootElement, ob: Obstacle) -> None:
    h = ob.height / 2.0
    if ob.shape == "cylinder":
        geom = dict(type="cylinder", size=(ob.radius, h))
    elif ob.shape == "sphere":
        geom = dict(type="sphere", size=(ob.radius,))
    else:
        geom = dict(type="box", size=(ob.size[0] / 2, ob.size[1] / 2, h))
    geom.update(name=f"obstacle:{ob.name}", rgba=OBSTACLE_RGBA[ob.moving], contype=1, conaffinity=1)
    quat = (math.cos(ob.yaw / 2), 0.0, 0.0, math.sin(ob.yaw / 2))
    pos = ob.origin
    if ob.moving:
        body = root.worldbody.add("body", name=f"mover:{ob.name}", mocap=True, pos=pos, quat=quat)
        body.add("geom", **geom)
    else:
        root.worldbody.add("geom", pos=pos, quat=quat, **geom)

