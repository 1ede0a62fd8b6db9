"""The compiled controller (quadplan/_fastctl.c) against the Python reference, to the last bit."""

import math

import mujoco
import numpy as np
import pytest

from quadplan.airframe import asset_path
from quadplan.control import Controller, Gains, Target, _fastctl

QUAT, GYRO = 6, 0    # sensordata addresses of body_quat and body_gyro in assets/scene.xml (checked below)


def test_the_fast_path_was_built():
    assert _fastctl is not None, "quadplan._fastctl did not build: is a C compiler installed?"


def test_sensor_addresses():
    m = mujoco.MjModel.from_xml_path(str(asset_path("scene.xml")))
    assert (m.sensor("body_quat").adr[0], m.sensor("body_gyro").adr[0]) == (QUAT, GYRO)


def flight(compiled: bool, targets, steps: int, gains=None, mass_scale=1.0):
    m = mujoco.MjModel.from_xml_path(str(asset_path("scene.xml")))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("hover").id)
    ctl = Controller(m, gains=gains)
    m.body_mass[m.body("quadrotor").id] *= mass_scale
    st = ctl.stepper(d, 0, 0, m.sensor("body_quat").adr[0], m.sensor("body_gyro").adr[0], 0, compiled=compiled)
    ctrls, sps = [], []
    for i in range(steps):
        if i in targets:
            st.set_target(targets[i])
        st.step()
        ctrls.append(d.ctrl.copy())
        if i % 7 == 0:
            sps.append((st.attitude_setpoint, st.last_vel_sp))
        mujoco.mj_step(m, d)
    return np.array(ctrls), sps, d.qpos.copy()


def random_targets(rng, steps):
    targets = {}
    for i in range(0, steps, 250):
        z = rng.uniform(0.5, 2.0)
        yaw = rng.uniform(-math.pi, math.pi)
        if rng.random() < 0.5:
            targets[i] = Target(z=z, yaw=yaw, position=tuple(rng.uniform(-8, 8, 2)))
        else:
            targets[i] = Target(z=z, yaw=yaw, velocity=tuple(rng.uniform(-6, 6, 2)))
    return targets


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_and_python_fly_the_same_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    targets = random_targets(rng, 3000)
    a = flight(True, targets, 3000)
    b = flight(False, targets, 3000)
    assert np.array_equal(a[0], b[0])          # every rotor thrust of every step, bit for bit
    assert a[1] == b[1]                        # attitude and velocity setpoints
    assert np.array_equal(a[2], b[2])
    # The targets were aggressive enough to saturate the mixer (the priority path is exercised).
    assert (a[0] >= 6.0033 - 1e-9).any() or (a[0] <= 1e-9).any()


def test_other_rates_gains_and_a_heavier_plant():
    rng = np.random.default_rng(5)
    targets = random_targets(rng, 2000)
    gains = Gains(kp_xy=2.5, kq_rp=10.0, tilt_max=math.radians(20.0), i_limit=0.5)
    m = mujoco.MjModel.from_xml_path(str(asset_path("scene.xml")))
    for outer, inner in [(50.0, 250.0), (100.0, 500.0)]:
        runs = []
        for compiled in (True, False):
            d = mujoco.MjData(m)
            mujoco.mj_resetDataKeyframe(m, d, 0)
            ctl = Controller(m, gains=gains, outer_rate=outer, inner_rate=inner, mass=0.9)
            st = ctl.stepper(d, 0, 0, QUAT, GYRO, 0, compiled=compiled)
            out = []
            for i in range(2000):
                if i in targets:
                    st.set_target(targets[i])
                st.step()
                out.append(d.ctrl.copy())
                mujoco.mj_step(m, d)
            runs.append(np.array(out))
        assert np.array_equal(runs[0], runs[1])


def test_bad_use_is_refused():
    m = mujoco.MjModel.from_xml_path(str(asset_path("scene.xml")))
    d = mujoco.MjData(m)
    ctl = Controller(m)
    st = ctl.stepper(d, 0, 0, QUAT, GYRO, 0, compiled=True)
    with pytest.raises(RuntimeError):
        st.step()                              # no target yet
    with pytest.raises(IndexError):
        ctl.stepper(d, 100, 0, QUAT, GYRO, 0, compiled=True)
    with pytest.raises(AttributeError):
        st.set_target(object())


@pytest.mark.parametrize("scenario, planner", [("paper-dynamic", "fcdapf"), ("slalom", "astar")])
def test_episodes_are_the_same_with_either_controller(monkeypatch, scenario, planner):
    from quadplan.metrics import WALL_CLOCK_KEYS
    from quadplan.scenario import load_scenario
    from quadplan.sim import run_episode

    s = load_scenario(scenario)
    fast = run_episode(s, planner, seed=3)
    monkeypatch.setenv("QUADPLAN_PURE_PYTHON", "1")
    slow = run_episode(s, planner, seed=3)
    strip = lambda r: {k: v for k, v in r.items() if k not in WALL_CLOCK_KEYS}  # noqa: E731
    assert strip(fast.record) == strip(slow.record)
    assert np.array_equal(fast.telemetry["thrust"], slow.telemetry["thrust"])
