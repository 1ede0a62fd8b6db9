"""The compiled controller (quadplan/_fastctl.c) against the Python reference, to the last bit."""

import math

import mujoco
import numpy as np
import pytest

from quadplan.airframe import asset_path
from quadplan.control import Controller, Gains, Target, _fastctl
from quadplan.planners import Planner, Setpoint

QUAT, GYRO = 6, 0    # sensordata addresses of body_quat and body_gyro in assets/scene.xml (checked below)


def test_the_fast_path_was_built():
    assert _fastctl is not None, "quadplan._fastctl did not build: is a C compiler installed?"


def test_sensor_addresses():
    m = mujoco.MjModel.from_xml_path(str(asset_path("scene.xml")))
    assert (m.sensor("body_quat").adr[0], m.sensor("body_gyro").adr[0]) == (QUAT, GYRO)


def flight(compiled: bool, targets, steps: int, gains=None, mass_scale=1.0, wind=None):
    m = mujoco.MjModel.from_xml_path(str(asset_path("scene.xml")))
    if wind is not None:                 # a steady wind through MuJoCo's fluid model (the inertia-box drag)
        m.opt.wind[:2], m.opt.density = wind, 1.2
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("hover").id)
    ctl = Controller(m, gains=gains)
    m.body_mass[m.body("quadrotor").id] *= mass_scale
    st = ctl.stepper(d, 0, 0, m.sensor("body_quat").adr[0], m.sensor("body_gyro").adr[0], 0, compiled=compiled)
    ctrls, sps, iv_max = [], [], 0.0
    for i in range(steps):
        if i in targets:
            st.set_target(targets[i])
        st.step()
        ctrls.append(d.ctrl.copy())
        if i % 7 == 0:
            sps.append((st.attitude_setpoint, st.last_vel_sp))
        if not compiled:                 # the largest horizontal velocity integral (the Python state)
            iv_max = max(iv_max, abs(ctl._iv[0]), abs(ctl._iv[1]))
        mujoco.mj_step(m, d)
    return np.array(ctrls), sps, d.qpos.copy(), iv_max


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


def test_the_wind_hold_is_the_same_compiled():
    """In a strong wind the horizontal integrals pass the calm bound i_limit (the wind hold), and the
    aggressive targets clip the tilt cone with them beyond it (the anti-windup freeze): to the bit."""
    rng = np.random.default_rng(7)
    targets = random_targets(rng, 4000)
    for i in range(0, 4000, 1000):           # holds long enough for the integrals to build up
        targets[i] = Target(z=1.0, position=(0.0, 0.0))
    a = flight(True, targets, 4000, wind=(5.0, -3.0))
    b = flight(False, targets, 4000, wind=(5.0, -3.0))
    assert np.array_equal(a[0], b[0]) and a[1] == b[1] and np.array_equal(a[2], b[2])
    assert b[3] > Gains().i_limit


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


def test_the_compiled_segment_was_built_and_bound():
    from quadplan import sim

    assert mujoco.mj_version() == _fastctl.MJ_VERSION_HEADER
    assert sim._CSegment is not None, "quadplan._fastctl was built without MuJoCo's headers, or did not bind"


def fly_both(scenario, planner, seed=3, **config):
    """The same episode flown by the compiled segment and controller, and by the pure-Python ones
    (each forced explicitly, whatever QUADPLAN_PURE_PYTHON says)."""
    from quadplan.sim import EpisodeConfig, run_episode

    cfg = EpisodeConfig(**config)
    return (run_episode(scenario, planner, seed=seed, config=cfg, compiled=True),
            run_episode(scenario, planner, seed=seed, config=cfg, compiled=False))


def assert_same_episode(a, b):
    from quadplan.metrics import WALL_CLOCK_KEYS

    strip = lambda r: {k: v for k, v in r.items() if k not in WALL_CLOCK_KEYS}  # noqa: E731
    assert strip(a.record) == strip(b.record)                  # every float to the bit
    assert a.telemetry.keys() == b.telemetry.keys()
    for k in a.telemetry:
        assert a.telemetry[k].shape == b.telemetry[k].shape and np.array_equal(a.telemetry[k], b.telemetry[k]), k
    assert a.events == b.events


@pytest.mark.parametrize("scenario, planner, seed", [
    ("paper-dynamic", "fcdapf", 3), ("slalom", "astar", 3), ("paper-static", "straight", 0),   # collision
    ("head-on", "vo", 2), ("u-trap", "apf", 1), ("swarm:4", "fcdapf", 0), ("crossing:2", "dstar-lite", 1),
])
def test_episodes_are_the_same_with_the_compiled_segment_and_in_pure_python(monkeypatch, scenario, planner, seed):
    from quadplan.scenario import load_scenario

    monkeypatch.delenv("QUADPLAN_PURE_PYTHON", raising=False)
    a, b = fly_both(load_scenario(scenario), planner, seed)
    assert_same_episode(a, b)
    monkeypatch.setenv("QUADPLAN_PURE_PYTHON", "1")            # the explicit choice wins over the variable
    c, _ = fly_both(load_scenario(scenario), planner, seed)
    assert_same_episode(a, c)


class Hold(Planner):
    name = "test-hold"
    description = "holds the start (tests)"

    def reset(self, obs):
        self.home = tuple(obs.xy)

    def plan(self, obs):
        return Setpoint(position=self.home)


class Away(Planner):
    name = "test-away"
    description = "flies off the arena (tests)"

    def plan(self, obs):
        return Setpoint.heading(math.pi, 2.0)


def test_the_segments_agree_on_every_status():
    from quadplan.scenario import parse_scenario

    def world(obstacles=(), goal=(9.0, 5.0), **top):
        return parse_scenario({"name": "t", "arena": {"size": [10.0, 10.0]}, "start": {"position": [1.0, 5.0]},
                               "goal": {"position": list(goal)}, "obstacles": list(obstacles), **top}, "test")

    pillars = [{"name": f"p{i}", "shape": "cylinder", "position": [x, 5.0], "radius": 0.3}
               for i, x in enumerate([3.5, 6.5])]
    mover = {"name": "m", "shape": "box", "position": [5.0, 1.0], "size": [0.6, 0.4], "yaw": 0.3,
             "motion": {"kind": "waypoints", "points": [[5.0, 9.0]], "speed": 0.8}}
    cases = [
        (world(), "straight", {}),                                                  # success
        (world(pillars), "straight", {}),                                           # collision
        (world(pillars, time_limit=25.0), "straight", {"stop_on_collision": False}),  # contact events
        (world([mover], time_limit=4.0), "straight", {}),                            # timeout, a mover
        (world(), Away(), {}),                                                      # diverged: left the arena
        (world([mover]), Hold(), {"gust_std": 0.3}),                                # stuck, or hit by the mover
    ]
    statuses = set()
    for scenario, planner, config in cases:
        a, b = fly_both(scenario, planner, seed=5, **config)
        assert_same_episode(a, b)
        statuses.add(a.record["status"])
    assert {"success", "collision", "timeout", "diverged"} <= statuses
