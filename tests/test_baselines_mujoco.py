"""The baseline planners flown closed-loop in MuJoCo, through the controller and the rotors."""

import pytest

from quadplan.flight.sim import run_episode
from quadplan.worlds.scenario import load_scenario

GLOBAL = ["astar", "thetastar", "dstar-lite", "vo"]


@pytest.mark.parametrize("planner", GLOBAL)
@pytest.mark.parametrize("scenario", ["slalom", "wall-gap"])
def test_global_planners_reach_the_goal(planner, scenario):
    rec = run_episode(load_scenario(scenario), planner, seed=1).record
    assert rec["status"] == "success", rec
    assert rec["min_clearance_static"] > 0.0
    assert rec["path_length"] < 1.5 * rec["optimal_length"]


def test_straight_fails_where_they_succeed():
    for scenario in ["slalom", "wall-gap"]:
        assert run_episode(load_scenario(scenario), "straight", seed=1).record["status"] == "collision"


def test_apf_open_field_and_u_trap():
    assert run_episode(load_scenario("empty"), "apf", seed=1).record["status"] == "success"
    trap = load_scenario("u-trap")
    rec = run_episode(trap, "apf", seed=1).record
    assert rec["status"] == "stuck" and rec["collisions"] == 0
    assert run_episode(trap, "astar", seed=1).record["status"] == "success"


def test_vo_avoids_a_head_on_obstacle():
    s = load_scenario("head-on")
    hit = run_episode(s, "straight", seed=1).record
    assert hit["status"] == "collision" and hit["first_collision"]["obstacle"] == "oncoming"
    rec = run_episode(s, "vo", seed=1).record
    assert rec["status"] == "success" and rec["min_clearance_dynamic"] > 0.0
