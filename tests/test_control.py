"""The cascaded controller, flown in MuJoCo through the four actuators."""

import math

import mujoco
import numpy as np
import pytest

from quadplan.flight.airframe import asset_path
from quadplan.flight.control import Controller, Gains, Target, allocation_matrix, tilt_of, wrap_angle, yaw_of


@pytest.fixture()
def scene():
    m = mujoco.MjModel.from_xml_path(str(asset_path("scene.xml")))
    return m, mujoco.MjData(m)


def fly(scene, target_fn, duration, mass_scale=1.0, **controller_args):
    """Fly from the hover keyframe; returns columns t, x, y, z, vx, vy, vz, tilt, yaw, ctrl1..4."""
    m, d = scene
    mujoco.mj_resetDataKeyframe(m, d, m.key("hover").id)
    ctl = Controller(m, **controller_args)  # built before the mass change: it believes the nominal mass
    body = m.body("quadrotor").id
    m.body_mass[body] *= mass_scale
    gyro = m.sensor("body_gyro").adr[0]
    rows = []
    for _ in range(round(duration / m.opt.timestep)):
        d.ctrl[:] = ctl.update(d.qpos[0:3], d.qvel[0:3], d.qpos[3:7], d.sensordata[gyro:gyro + 3],
                               target_fn(d.time))
        mujoco.mj_step(m, d)
        q = d.qpos[3:7]
        rows.append((d.time, *d.qpos[0:3], *d.qvel[0:3], tilt_of(q), yaw_of(q), *d.ctrl))
    assert not any(w.number for w in d.warning)
    return np.array(rows)


def test_allocation_comes_from_the_model(scene):
    m, _ = scene
    body = m.body("quadrotor").id
    A = allocation_matrix(m, body, range(4))
    np.testing.assert_allclose(A[0], 1.0)                       # each rotor pushes along body z
    arm = np.hypot(*m.site("thrust1").pos[:2])
    np.testing.assert_allclose(np.abs(A[1:3]), arm / math.sqrt(2), rtol=1e-9)
    np.testing.assert_allclose(np.abs(A[3]), 0.016)             # the gear's yaw moment
    assert A[3, 0] == A[3, 1] and A[3, 2] == A[3, 3] and A[3, 0] == -A[3, 2]  # same spin on a diagonal
    assert abs(np.linalg.det(A)) > 1e-6


def test_hover_drifts_under_1cm(scene):
    log = fly(scene, lambda t: Target(z=1.0, position=(0.0, 0.0)), 10.0)
    assert np.abs(log[:, 1:4] - [0.0, 0.0, 1.0]).max() < 0.01


def test_step_in_x_settles(scene):
    log = fly(scene, lambda t: Target(z=1.0, position=(2.0, 0.0)), 6.0)
    t, x, z = log[:, 0], log[:, 1], log[:, 3]
    outside = np.nonzero(np.abs(x - 2.0) > 0.05)[0]
    assert t[outside[-1]] < 3.0                                 # settles within 5 cm in under 3 s
    assert (x.max() - 2.0) / 2.0 < 0.10                         # under 10 % overshoot
    assert np.abs(z - 1.0).max() < 0.05


def test_heading_mode_reaches_speed(scene):
    theta = math.radians(30.0)
    log = fly(scene, lambda t: Target.heading(theta, 1.0, 1.0), 3.0)
    at2 = log[log[:, 0] <= 2.0][-1]
    speed = math.hypot(at2[4], at2[5])
    assert abs(speed - 1.0) < 0.05
    assert abs(wrap_angle(math.atan2(at2[5], at2[4]) - theta)) < math.radians(3)
    assert np.abs(log[:, 3] - 1.0).max() < 0.05


def test_heading_reversal_holds_altitude(scene):
    log = fly(scene, lambda t: Target.heading(0.0 if t < 3.0 else math.pi, 1.0, 1.0), 7.0)
    assert log[-1, 4] < -0.9                                    # it did reverse
    assert (1.0 - log[:, 3]).max() < 0.10


def yaw_step(scene, a, b):
    log = fly(scene, lambda t: Target(z=1.0, position=(0.0, 0.0), yaw=a if t < 3.0 else b), 6.0)
    after = log[log[:, 0] >= 3.0]
    ctrl = after[:, 9:13]
    return np.unwrap(after[:, 8]), (ctrl.max(axis=1) - ctrl.min(axis=1)).max()


def test_yaw_through_180_turns_the_short_way(scene):
    a, b = math.radians(170.0), math.radians(-170.0)
    travelled, spread = yaw_step(scene, a, b)
    assert abs(travelled[-1] - travelled[0] - math.radians(20.0)) < math.radians(1.0)   # +20, not -340
    assert np.diff(travelled).min() > -1e-3                     # never swings the long way
    assert abs(wrap_angle(travelled[-1] - b)) < math.radians(1.0)
    # No torque spike: the rotor differential is that of the same 20 deg step away from the wrap.
    _, spread_ref = yaw_step(scene, math.radians(10.0), math.radians(30.0))
    assert spread < 1.05 * spread_ref


def test_heavier_plant_holds_altitude(scene):
    log = fly(scene, lambda t: Target(z=1.0, position=(0.0, 0.0)), 6.0, mass_scale=1.3)
    assert np.abs(log[log[:, 0] >= 3.0, 3] - 1.0).max() < 0.05


@pytest.mark.parametrize("target", [Target(z=1.0, position=(100.0, 100.0)),
                                    Target(z=1.0, velocity=(10.0, -8.0))])
def test_aggressive_command_respects_the_tilt_limit(scene, target):
    gains = Gains()
    log = fly(scene, lambda t: target, 3.0, gains=gains)
    assert log[:, 7].max() <= gains.tilt_max
    assert log[:, 7].max() > 0.8 * gains.tilt_max               # it was pushed to the limit


def test_rates_are_configurable(scene):
    m, _ = scene
    ctl = Controller(m, outer_rate=50.0, inner_rate=250.0)
    assert (ctl.outer_every, ctl.inner_every) == (10, 2)
    log = fly(scene, lambda t: Target(z=1.0, position=(1.0, 0.0)), 4.0, outer_rate=50.0, inner_rate=250.0)
    assert abs(log[-1, 1] - 1.0) < 0.05


def fly_from_yaw(scene, yaw, target, duration):
    """Like fly, from the hover keyframe turned to heading `yaw`; `target` a Target."""
    m, d = scene
    mujoco.mj_resetDataKeyframe(m, d, m.key("hover").id)
    d.qpos[3:7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    mujoco.mj_forward(m, d)
    ctl = Controller(m)
    gyro = m.sensor("body_gyro").adr[0]
    rows = []
    for _ in range(round(duration / m.opt.timestep)):
        d.ctrl[:] = ctl.update(d.qpos[0:3], d.qvel[0:3], d.qpos[3:7], d.sensordata[gyro:gyro + 3], target)
        mujoco.mj_step(m, d)
        rows.append((d.time, *d.qpos[0:3], yaw_of(d.qpos[3:7])))
    return np.array(rows)


@pytest.mark.parametrize("yaw", [math.radians(60.0), math.radians(-135.0), math.radians(180.0)])
def test_a_translation_at_a_yaw_offset_flies_the_straight_line(scene, yaw):
    # Independent expectations, whatever the heading: a position step is flown along the straight line
    # from start to goal (the airframe is symmetric, the gains equal in x and y), it settles on the goal,
    # the heading is held (yaw, the mixer's last priority, may give way a little), and the world-frame
    # path is the one flown at heading 0. A sign error in a
    # cross term of the attitude error (which vanishes at yaw 0) turns the thrust the wrong way and
    # fails all four.
    goal = np.array([1.5, -1.0])
    log = fly_from_yaw(scene, yaw, Target(z=1.0, yaw=yaw, position=tuple(goal)), 5.0)
    xy = log[:, 1:3]
    along = goal / np.linalg.norm(goal)
    off_line = np.abs(xy[:, 0] * along[1] - xy[:, 1] * along[0])
    assert off_line.max() < 0.02
    assert np.linalg.norm(xy[-1] - goal) < 0.02 and abs(log[-1, 3] - 1.0) < 0.02
    yaw_error = np.abs([wrap_angle(a - yaw) for a in log[:, 4]])
    assert yaw_error.max() < math.radians(6.0) and yaw_error[-1] < math.radians(0.5)   # yaw gives way first
    reference = fly_from_yaw(scene, 0.0, Target(z=1.0, yaw=0.0, position=tuple(goal)), 5.0)
    assert np.abs(xy - reference[:, 1:3]).max() < 0.01


def test_the_attitude_error_is_the_rotation_from_the_body_to_the_setpoint(scene):
    # Independent of the controller's quaternion algebra: scipy's rotation q^-1 * q_d (the short way).
    # From rest and zero integrals, one inner update commands body rates 2 kq * e (vector part of the
    # error) and torques J (kw w + ki w dt); the torques are read back through the allocation matrix.
    from scipy.spatial.transform import Rotation

    m, _ = scene
    ctl = Controller(m)
    g, (ix, iy, iz) = ctl.gains, ctl.inertia
    rng = np.random.default_rng(1)
    for _ in range(50):
        body = Rotation.random(random_state=rng)
        turn = Rotation.from_rotvec(rng.uniform(-0.15, 0.15, 3))
        wxyz = lambda r: np.roll(r.as_quat(), 1)  # noqa: E731 - scipy is x-y-z-w
        ctl.reset()
        ctl._qd = tuple(wxyz(body * turn))
        ctl._inner(tuple(wxyz(body)), (0.0, 0.0, 0.0))
        _, tx, ty, tz = ctl.A @ np.array(ctl._cmd)
        e = (body.inv() * (body * turn)).as_quat()
        e = e[:3] * np.sign(e[3])
        rates = np.array([2 * g.kq_rp * e[0], 2 * g.kq_rp * e[1], 2 * g.kq_yaw * e[2]])
        gain = np.array([g.kw_rp + g.ki_w_rp * ctl.dt_inner] * 2 + [g.kw_yaw + g.ki_w_yaw * ctl.dt_inner])
        np.testing.assert_allclose([tx, ty, tz], np.array([ix, iy, iz]) * gain * rates, rtol=1e-6, atol=1e-12)
