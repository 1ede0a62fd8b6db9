"""The airframe MJCF flown through its actuators: structure, robustness, hover, yaw, allocation, lag.

Parameters are read from the compiled model wherever the test is about behaviour, and compared with
the RotorS values (assets/README.md) only where the test is about the values themselves.
"""

import mujoco
import numpy as np
import pytest

from quadplan.flight.airframe import QUAD_RADIUS, asset_path

# RotorS hummingbird.xacro
MOTOR_CONSTANT = 8.54858e-06  # kg m / s^2 (thrust per (rad/s)^2)
MAX_ROT_VELOCITY = 838.0  # rad/s
MOMENT_CONSTANT = 0.016  # m
TIME_CONSTANT_UP = 0.0125  # s
ARM = 0.17  # m
ROTOR_RADIUS = 0.1  # m


def _load(name: str = "quadrotor.xml") -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(asset_path(name)))
    return model, mujoco.MjData(model)


def _reset_hover(model, data) -> None:
    mujoco.mj_resetDataKeyframe(model, data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "hover"))


def _hover_thrust(model) -> float:
    """N per rotor: the four rotors share m g equally (symmetric X layout)."""
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "quadrotor")
    return float(model.body_mass[bid] * -model.opt.gravity[2] / 4)


def _site_pos(model, i: int) -> np.ndarray:
    return model.site_pos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"thrust{i}")]


def _tilt(quat: np.ndarray) -> float:
    """rad: angle between body z and world z (roll and pitch combined)."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, quat)
    return float(np.arccos(np.clip(mat[8], -1.0, 1.0)))


def _warnings(data) -> list[int]:
    return [int(w.number) for w in data.warning]


@pytest.mark.parametrize("name", ["quadrotor.xml", "scene.xml"])
def test_model_structure(name):
    model, _ = _load(name)
    assert model.nu == 4
    hi = MOTOR_CONSTANT * MAX_ROT_VELOCITY**2
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 0], 0.0)
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], hi, rtol=5e-5)  # MJCF rounds to 6.0033 N
    assert np.all(model.actuator_ctrllimited)
    for a in range(model.nu):
        assert int(model.actuator_dyntype[a]) == int(mujoco.mjtDyn.mjDYN_FILTER)
        assert int(model.actuator_gaintype[a]) == int(mujoco.mjtGain.mjGAIN_FIXED)
        assert int(model.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_NONE)
    np.testing.assert_allclose(model.actuator_dynprm[:, 0], TIME_CONSTANT_UP)
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], 1.0)
    np.testing.assert_allclose(np.abs(model.actuator_gear[:, 5]), MOMENT_CONSTANT)
    np.testing.assert_allclose(model.actuator_gear[:, 2], 1.0)
    assert model.opt.timestep == pytest.approx(0.002)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "hover") >= 0
    for sensor, kind in [
        ("body_gyro", mujoco.mjtSensor.mjSENS_GYRO),
        ("body_linacc", mujoco.mjtSensor.mjSENS_ACCELEROMETER),
        ("body_quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT),
    ]:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, sensor)
        assert sid >= 0 and int(model.sensor_type[sid]) == int(kind)


def test_geometry_matches_rotors():
    model, _ = _load()
    for i in range(1, 5):
        assert np.linalg.norm(_site_pos(model, i)[:2]) == pytest.approx(ARM, abs=1e-4)
    assert pytest.approx(ARM + ROTOR_RADIUS) == QUAD_RADIUS
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "quadrotor")
    assert model.body_mass[bid] == pytest.approx(0.68)
    np.testing.assert_allclose(model.body_inertia[bid], [0.007, 0.007, 0.012])
    # Keyframe carries the hover thrust in both ctrl and act (no start-up transient).
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "hover")
    np.testing.assert_allclose(model.key_ctrl[key], _hover_thrust(model), rtol=1e-6)
    np.testing.assert_allclose(model.key_act[key], _hover_thrust(model), rtol=1e-6)


@pytest.mark.parametrize("name", ["quadrotor.xml", "scene.xml"])
def test_random_controls_raise_no_warning(name):
    model, data = _load(name)
    _reset_hover(model, data)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for _ in range(round(2.0 / model.opt.timestep)):
        data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert _warnings(data) == [0] * len(data.warning)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel)) and np.all(np.isfinite(data.act))


def test_hover_holds_position():
    model, data = _load()
    _reset_hover(model, data)
    start = data.qpos[:3].copy()
    data.ctrl[:] = _hover_thrust(model)
    drift = 0.0
    for _ in range(round(5.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        drift = max(drift, float(np.linalg.norm(data.qpos[:3] - start)))
    assert drift < 1e-3
    assert _tilt(data.qpos[3:7]) < 1e-9


def test_pure_yaw_differential():
    model, data = _load()
    _reset_hover(model, data)
    yaw_gear = model.actuator_gear[:, 5]
    delta = 0.5 * np.sign(yaw_gear)  # CW pair (+k_m) up, CCW pair (-k_m) down; collective unchanged
    assert delta.sum() == 0.0
    data.ctrl[:] = _hover_thrust(model) + delta
    max_tilt = 0.0
    for _ in range(round(1.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        max_tilt = max(max_tilt, _tilt(data.qpos[3:7]))
    w, _, _, z = data.qpos[3:7]
    yaw = 2.0 * np.arctan2(z, w)
    predicted = np.sign(yaw_gear @ delta)
    assert predicted > 0  # CW rotors' reaction torque is +z: the craft turns CCW, seen from above
    assert np.sign(yaw) == predicted and np.sign(data.qvel[5]) == predicted
    assert abs(yaw) > np.radians(10.0)
    assert max_tilt < np.radians(0.5)


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_single_rotor_allocation(rotor):
    """One rotor at a thrust inside ctrlrange: torque signs from its position and gear."""
    model, data = _load()
    _reset_hover(model, data)  # level attitude: world and body axes coincide
    thrust = 1.0
    assert model.actuator_ctrlrange[rotor - 1, 0] < thrust < model.actuator_ctrlrange[rotor - 1, 1]
    data.ctrl[:] = 0.0
    data.act[:] = 0.0
    data.ctrl[rotor - 1] = thrust
    data.act[rotor - 1] = thrust  # force comes from act (the filter state), not ctrl
    mujoco.mj_forward(model, data)
    assert data.actuator_force[rotor - 1] == pytest.approx(thrust)
    x, y, _ = _site_pos(model, rotor)
    force, torque = data.qfrc_actuator[:3], data.qfrc_actuator[3:6]
    np.testing.assert_allclose(force, [0.0, 0.0, thrust], atol=1e-12)
    assert np.sign(torque[0]) == np.sign(y)  # lift on the left (+y) rolls right-side-down: +x torque
    assert np.sign(torque[1]) == -np.sign(x)  # lift at the front (+x) pitches nose up: -y torque
    np.testing.assert_allclose(torque[:2], [y * thrust, -x * thrust], atol=1e-12)
    assert torque[2] == pytest.approx(model.actuator_gear[rotor - 1, 5] * thrust)


def test_same_spin_on_a_diagonal():
    """Rotors with equal yaw gear sign sit opposite each other, or yaw would couple into roll/pitch."""
    model, _ = _load()
    gear = model.actuator_gear[:, 5]
    for i in range(4):
        for j in range(i + 1, 4):
            if np.sign(gear[i]) == np.sign(gear[j]):
                np.testing.assert_allclose(_site_pos(model, i + 1)[:2], -_site_pos(model, j + 1)[:2])


def test_motor_lag_time_constant():
    """After a step in ctrl the thrust (act) passes 63 % of the step one time constant later."""
    model, data = _load()
    _reset_hover(model, data)
    tau, dt = model.actuator_dynprm[0, 0], model.opt.timestep
    c0 = _hover_thrust(model)
    c1 = 4.0
    data.ctrl[:] = c1
    target = c0 + (1.0 - np.exp(-1.0)) * (c1 - c0)
    steps = 0
    while data.act[0] < target:
        previous = data.act.copy()
        mujoco.mj_step(model, data)
        steps += 1
        assert steps < 1000
        # The force applied during a step is the thrust at its start (actearly off).
        np.testing.assert_allclose(data.actuator_force, previous)
        if steps == 1:  # Euler integrator: the "filter" state advances by one explicit Euler step
            np.testing.assert_allclose(data.act, c0 + dt / tau * (c1 - c0))
    assert abs(steps - tau / dt) <= 2.0
