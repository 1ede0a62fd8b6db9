"""The cascaded controller, flown in MuJoCo through the four actuators."""

import math

import mujoco
import numpy as np
import pytest

from quadplan.airframe import asset_path
from quadplan.control import Controller, Gains, Target, allocation_matrix, tilt_of, wrap_angle, yaw_of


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
