"""The 3-D planners fly what only 3-D motion can (a window above the cruise altitude, a wall to fly over, a
beam across a corridor) where their 2-D counterparts cannot; the voxel planners' grid and paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadplan.flight.sim import EpisodeConfig, run_episode
from quadplan.planners import make_planner
from quadplan.planners.grid3d import MAX_VOXELS
from quadplan.worlds.optimal import optimal_length
from quadplan.worlds.scenario import load_scenario, parse_scenario

CALM = EpisodeConfig(gust_std=0.0)


def _world(name, obstacles, height=4.0, ceiling=True, start=(1.0, 5.0, 1.2), goal=(9.0, 5.0, 1.2), time_limit=40.0):
    return parse_scenario({"name": name, "time_limit": time_limit, "arena": {"size": [10.0, 10.0, height],
                                                                             "ceiling": ceiling},
                           "start": {"position": list(start)}, "goal": {"position": list(goal)},
                           "obstacles": obstacles}, f"{name}.toml")


def _wall_with_window(z_lo, z_hi, y_lo=4.0, y_hi=6.0, x=5.0, height=4.0):
    """A wall across the arena at x, floor to ceiling, with one opening y_lo..y_hi, z_lo..z_hi."""
    t = 0.2
    return [
        {"name": "south", "shape": "box", "position": [x, y_lo / 2, height / 2], "size": [t, y_lo, height]},
        {"name": "north", "shape": "box", "position": [x, (10 + y_hi) / 2, height / 2], "size": [t, 10 - y_hi, height]},
        {"name": "sill", "shape": "box", "position": [x, (y_lo + y_hi) / 2, z_lo / 2], "size": [t, y_hi - y_lo, z_lo]},
        {"name": "lintel", "shape": "box", "position": [x, (y_lo + y_hi) / 2, (z_hi + height) / 2],
         "size": [t, y_hi - y_lo, height - z_hi]},
    ]


WORLDS = {
    # the only way through is a window 1.2 m above the cruise altitude
    "high-window": _world("high-window", _wall_with_window(2.0, 3.2)),
    # a wall across the arena, 2 m high: over it (the open top is 4 m)
    "low-wall": _world("low-wall", [{"name": "wall", "shape": "box", "position": [5.0, 5.0, 1.0],
                                     "size": [0.3, 10.0, 2.0]}], ceiling=False),
    # a corridor (walls north and south), a beam across it at the cruise altitude: under or over it
    "beam-corridor": _world("beam-corridor", [
        {"name": "wall-s", "shape": "box", "position": [5.0, 3.9, 2.0], "size": [10.0, 0.2, 4.0]},
        {"name": "wall-n", "shape": "box", "position": [5.0, 6.1, 2.0], "size": [10.0, 0.2, 4.0]},
        {"name": "beam", "shape": "box", "position": [5.0, 5.0, 1.2], "size": [0.3, 2.0, 0.5]}]),
}


@pytest.mark.parametrize("world", list(WORLDS))
@pytest.mark.parametrize("planner", ["astar3d", "thetastar3d", "dstar-lite3d", "minsnap", "mppi", "vo3d"])
def test_a_3d_planner_flies_what_only_3d_motion_can(world, planner):
    rec = run_episode(WORLDS[world], planner, config=CALM).record
    assert rec["status"] == "success", (world, planner, rec["status"], rec["message"])
    assert rec["altitude_max"] > 1.2 + 0.3 or rec["altitude_min"] < 1.2 - 0.3    # it left the cruise altitude


@pytest.mark.parametrize("world", list(WORLDS))
@pytest.mark.parametrize("planner", ["astar", "thetastar"])
def test_its_2d_counterpart_at_the_cruise_altitude_cannot(world, planner):
    rec = run_episode(WORLDS[world], planner, config=CALM).record
    assert rec["status"] == "stuck" and rec["altitude_max"] < 1.2 + 0.1


def test_on_an_extruded_world_astar3d_stays_in_the_plane_and_costs_no_less_than_the_2d_optimum():
    flat = load_scenario("paper-static")
    doc = {"name": "extruded", "arena": {"size": [10.0, 10.0, 3.0], "ceiling": True},
           "start": {"position": [*flat.start, 1.0]}, "goal": {"position": [*flat.goal, 1.0]},
           "obstacles": [{"name": o.name, "shape": o.shape, "position": [*o.position, 1.5], "radius": o.radius,
                          "height": 3.0} for o in flat.obstacles]}
    s = parse_scenario(doc, "extruded.toml")
    p = make_planner("astar3d")
    p.seed(0)
    obs = _observation(s)
    p.reset(obs)
    p.plan(obs)
    path = p.debug()["path"]
    assert np.abs(path[1:-1, 2] - 1.0).max() <= 0.05 + 1e-9  # the voxel layers next to the altitude only
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    assert length >= optimal_length(flat) - 0.2               # the grid path is no shorter than the exact one
    assert length <= optimal_length(flat) * 1.10


def _observation(s):
    from quadplan.flight.sim import EpisodeRun

    run = EpisodeRun(s, "astar3d", planner=make_planner("astar3d"))
    run.start()
    return run.next_tick()


def test_a_world_too_big_for_the_voxel_grid_is_refused_in_one_line():
    s = parse_scenario({"name": "huge", "arena": {"size": [100.0, 100.0, 10.0]}, "start": {"position": [1.0, 1.0, 1.0]},
                        "goal": {"position": [99.0, 99.0, 1.0]}, "time_limit": 5.0}, "huge.toml")
    rec = run_episode(s, "astar3d").record
    assert rec["status"] == "error" and f"at most {MAX_VOXELS:,}" in rec["error"] and "\n" not in rec["error"]
    assert run_episode(s, "astar3d[resolution=0.5]").record["status"] != "error"


def test_the_voxel_planners_fly_a_forest_and_their_paths_keep_clear():
    s = load_scenario("forest:3")
    for planner in ("astar3d", "thetastar3d"):
        rec = run_episode(s, planner, config=CALM).record
        assert rec["status"] == "success" and rec["min_clearance"] > 0.0
        assert math.isfinite(rec["planner_tick_p95_ms"])


def test_minsnap_flies_its_trajectory_within_its_limits():
    """The flight keeps to the trajectory's speed limit (1 m/s, plus the controller's tracking error) and
    every tick is a trajectory setpoint: position, velocity and acceleration feed-forward."""
    from quadplan.planners.base import Setpoint

    seen = []

    class Spy:
        def on_start(self, world, planner):
            pass

        def on_tick(self, t, obs, sp, debug):
            seen.append(sp)

        def on_event(self, t, kind, text):
            pass

    rec = run_episode(WORLDS["high-window"], "minsnap", config=CALM, observer=Spy()).record
    assert rec["status"] == "success" and rec["max_speed"] < 1.25
    assert seen and all(isinstance(sp, Setpoint) and sp.is_trajectory and sp.acceleration is not None for sp in seen)


def test_the_grid_with_movers_taken_back_tick_to_tick_is_a_fresh_copy_marked():
    """`current_grid` keeps one buffer and takes the last tick's mover marks back over the boxes they visited:
    at every tick of a dodge episode (balls thrown across) it equals the static layer copied and marked
    afresh, also after the static layer has grown (a newly seen obstacle marked into it)."""
    from quadplan.flight.sim import EpisodeRun
    from quadplan.planners.base import ObstacleState
    from quadplan.planners.voxels import swept_rows

    planner = make_planner("astar3d")
    run = EpisodeRun(load_scenario("dodge:1"), "astar3d", 0, None, None, planner)
    obs = run.start()
    planner.seed(0)
    planner.reset(obs)
    ticks = moving = 0
    while (obs := run.next_tick()) is not None:
        planner._update_map(obs)
        if ticks == 40:                 # the static layer grows (a newly seen pillar): the buffer must follow it
            pillar = ObstacleState(name="seen-late", shape="cylinder", position=np.array([1.5, 8.5]),
                                   velocity=np.zeros(2), radius=0.3, height=2.0)
            planner._static.mark([pillar], 0.3, 0.1)
        got = planner.current_grid(obs).copy()
        want = planner._static.blocked.copy()
        planner._static.mark_rows(swept_rows(obs.moving_obstacles, planner.sweep_horizon, planner.resolution / 2),
                                  *planner._inflation(obs), into=want)
        assert np.array_equal(got, want), ticks
        moving += bool(obs.moving_obstacles) and not np.array_equal(want, planner._static.blocked)
        ticks += 1
        run.apply(planner.plan(obs))
    assert ticks > 60 and moving > 30
