"""The episode loop in MuJoCo: statuses, collisions, clearance, observation, determinism."""

import math

import numpy as np
import pytest

from quadplan.flight.conditions import parse_condition
from quadplan.flight.sim import STATUSES, EpisodeConfig, EpisodeRun, run_episode
from quadplan.planners import Planner, PlannerStuck, Setpoint, packing, register
from quadplan.worlds.scenario import parse_scenario

REQUIRED = ["scenario", "planner", "seed", "status", "time_to_goal", "sim_time", "path_length", "optimal_length",
            "min_clearance", "min_clearance_static", "min_clearance_dynamic", "collisions", "first_collision",
            "planner_tick_mean_ms", "planner_tick_p95_ms", "control_effort", "wall_time", "real_time_factor", "error"]
WALL_CLOCK = {"wall_time", "real_time_factor", "planner_tick_mean_ms", "planner_tick_p95_ms"}
CALM = EpisodeConfig(gust_std=0.0)


def world(obstacles=(), start=(1.0, 5.0), goal=(9.0, 5.0), **top):
    data = {"name": "t", "arena": {"size": [10.0, 10.0]}, "start": {"position": list(start)},
            "goal": {"position": list(goal)}, "obstacles": list(obstacles), **top}
    return parse_scenario(data, "test")


@register
class Hover(Planner):
    """Test planner: holds the start position and remembers what it observed."""

    name = "test-hover"
    description = "holds its position (tests)"

    def reset(self, obs):
        self.home = tuple(obs.xy)
        self.seen = []

    def plan(self, obs):
        self.seen.append(obs)
        return Setpoint(position=self.home)


@register
class Broken(Planner):
    name = "test-broken"
    description = "raises on its third tick (tests)"

    def reset(self, obs):
        self.n = 0

    def plan(self, obs):
        self.n += 1
        if self.n == 3:
            raise ZeroDivisionError("planner bug\non two lines")
        return Setpoint.heading(0.0, 1.0)


@register
class GivesUp(Planner):
    name = "test-gives-up"
    description = "declares itself stuck (tests)"

    def plan(self, obs):
        raise PlannerStuck("local minimum at the start")


def test_straight_succeeds_in_an_empty_world():
    rec = run_episode(world(), "straight", config=CALM).record
    assert set(REQUIRED) <= set(rec)
    assert rec["status"] == "success" and rec["error"] is None
    assert rec["collisions"] == 0 and rec["first_collision"] is None
    assert rec["min_clearance"] is None and rec["min_clearance_static"] is None
    assert rec["optimal_length"] == pytest.approx(8.0)
    # Flown at 1 m/s after the climb; the goal is reached 0.3 m early (the tolerance).
    assert 7.7 - 0.05 < rec["path_length"] < 7.7 + 0.1
    assert 8.0 < rec["time_to_goal"] < 10.5
    assert rec["sim_time"] == pytest.approx(rec["time_to_goal"])
    hover_effort = 0.68 * 9.81 * rec["sim_time"]
    assert rec["control_effort"] == pytest.approx(hover_effort, rel=0.1)


def test_straight_collides_with_the_pillar_on_its_line():
    pillar = {"name": "in-the-way", "shape": "cylinder", "position": [5.0, 5.0], "radius": 0.5}
    other = {"name": "aside", "shape": "box", "position": [5.0, 8.5], "size": [1.0, 1.0]}
    rec = run_episode(world([pillar, other]), "straight", config=CALM).record
    assert rec["status"] == "collision" and rec["collisions"] == 1
    hit = rec["first_collision"]
    assert hit["obstacle"] == "in-the-way"
    x, y = hit["position"]
    assert math.hypot(x - 5.0, y - 5.0) == pytest.approx(0.5 + 0.27, abs=0.02)   # touching, from the start side
    assert x < 5.0 and abs(y - 5.0) < 0.05
    assert rec["min_clearance_static"] <= 0.0
    assert rec["optimal_length"] > 8.0


def test_clearance_is_the_signed_surface_distance():
    side = {"name": "side", "shape": "cylinder", "position": [5.0, 6.0], "radius": 0.5}
    rec = run_episode(world([side]), "straight", config=CALM).record
    assert rec["status"] == "success"
    assert rec["min_clearance_static"] == pytest.approx(1.0 - 0.5 - 0.27, abs=0.01)
    assert rec["min_clearance"] == rec["min_clearance_static"] and rec["min_clearance_dynamic"] is None


def test_moving_obstacle_driven_into_a_hovering_quad_is_a_collision():
    ram = {"name": "ram", "shape": "box", "position": [1.0, 5.0], "size": [0.6, 0.6],
           "motion": {"kind": "waypoints", "points": [[9.0, 5.0]], "speed": 1.0, "start_time": 2.0}}
    s = world([ram], start=(5.0, 5.0), goal=(9.0, 9.0))
    rec = run_episode(s, "test-hover", config=CALM).record
    assert rec["status"] == "collision"
    assert rec["first_collision"]["obstacle"] == "ram"
    # Contact when the box's face (0.3 m) meets the quad's rim (0.27 m): 4.43 m travelled after t = 2 s.
    assert rec["first_collision"]["time"] == pytest.approx(2.0 + (4.0 - 0.57), abs=0.1)
    assert rec["min_clearance_dynamic"] <= 0.0 and rec["min_clearance_static"] is None


def test_the_observation_is_read_from_the_simulation():
    mover = {"name": "m", "shape": "cylinder", "position": [2.0, 8.0], "radius": 0.3,
             "motion": {"kind": "circle", "center": [4.0, 8.0], "speed": 0.9}}
    pillar = {"name": "p", "shape": "cylinder", "position": [8.0, 2.0], "radius": 0.4}
    s = world([mover, pillar], time_limit=3.0)
    planner = Hover()
    run_episode(s, planner, config=CALM)
    assert len(planner.seen) > 20
    for obs in planner.seen[1:]:
        st = {o.name: o for o in obs.obstacles}
        assert not st["p"].moving and st["p"].radius == pytest.approx(0.4)
        m = st["m"]
        assert m.moving and m.radius == pytest.approx(0.3)
        spec = s.obstacles[0]
        np.testing.assert_allclose(m.position, spec.position_at(obs.time), atol=1e-9)
        np.testing.assert_allclose(m.velocity, spec.velocity_at(obs.time), atol=0.01)
        assert obs.quad_radius == pytest.approx(0.27)
        assert abs(obs.position[2] - 1.0) < 0.06


def test_the_movers_rows_reach_the_kernels_as_observed():
    # observe hands out the rows of one (n, 2) array per field, so packing.states takes them whole (no copy
    # per tick; a 3-D world's (n, 3) rows once made it copy)
    movers = [{"name": f"m{k}", "shape": "cylinder", "position": [2.0 + 2 * k, 8.0], "radius": 0.3,
               "motion": {"kind": "circle", "center": [3.0 + 2 * k, 8.0], "speed": 0.9}} for k in range(3)]
    planner = Hover()
    run_episode(world(movers, time_limit=1.5), planner, config=CALM)
    obs = planner.seen[-1]
    moving = obs.moving_obstacles
    positions, velocities = packing.states(moving)
    assert positions is moving[0].position.base and velocities is moving[0].velocity.base
    np.testing.assert_array_equal(positions, [o.position for o in moving])
    np.testing.assert_array_equal(velocities, [o.velocity for o in moving])
    assert all(isinstance(o.z, float) and isinstance(o.vz, float) for o in moving)


@pytest.mark.parametrize("planner, status, text", [
    ("test-broken", "error", "ZeroDivisionError: planner bug on two lines"),
    ("test-gives-up", "stuck", "local minimum at the start"),
    ("test-hover", "stuck", "progress"),
])
def test_planner_failures_end_the_episode_with_a_status(planner, status, text):
    rec = run_episode(world(time_limit=20.0), planner, config=CALM).record
    assert rec["status"] == status
    why = rec["error"] if status == "error" else rec["message"]
    assert text in why and "\n" not in why
    if planner == "test-hover":
        assert 11.0 < rec["sim_time"] < 12.5      # 10 s window after the ~1.2 s climb


def test_timeout_and_divergence():
    rec = run_episode(world(time_limit=4.0), "straight", config=CALM).record
    assert rec["status"] == "timeout" and rec["sim_time"] == pytest.approx(4.0)

    @register
    class Runaway(Planner):
        name = "test-runaway"
        description = "flies off the arena (tests)"

        def plan(self, obs):
            return Setpoint.heading(math.pi, 2.0)

    rec = run_episode(world(), "test-runaway", config=CALM).record
    assert rec["status"] == "diverged" and "left the arena" in rec["message"]


def test_flying_on_after_a_collision_counts_contact_events():
    pillars = [{"name": f"p{i}", "shape": "cylinder", "position": [x, 5.0], "radius": 0.3}
               for i, x in enumerate([3.5, 6.5])]
    cfg = EpisodeConfig(gust_std=0.0, stop_on_collision=False)
    rec = run_episode(world(pillars, time_limit=25.0), "straight", config=cfg).record
    assert rec["status"] == "collision"                      # the first event wins
    assert rec["first_collision"]["obstacle"] == "p0"
    # One event per pillar pushed past, not one per step in contact (thousands of steps).
    assert rec["collisions"] == 2


def test_same_seed_same_record_other_seed_other_flight():
    s = world([{"name": "side", "shape": "cylinder", "position": [5.0, 6.0], "radius": 0.5}])
    a = run_episode(s, "straight", seed=7).record
    b = run_episode(s, "straight", seed=7).record
    c = run_episode(s, "straight", seed=8).record
    strip = lambda r: {k: v for k, v in r.items() if k not in WALL_CLOCK}  # noqa: E731
    assert strip(a) == strip(b)
    assert a["path_length"] != c["path_length"]
    assert a["status"] in STATUSES


def test_a_planner_that_fails_to_start_gives_a_valid_record():
    import json

    @register
    class NoStart(Planner):
        name = "test-no-start"
        description = "raises in reset (tests)"

        def reset(self, obs):
            raise RuntimeError("cannot start")

        def plan(self, obs):
            raise AssertionError("never called")

    pillar = {"name": "p", "shape": "cylinder", "position": [5.0, 5.0], "radius": 0.5}
    rec = run_episode(world([pillar]), "test-no-start", config=CALM).record
    assert rec["status"] == "error" and "cannot start" in rec["error"]
    assert rec["sim_time"] == 0.0 and rec["min_clearance"] is None
    json.dumps(rec, allow_nan=False)          # strict JSON: no inf or nan anywhere


class Raises(Planner):
    """Test planner: raises `what` in `where` ("reset", "plan" or "debug")."""

    name = "test-raises"
    description = "raises what it is told to (tests)"

    def __init__(self, where, what):
        super().__init__()
        self.where, self.what = where, what

    def reset(self, obs):
        if self.where == "reset":
            raise self.what

    def plan(self, obs):
        if self.where == "plan":
            raise self.what
        return Setpoint.heading(0.0, 1.0)

    def debug(self):
        if self.where == "debug":
            raise self.what
        return {}


class Quiet:
    def on_start(self, world, planner):
        pass

    def on_tick(self, t, obs, setpoint, debug):
        pass

    def on_event(self, t, kind, text):
        pass


@pytest.mark.parametrize("where", ["reset", "plan", "debug"])
@pytest.mark.parametrize("what, text", [
    (SystemExit(3), "SystemExit: 3"),
    (KeyboardInterrupt(), "KeyboardInterrupt raised by the planner"),
    (ValueError("bad\nvalue"), "ValueError: bad value"),
])
def test_whatever_the_planner_raises_ends_its_episode_as_an_error(where, what, text):
    # debug() is only asked for when an observer looks on.
    rec = run_episode(world(time_limit=5.0), Raises(where, what), config=CALM, observer=Quiet()).record
    assert rec["status"] == "error" and rec["error"] == text
    assert (rec["sim_time"] == 0.0) == (where == "reset")


def test_the_record_names_the_planner_variant_and_the_condition():
    planner = Hover()
    planner.label, planner.spec_params = "test-hover[speed=1.5]", {"speed": 1.5}
    rec = run_episode(world(time_limit=2.0), planner).record
    assert rec["planner"] == "test-hover[speed=1.5]" and rec["planner_params"] == {"speed": 1.5}
    assert rec["condition"] == "oracle"
    assert rec["conditions"] == {**parse_condition("oracle").as_dict(), "sensing.range": None}   # JSON: no inf
    # A config's gust strength is the condition's wind.gust (`quadplan run --gust` is its shorthand).
    calm = run_episode(world(time_limit=2.0), planner, config=CALM).record
    assert calm["condition"] == "wind.gust=0" and calm["conditions"]["wind.gust"] == 0.0
    windy = run_episode(world(time_limit=2.0), planner, config=CALM, condition="wind.gust=0.2").record
    assert windy["condition"] == "wind.gust=0.2" and windy["config"]["gust_std"] == 0.2
    plain = run_episode(world(time_limit=2.0), "test-hover", config=CALM).record
    assert plain["planner"] == "test-hover" and plain["planner_params"] == {}


def test_an_episode_driven_tick_by_tick_is_the_episode_run_episode_flies():
    s = world([{"name": "side", "shape": "cylinder", "position": [5.0, 6.0], "radius": 0.5}])
    from quadplan.planners import make_planner

    planner = make_planner("straight")
    run = EpisodeRun(s, "by-hand", seed=4)
    first = run.start()
    assert first.time == 0.0 and first.position[2] < 0.1 and not run.done
    planner.reset(first)
    ticks = []
    while (obs := run.next_tick()) is not None:
        ticks.append(obs.time)
        with pytest.raises(RuntimeError):
            run.next_tick()                    # a tick's setpoint comes first
        run.apply(planner.plan(obs), tick_ms=0.0)
    assert run.done and run.status == "success" and run.next_tick() is None
    assert ticks[0] > 1.0 and np.allclose(np.diff(ticks), 0.05)     # after the climb, at 20 Hz
    by_hand = run.finish().record
    flown = run_episode(s, "straight", seed=4).record
    strip = lambda r: {k: v for k, v in r.items() if k not in WALL_CLOCK | {"planner"}}  # noqa: E731
    assert strip(by_hand) == strip(flown) and by_hand["planner"] == "by-hand"


def test_an_episode_ended_from_outside_keeps_its_first_event():
    run = EpisodeRun(world(), "by-hand", config=CALM)
    run.start()
    assert run.next_tick() is not None
    run.end_with("stuck", "given up")
    run.end_with("error", error="too late")           # the first event wins
    rec = run.finish().record
    assert (rec["status"], rec["message"], rec["error"]) == ("stuck", "given up", None)
    assert rec["sim_time"] > 1.0


@pytest.mark.parametrize("compiled", [True, False])
def test_every_obstacle_is_measured_at_the_terminal_step(compiled):
    # The pillar beyond the goal is never near (0.5 m), so it is measured only every NEAR_EVERY steps
    # on the way; the episode ends 9 steps after the last such check, nearer to it by 1.8 cm.
    beyond = {"name": "beyond", "shape": "cylinder", "position": [8.0, 5.0], "radius": 0.5}
    rec = run_episode(world([beyond], goal=(6.05, 5.0)), "straight", config=CALM, compiled=compiled).record
    assert rec["status"] == "success" and round(rec["sim_time"] / 0.002) % 25 == 9
    # Its surface from the quad's rim at the end (geoms are placed at the start of the last step, 2 mm back).
    assert rec["min_clearance_static"] == pytest.approx(8.0 - 0.5 - 0.27 - rec["final_position"][0], abs=0.003)
