"""The compiled controller (quadplan/flight/_fastctl.c) against the Python reference, to the last bit."""

import math

import mujoco
import numpy as np
import pytest

from quadplan.flight.airframe import asset_path
from quadplan.flight.control import Controller, Gains, Target, _fastctl
from quadplan.planners import Planner, Setpoint

QUAT, GYRO = 6, 0    # sensordata addresses of body_quat and body_gyro in assets/scene.xml (checked below)


def test_the_fast_path_was_built():
    assert _fastctl is not None, "quadplan.flight._fastctl did not build: is a C compiler installed?"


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
    from quadplan.flight import sim

    assert mujoco.mj_version() == _fastctl.MJ_VERSION_HEADER
    assert sim._CSegment is not None, "quadplan.flight._fastctl was built without MuJoCo's headers, or did not bind"


def fly_both(scenario, planner, seed=3, **config):
    """The same episode flown by the compiled segment and controller, and by the pure-Python ones
    (each forced explicitly, whatever the process's backend)."""
    from quadplan.flight.sim import EpisodeConfig, run_episode

    cfg = EpisodeConfig(**config)
    return (run_episode(scenario, planner, seed=seed, config=cfg, compiled=True),
            run_episode(scenario, planner, seed=seed, config=cfg, compiled=False))


def assert_same_episode(a, b):
    from quadplan.flight.metrics import WALL_CLOCK_KEYS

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
    from quadplan import kernels
    from quadplan.worlds.scenario import load_scenario

    a, b = fly_both(load_scenario(scenario), planner, seed)
    assert_same_episode(a, b)
    monkeypatch.setattr(kernels, "BACKEND", "python")         # the explicit choice wins over the backend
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
    from quadplan.worlds.scenario import parse_scenario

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


# --------------------------------------------------------------------------- the layout and the switch

def test_the_header_is_generated_from_the_layout():
    from quadplan.flight import segment_layout

    assert segment_layout.HEADER.read_text() == segment_layout.header(), \
        "quadplan/flight/_segment_layout.h is stale: python -m quadplan.flight.segment_layout"
    assert _fastctl.LAYOUT_DIGEST == segment_layout.DIGEST          # the build is of this layout
    assert segment_layout.layout() == _fastctl.LAYOUT                # C's sizeof / offsetof, ctypes' too
    assert segment_layout.layout()["SegmentConfig"][1]["goal"] == 13 * 8   # 12 int64, dt, then the goal
    assert "double ainv[16];" in segment_layout.header() and "int64_t n_movers;" in segment_layout.header()


def test_structures_are_filled_by_name_and_checked_by_size():
    from quadplan.flight import segment_layout

    with pytest.raises(TypeError, match=r"missing \['dt'\]"):
        segment_layout.pack(segment_layout.SegmentConfig, **{n: 0 for n, _ in segment_layout.SegmentConfig._fields_
                                                              if n != "dt"})
    with pytest.raises(TypeError, match=r"unknown \['speed'\]"):
        segment_layout.pack(segment_layout.TelemetryRow, speed=1.0,
                            **{n: 0 for n, _ in segment_layout.TelemetryRow._fields_})
    m = mujoco.MjModel.from_xml_path(str(asset_path("scene.xml")))
    d = mujoco.MjData(m)
    with pytest.raises(TypeError, match="params: expected"):       # a structure of another size
        _fastctl.Stepper(d.qpos, d.qvel, d.sensordata, d.ctrl, bytes(segment_layout.SegmentConfig()))


def test_the_telemetry_columns_are_read_by_name():
    """The compiled segment's samples, read through the layout's dtype, are the state at their times."""
    from quadplan.flight.sim import EpisodeRun
    from quadplan.worlds.scenario import load_scenario

    run = EpisodeRun(load_scenario("paper-dynamic"), "straight", 0, compiled=True)
    run.start()
    tele = {}
    while run.next_tick() is not None:
        run.apply(Setpoint(velocity=(0.5, 0.2)))
        d, ph = run.world.data, run.phys
        tele[round(d.time / ph.dt)] = (ph.position(), ph.quat(), ph.velocity(), ph.thrusts(),
                                       run._stepper.last_vel_sp, run._stepper.attitude_setpoint)
    ep = run.finish()
    t = ep.telemetry
    assert t["movers"].shape == (len(t["t"]), run.phys.n_movers, 3) and run.phys.n_movers > 0
    checked = 0
    for i, step in enumerate(np.round(t["t"] / run.phys.dt).astype(int)):
        if step in tele:           # a sample taken at a planner tick (telemetry at 50 Hz, ticks at 20 Hz)
            pos, quat, vel, thrust, vel_sp, att_sp = tele[step]
            assert t["pos"][i].tolist() == pos and t["quat"][i].tolist() == quat and t["vel"][i].tolist() == vel
            assert t["thrust"][i].tolist() == thrust
            # sampled after the physics step into `step`, the movers still where they were for it
            assert t["movers"][i].tolist() == run._track[step - 1].tolist()
            assert tuple(t["vel_sp"][i]) == vel_sp and tuple(t["att_sp"][i]) == att_sp
            checked += 1
    assert checked > 10


def _segment_kinds(env: dict) -> str:
    import subprocess
    import sys

    code = ("from quadplan.worlds.scenario import load_scenario\n"
            "from quadplan.flight.sim import EpisodeRun\n"
            "run = EpisodeRun(load_scenario('paper-static'), 'straight', 0)\n"
            "run.start()\n"
            "print(type(run._seg).__name__, type(run._stepper).__name__)\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_one_switch_chooses_the_flight_side(monkeypatch):
    """compiled=None follows quadplan.kernels.BACKEND, the process's one switch; the environment
    variables choose it once, at import."""
    import os

    from quadplan import kernels
    from quadplan.flight.sim import EpisodeRun
    from quadplan.worlds.scenario import load_scenario

    def kinds():
        run = EpisodeRun(load_scenario("paper-static"), "straight", 0)
        run.start()
        return type(run._seg).__name__, type(run._stepper).__name__

    monkeypatch.setattr(kernels, "BACKEND", "compiled")
    assert kinds() == ("_CSegment", "Stepper")
    monkeypatch.setattr(kernels, "BACKEND", "python")
    assert kinds() == ("_PySegment", "_PyStepper")
    env = {k: v for k, v in os.environ.items() if k not in ("QUADPLAN_BACKEND", "QUADPLAN_PURE_PYTHON")}
    assert _segment_kinds({**env, "QUADPLAN_PURE_PYTHON": "1"}) == "_PySegment _PyStepper"
    assert _segment_kinds({**env, "QUADPLAN_BACKEND": "python"}) == "_PySegment _PyStepper"
    assert _segment_kinds({**env, "QUADPLAN_BACKEND": "compiled"}) == "_CSegment Stepper"
