"""Conditions inside the episode (SPEC §6): what the planner senses, wind and a weak rotor, seeds.

Each test flies whole episodes through `EpisodeRun`, comparing the planner's view at every tick with
the true observation the episode read from MuJoCo at the same tick (`EpisodeRun.truth`)."""

import copy
import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from scipy.stats import binomtest

from quadplan.flight.conditions import parse_condition
from quadplan.flight.sensing import SENSOR_STREAMS, latency_ticks
from quadplan.flight.sim import EpisodeConfig, EpisodeRun, run_episode
from quadplan.planners import Planner, Setpoint
from quadplan.worlds.scenario import load_scenario, parse_scenario
from quadplan.worlds.world import compose_mjcf
from tests.helpers import fly_run

WALL_CLOCK = {"wall_time", "real_time_factor", "planner_tick_mean_ms", "planner_tick_p95_ms"}
PATIENT = EpisodeConfig(stuck_window=1e9)      # hovering for as long as the time limit


def world(obstacles=(), start=(1.0, 5.0), goal=(9.0, 5.0), **top):
    data = {"name": "t", "arena": {"size": [10.0, 10.0]}, "start": {"position": list(start)},
            "goal": {"position": list(goal)}, "obstacles": list(obstacles), **top}
    return parse_scenario(data, "test")


def pillar(name, x, y, r=0.3):
    return {"name": name, "shape": "cylinder", "position": [x, y], "radius": r}


class Hold(Planner):
    """Holds the start position; ignores the obstacles."""

    name = "test-hold"

    def reset(self, obs):
        self.home = tuple(obs.xy)

    def plan(self, obs):
        return Setpoint(position=self.home)


class Blind(Planner):
    """Flies east at 0.5 m/s whatever it observes: its setpoints never depend on the observation."""

    name = "test-blind"

    def plan(self, obs):
        return Setpoint(velocity=(0.5, 0.0))


def fly(scenario, planner, condition="oracle", seed=0, config=None, compiled=None):
    """Fly an episode; return its Episode and [(truth, view)] at reset and at every planner tick."""
    run = EpisodeRun(scenario, planner.name, seed, config, planner=planner, condition=condition, compiled=compiled)
    pairs = fly_run(run, planner)
    return run.finish(), pairs


def surface_distance(o, xy):
    return float(o.distance(np.asarray(xy, dtype=float)))


# --------------------------------------------------------------------------- sensing


@pytest.mark.parametrize("scenario,planner,r", [("paper-static", "fcdapf", 2.0), ("paper-dynamic", "fcdapf", 3.0),
                                                ("slalom", "astar", 2.0)])
def test_no_obstacle_farther_than_the_sensing_range_is_observed(scenario, planner, r):
    from quadplan.planners import make_planner

    ep, pairs = fly(load_scenario(scenario), make_planner(planner), f"sensing.range={r:g}")
    assert ep.record["condition"] == f"range-{r:g}" and ep.record["conditions"]["sensing.range"] == r
    absent = 0
    for truth, view in pairs:
        seen = {o.name for o in view.obstacles}
        for o in truth.obstacles:        # exactly those within R: none farther, none within missing
            d = surface_distance(o, truth.xy)
            assert (o.name in seen) == (d <= r), (truth.time, o.name, d)
            absent += o.name not in seen
        for o in view.obstacles:
            assert surface_distance(o, view.xy) <= r
    assert absent > 0                    # the range did hide something


def test_a_pillar_behind_a_wall_is_observed_once_the_line_of_sight_opens():
    # The quad flies y = 2 eastward; the wall at x = 5 (y 2.6 .. 4.6) hides the pillar at (8, 5) from
    # the start and for as long as the line to the pillar crosses it (until x ~ 4.3).
    scenario = world([{"name": "wall", "shape": "box", "position": [5.0, 3.6], "size": [0.2, 2.0]},
                      pillar("hidden", 8.0, 5.0)], start=(1.0, 2.0), goal=(9.0, 2.0))
    from quadplan.planners import make_planner

    ep, pairs = fly(scenario, make_planner("straight"), "occluded")
    assert ep.record["status"] == "success" and ep.record["condition"] == "occluded"
    seen = [(truth.xy[0], {o.name for o in view.obstacles}) for truth, view in pairs]
    assert all("wall" in names for _, names in seen)
    assert all("hidden" not in names for x, names in seen if x < 4.0)
    assert all("hidden" in names for x, names in seen if x > 4.7)
    first = min(x for x, names in seen if "hidden" in names)
    assert 4.0 <= first <= 4.7
    # Oracle: always there.
    _, pairs = fly(scenario, make_planner("straight"))
    assert all(len(view.obstacles) == 2 for _, view in pairs)


def test_an_observer_may_be_shown_the_truth_beside_the_view():
    class Both:
        def __init__(self):
            self.views, self.truths = [], []

        def on_start(self, world, planner):
            pass

        def on_tick(self, t, obs, setpoint, debug):
            self.views.append((t, {o.name for o in obs.obstacles}))

        def on_truth(self, t, truth, visible):
            self.truths.append((t, {o.name for o, v in zip(truth.obstacles, visible, strict=True) if v},
                                len(truth.obstacles)))

        def on_event(self, t, kind, text):
            pass

    both = Both()
    run_episode(load_scenario("paper-static"), "fcdapf", observer=both, condition="range-2")
    # First the take-off view (what planner.reset got, at t = 0), then one per tick beside the tick's view.
    take_off, *ticks = both.truths
    assert take_off[0] == 0.0 and take_off[2] == 4
    assert len(both.views) == len(ticks) > 50
    for (t, seen), (t2, visible, n) in zip(both.views, ticks, strict=True):
        assert t == t2 and seen == visible and n == 4
    quiet = Both()
    run_episode(load_scenario("paper-static"), "fcdapf", observer=quiet)
    assert quiet.views and not quiet.truths          # no sensor under the oracle


def test_the_field_of_view_is_centred_on_the_direction_of_flight():
    # Flying east: a pillar straight behind (west) is out of a 120 deg view; one ahead is in it.
    scenario = world([pillar("behind", 0.4, 5.0, 0.2), pillar("ahead", 8.0, 5.0, 0.2)], start=(2.0, 5.0),
                     goal=(6.0, 5.0))
    ep, pairs = fly(scenario, Blind(), "fov-120")
    cruising = [(truth, view) for truth, view in pairs if truth.velocity[0] > 0.3]
    assert len(cruising) > 20
    for _, view in cruising:
        assert {o.name for o in view.obstacles} == {"ahead"}


# --------------------------------------------------------------------------- noise


def test_noise_std_is_the_setting():
    movers = [dict(pillar(f"m{k}", 1.0 + 2 * k, 9.0, 0.2), motion={"kind": "waypoints", "points": [[9.0 - k, 9.5]],
                                                                  "speed": 0.1 + 0.05 * k}) for k in range(2)]
    scenario = world([pillar("a", 2.0, 2.0), pillar("b", 8.0, 2.0), pillar("c", 2.0, 8.0),
                      {"name": "d", "shape": "box", "position": [8.0, 8.0], "size": [1.0, 0.5]}, *movers],
                     start=(5.0, 5.0), goal=(9.5, 5.0), time_limit=60.0)
    cond = "noise.position=0.05,noise.velocity=0.1,noise.ego_position=0.02,noise.ego_velocity=0.2"
    _, pairs = fly(scenario, Hold(), cond, config=PATIENT)
    ego_p, ego_v, ob_p, ob_v = [], [], [], []
    for truth, view in pairs:
        ego_p.append(view.position - truth.position)
        ego_v.append(view.velocity - truth.velocity)
        by_name = {o.name: o for o in truth.obstacles}
        assert len(view.obstacles) == 6
        for o in view.obstacles:
            ob_p.append(o.position - by_name[o.name].position)
            ob_v.append(o.velocity - by_name[o.name].velocity)
            assert o.radius == by_name[o.name].radius and o.half_size == by_name[o.name].half_size
    for samples, sd in ((ego_p, 0.02), (ego_v, 0.2), (ob_p, 0.05), (ob_v, 0.1)):
        x = np.concatenate(samples)
        assert x.size > 3000
        assert abs(np.std(x) / sd - 1.0) < 0.05, (sd, np.std(x))
        assert abs(np.mean(x)) < 4 * sd / math.sqrt(x.size)


def test_sensor_rows_come_in_blocks_of_one_draw():
    """The per-capture rows are those of one draw of BLOCK rows at a time, a new block when the width changes."""
    from quadplan.flight.sensing import _Rows

    widths = [5] * 70 + [3] * 10 + [5] * 130 + [0] * 3
    for draw in (lambda rng, shape: rng.standard_normal(shape), lambda rng, shape: (rng.random(shape) > 0.3).tolist()):
        rng, ref = np.random.default_rng(3), np.random.default_rng(3)
        rows = _Rows(lambda shape, rng=rng, draw=draw: draw(rng, shape))
        block, width, used = None, None, 0
        for w in widths:
            if w != width or used == _Rows.BLOCK:
                block, width, used = draw(ref, (_Rows.BLOCK, w)), w, 0
            got = rows.row(w)
            assert type(got) is type(block[used]) and np.array_equal(got, block[used])
            used += 1


def test_dropout_rate_is_within_its_binomial_interval():
    scenario = world([pillar(f"p{i}", 1.0 + i, 8.0, 0.2) for i in range(8)], start=(5.0, 5.0), time_limit=30.0)
    _, pairs = fly(scenario, Hold(), "noise.dropout=0.2", config=PATIENT)
    n = k = 0
    for truth, view in pairs:
        n += len(truth.obstacles)
        k += len(truth.obstacles) - len(view.obstacles)
    assert n > 3000
    lo, hi = binomtest(k, n).proportion_ci(confidence_level=0.999, method="wilson")
    assert lo <= 0.2 <= hi, (k, n)


@pytest.mark.parametrize("latency,rate", [(0.2, 20.0), (0.12, 20.0), (0.3, 10.0)])
def test_latency_shifts_observations_by_exactly_its_ticks(latency, rate):
    scenario = load_scenario("paper-dynamic")
    from quadplan.planners import make_planner

    lag = latency_ticks(latency, rate)
    assert lag == round(latency * rate)
    _, pairs = fly(scenario, make_planner("fcdapf"), f"noise.latency={latency:g}",
                   config=EpisodeConfig(planner_rate=rate))
    reset, ticks = pairs[0], pairs[1:]
    assert reset[1].time == reset[0].time == 0.0          # the reset observation is never delayed
    assert len(ticks) > 3 * lag
    for k, (_, view) in enumerate(ticks):
        truth = ticks[max(k - lag, 0)][0]                  # the oldest capture while fewer were taken
        assert view.time == truth.time
        assert np.array_equal(view.position, truth.position) and np.array_equal(view.velocity, truth.velocity)
        assert [o.name for o in view.obstacles] == [o.name for o in truth.obstacles]
        for a, b in zip(view.obstacles, truth.obstacles, strict=True):
            assert np.array_equal(a.position, b.position) and np.array_equal(a.velocity, b.velocity)
    assert ticks[lag][1].time - ticks[0][1].time == pytest.approx(0.0)
    assert ticks[lag + 1][1].time == pytest.approx(ticks[1][0].time)


# --------------------------------------------------------------------------- disturbances in the physics


class ForceProbe:
    """Observer: at every tick, the weak rotor's actuator force over its thrust state in MuJoCo (forward
    dynamics on a copy of the data, so the episode is untouched), and the other rotors'."""

    def __init__(self):
        self.rows = []

    def on_start(self, world, planner):
        self.world = world

    def on_tick(self, t, obs, setpoint, debug):
        m, d = self.world.model, copy.copy(self.world.data)
        mujoco.mj_forward(m, d)
        acts = self.world.actuators
        self.rows.append((t, [d.actuator_force[a] / d.act[m.actuator_actadr[a]] for a in acts]))

    def on_event(self, t, kind, text):
        pass


@pytest.mark.parametrize("compiled", [None, False])
def test_the_weak_rotor_delivers_its_factor_from_its_time(compiled):
    scenario = world(start=(5.0, 5.0), time_limit=8.0)
    probe = ForceProbe()
    cond = "rotor.index=3,rotor.factor=0.6,rotor.time=3.005"
    run = EpisodeRun(scenario, "test-hold", 0, None, probe, Hold(), condition=cond, compiled=compiled)
    planner = run.planner
    planner.reset(run.start())
    while (obs := run.next_tick()) is not None:
        run.apply(planner.plan(obs))
    ep = run.finish()
    step_at = math.ceil(3.005 / 0.002)                    # the first physics step at or after the time
    assert [t for t, kind, _ in ep.events if kind == "rotor"] == [pytest.approx(step_at * 0.002)]
    before = [r for t, r in probe.rows if t < 3.005]
    after = [r for t, r in probe.rows if t > 3.005]
    assert before and after
    for r in before:
        assert r == pytest.approx([1.0, 1.0, 1.0, 1.0], rel=1e-12)
    for r in after:
        assert r == pytest.approx([1.0, 1.0, 0.6, 1.0], rel=1e-12)
    # The split is exact: the telemetry (every 10 steps) agrees with a healthy rotor's up to that step.
    healthy = run_episode(scenario, Hold(), seed=0, compiled=compiled).telemetry
    steps = np.round(ep.telemetry["t"] / 0.002).astype(int)
    n = min(len(steps), len(healthy["t"]))
    same = np.all(ep.telemetry["pos"][:n] == healthy["pos"][:n], axis=1)
    assert same[steps[:n] <= step_at].all() and not same[steps[:n] > step_at].any()


def test_the_weak_rotor_flies_the_same_compiled_and_in_python():
    scenario = load_scenario("slalom")
    a = run_episode(scenario, "astar", seed=1, condition="weak-rotor").record
    b = run_episode(scenario, "astar", seed=1, condition="weak-rotor", compiled=False).record
    assert {k: v for k, v in a.items() if k not in WALL_CLOCK} == {k: v for k, v in b.items() if k not in WALL_CLOCK}


def _tilt_x(quat):
    w, x, y, z = quat.T
    return 2.0 * (x * z + w * y)        # the body z axis' x component


def test_wind_at_rest_tilts_the_hovering_quad_into_the_wind_and_costs_thrust():
    scenario = world(start=(5.0, 5.0), time_limit=15.0)
    calm = run_episode(scenario, Hold(), config=PATIENT, condition="wind.gust=0")
    windy = run_episode(scenario, Hold(), config=PATIENT, condition="wind.velocity=[3,0],wind.gust=0")
    assert windy.record["conditions"]["wind.velocity"] == [3.0, 0.0]
    assert calm.record["status"] == windy.record["status"] == "timeout"
    late = calm.telemetry["t"] > 8.0
    tilt_calm, tilt_windy = _tilt_x(calm.telemetry["quat"][late]), _tilt_x(windy.telemetry["quat"][late])
    assert abs(tilt_calm).max() < 1e-6
    assert tilt_windy.max() < -0.05                       # leans west, into the wind from the west
    thrust_calm = calm.telemetry["thrust"][late].sum(axis=1).mean()
    thrust_windy = windy.telemetry["thrust"][late].sum(axis=1).mean()
    assert thrust_windy > 1.02 * thrust_calm
    assert windy.record["control_effort"] > 1.02 * calm.record["control_effort"]
    # Pushed downwind a little at first (the velocity integral takes ~9 s to build up), still holding.
    assert 0.0 < windy.telemetry["pos"][late][:, 0].mean() - 5.0 < 0.5


class HoldThenStill(Planner):
    """Holds the start until `still`, then a zero-velocity setpoint (or a zero-speed heading)."""

    name = "test-hold-then-still"

    def __init__(self, heading: bool, still: float):
        self.heading, self.still = heading, still

    def reset(self, obs):
        self.home = tuple(obs.xy)

    def plan(self, obs):
        if obs.time < self.still:
            return Setpoint(position=self.home)
        return Setpoint.heading(0.7, 0.0) if self.heading else Setpoint(velocity=(0.0, 0.0))


def _drift_when_still(condition: str, heading: bool, still=55.0, after=20.0) -> float:
    """How far (m, horizontally) the quad moves in the `after` s following the zero setpoint, given once
    the position hover has settled in the wind (the velocity integrals then hold its drag)."""
    ep = run_episode(world(start=(5.0, 5.0), time_limit=still + after), HoldThenStill(heading, still),
                     config=PATIENT, condition=condition)
    assert ep.record["status"] == "timeout"
    t, xy = ep.telemetry["t"], ep.telemetry["pos"][:, :2]
    moved = xy[t >= still] - xy[t >= still][0]
    return float(np.hypot(moved[:, 0], moved[:, 1]).max())


@pytest.mark.parametrize("heading", [False, True], ids=["velocity", "heading"])
def test_a_zero_velocity_setpoint_holds_position_in_the_windy_wind(heading):
    # windy's steady 3 m/s alone (its gusts off): within 1 cm, the calm hover's drift bound
    # (tests/test_control.py::test_hover_drifts_under_1cm). Before the wind hold it drifted 0.17 m/s
    # downwind (3.4 m in these 20 s): the integral stopped at 0.8 of the 1.56 m/s^2 the drag needs.
    assert _drift_when_still("windy,wind.gust=0", heading) < 0.01
    # windy itself (with its 0.15 N gusts): the steady wind adds no drift to what the same gusts
    # (same seed) give the same setpoint in calm air (about 0.3 m here; 3.9 m before the hold).
    assert _drift_when_still("windy", heading) < 1.2 * _drift_when_still("wind.gust=0.15", heading)


def test_calm_worlds_are_the_worlds_of_before():
    s = load_scenario("paper-dynamic")
    assert compose_mjcf(s).to_xml_string() == compose_mjcf(s, (0.0, 0.0)).to_xml_string()
    xml = compose_mjcf(s, (1.0, -2.0)).to_xml_string()
    assert 'wind="1 -2 0"' in xml and 'density="1.2"' in xml and 'fluidshape="ellipsoid"' in xml
    assert "fluidshape" not in compose_mjcf(s).to_xml_string()


# --------------------------------------------------------------------------- oracle, seeds, bad input


def test_oracle_records_are_those_without_a_condition():
    s = load_scenario("paper-dynamic")
    plain = run_episode(s, "fcdapf", seed=1).record
    for cond in ("oracle", parse_condition("oracle"), None):
        rec = run_episode(s, "fcdapf", seed=1, condition=cond).record
        assert {k: v for k, v in rec.items() if k not in WALL_CLOCK} == \
            {k: v for k, v in plain.items() if k not in WALL_CLOCK}
    run = EpisodeRun(s, "fcdapf", 1)
    run.start()
    assert run._sensor is None           # the oracle path has no sensor at all


def test_sensor_noise_leaves_the_gust_sequence_unchanged():
    # A planner whose setpoints ignore the observation: every sensing and noise key at once (ego noise
    # too) must leave the physics (gusts from the seed's own stream) bit for bit the same.
    scenario = world([pillar("a", 4.0, 7.0), pillar("b", 6.0, 3.0)], start=(1.0, 5.0), time_limit=12.0)
    every = ("sensing.range=3,sensing.fov=90,sensing.occlusion=true,noise.position=0.1,noise.velocity=0.2,"
             "noise.ego_position=0.1,noise.ego_velocity=0.2,noise.dropout=0.3,noise.latency=0.1")
    base = run_episode(scenario, Blind(), seed=4).telemetry
    noisy = run_episode(scenario, Blind(), seed=4, condition=every).telemetry
    assert np.array_equal(base["pos"], noisy["pos"]) and np.array_equal(base["quat"], noisy["quat"])
    other = run_episode(scenario, Blind(), seed=5).telemetry       # another seed: other gusts
    assert not np.array_equal(base["pos"], other["pos"])
    # A planner that uses what it sees of the obstacles only (straight: the ego state and the goal):
    # obstacle noise, dropout and range change nothing it flies.
    obstacle_only = "sensing.range=2,noise.position=0.2,noise.velocity=0.3,noise.dropout=0.5"
    a = run_episode(scenario, "straight", seed=2).telemetry
    b = run_episode(scenario, "straight", seed=2, condition=obstacle_only).telemetry
    assert np.array_equal(a["pos"], b["pos"])


def test_sensor_streams_are_the_seed_s_and_independent_of_each_other():
    assert set(SENSOR_STREAMS.values()) == set(range(len(SENSOR_STREAMS)))
    scenario = world([pillar(f"p{i}", 1.0 + i, 8.0, 0.2) for i in range(5)], start=(5.0, 5.0), time_limit=6.0)

    def positions(cond, seed):
        _, pairs = fly(scenario, Hold(), cond, seed=seed)
        return [{o.name: tuple(o.position) for o in view.obstacles} for _, view in pairs]

    a = positions("noise.position=0.1", 3)
    assert a == positions("noise.position=0.1", 3)            # the same episode sees the same
    assert a != positions("noise.position=0.1", 4)
    # Dropout draws from its own stream: the noise on what is still seen does not move.
    b = positions("noise.position=0.1,noise.dropout=0.5", 3)
    assert sum(len(x) for x in b) < 0.7 * sum(len(x) for x in a)
    for seen_a, seen_b in zip(a, b, strict=True):
        assert all(seen_a[name] == xy for name, xy in seen_b.items())


@pytest.mark.parametrize("spec", ["sensing.range=-1", "nonsense", "noise.dropout=2", "wind.velocity=3",
                                  "rotor.index=5"])
def test_bad_conditions_are_one_line_and_exit_2(spec):
    p = subprocess.run([sys.executable, "-m", "quadplan", "run", "empty", "--planner", "straight", "--condition",
                        spec], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --condition") and "Traceback" not in p.stderr


def test_run_condition_reaches_the_record():
    import json

    p = subprocess.run([sys.executable, "-m", "quadplan", "run", "paper-static", "--planner", "fcdapf", "--condition",
                        "range-3", "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    rec = json.loads(p.stdout)
    assert rec["condition"] == "range-3" and rec["conditions"]["sensing.range"] == 3.0
