"""FCD and FCDAPF on the paper's two experiments, flown closed loop in MuJoCo (default gusts, seeds 0, 1).

Experiment 1 (paper-dynamic, Fig. 10): FCD hits the intruder where its track crosses the diagonal,
FCDAPF reaches the goal clear of it, and `straight` hits it there too (so the scenario's timing meets
the real flight, not just the kinematic one). Experiment 2 (paper-static, Fig. 11): both reach the goal.
FCD's map is frozen before take-off; FCDAPF's follows the intruder.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from quadplan.flight.sim import run_episode
from quadplan.planners import make_planner
from quadplan.planners.base import ObstacleState
from quadplan.planners.cells import CLIP, CellGrid, CellMap
from quadplan.worlds.scenario import load_scenario

SEEDS = (0, 1)
CROSSING = (31 / 7, 31 / 7)   # intruder track (9, 1) -> (1, 7) meets the diagonal y = x
NEAR = 0.7                    # m: how close to the crossing a collision must be
LATE = 5.0                    # s: a tick with the intruder well under way (it starts at 1.46 s)


class MapProbe:
    """Observer: the planner's full map and the intruder's position at the first tick and at the first
    tick from `LATE` s on."""

    def __init__(self):
        self.planner, self.maps = None, {}

    def on_start(self, world, planner):
        self.planner = planner

    def on_tick(self, t, obs, setpoint, debug):
        key = "first" if not self.maps else ("late" if t >= LATE and "late" not in self.maps else None)
        if key and hasattr(self.planner, "weight_map"):
            mover = next(o for o in obs.obstacles if o.moving) if any(o.moving for o in obs.obstacles) else None
            self.maps[key] = (t, self.planner.weight_map(), None if mover is None else mover.position.copy())

    def on_event(self, t, kind, text):
        pass


@functools.cache
def fly(scenario: str, planner: str, seed: int):
    """(record, planner instance, MapProbe) of one episode; cached across tests."""
    instance = make_planner(planner)
    probe = MapProbe()
    ep = run_episode(load_scenario(scenario), instance, seed=seed, observer=probe)
    return ep.record, instance, probe


def map_at_t0(scenario: str) -> np.ndarray:
    """FCD's Fig. 3 map from the scenario's obstacles where they stand at t = 0, built independently."""
    s = load_scenario(scenario)
    obstacles = tuple(ObstacleState(o.name, o.shape, np.array(o.position, float), np.zeros(2), radius=o.radius,
                                    moving=o.moving) for o in s.obstacles)
    return CellMap.fcd(CellGrid(s.arena, 0.1), s.goal, obstacles).array()


def cell(p) -> tuple[int, int]:
    """The 0.1 m cell that holds point p."""
    return int(p[0] / 0.1), int(p[1] / 0.1)


def assert_hits_intruder_at_crossing(rec):
    hit = rec["first_collision"]
    assert rec["status"] == "collision" and hit is not None, rec["status"]
    assert hit["obstacle"] == "intruder"
    assert math.dist(hit["position"], CROSSING) < NEAR, hit


@pytest.mark.parametrize("seed", SEEDS)
def test_fcd_collides_with_the_intruder_at_the_crossing(seed):
    assert_hits_intruder_at_crossing(fly("paper-dynamic", "fcd", seed)[0])


@pytest.mark.parametrize("seed", SEEDS)
def test_fcdapf_avoids_the_intruder(seed):
    rec = fly("paper-dynamic", "fcdapf", seed)[0]
    assert rec["status"] == "success", (rec["status"], rec["message"], rec["first_collision"])
    assert rec["collisions"] == 0
    assert rec["min_clearance_dynamic"] > 0.0 and rec["min_clearance_static"] > 0.0


@pytest.mark.parametrize("seed", SEEDS)
def test_straight_meets_the_intruder_at_the_crossing(seed):
    assert_hits_intruder_at_crossing(fly("paper-dynamic", "straight", seed)[0])


@pytest.mark.parametrize("planner", ["fcd", "fcdapf"])
@pytest.mark.parametrize("seed", SEEDS)
def test_both_reach_the_goal_on_paper_static(planner, seed):
    rec = fly("paper-static", planner, seed)[0]
    assert rec["status"] == "success", (rec["status"], rec["message"])
    assert rec["collisions"] == 0 and rec["first_collision"] is None
    assert rec["min_clearance_static"] > 0.0
    assert math.dist(rec["final_position"][:2], (9.0, 10.0)) < load_scenario("paper-static").goal_tolerance
    assert rec["path_length"] >= rec["optimal_length"] > 0.0


def test_fcd_map_is_frozen_at_t0():
    rec, planner, probe = fly("paper-dynamic", "fcd", 0)
    t0 = map_at_t0("paper-dynamic")
    assert np.array_equal(probe.maps["first"][1], t0)
    assert probe.maps["late"][0] < rec["sim_time"]           # the episode ran on past the late probe
    assert np.array_equal(probe.maps["late"][1], t0)
    assert np.array_equal(planner.weight_map(), t0)          # after the episode
    # FCD still sees the intruder at its start (9, 1): cell (90, 10) is inside its footprint.
    assert planner.weight_map()[cell((9.0, 1.0))] == CLIP


def test_fcdapf_map_follows_the_intruder():
    _, planner, probe = fly("paper-dynamic", "fcdapf", 0)
    (_, first, p1), (_, late, p2) = probe.maps["first"], probe.maps["late"]
    assert np.allclose(p1, (9.0, 1.0)) and math.dist(p2, p1) > 3.0   # it has moved by the late tick
    assert not np.array_equal(first, late)
    assert not np.array_equal(planner.weight_map(), first)          # after the episode
    assert first[cell(p1)] == CLIP and late[cell(p2)] == CLIP        # the barrier is where the intruder is
    assert late[cell(p1)] < 20.0                                     # and gone from where it was
    assert first[cell(p2)] < 20.0
