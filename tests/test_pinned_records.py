"""Results do not move under refactoring or optimisation: a few whole episodes, pinned.

Outcomes (status, collisions, first contact, time to goal to the physics step) must match exactly;
continuous metrics to 1e-9 relative, so that a change of floating-point evaluation order (which moves
only the last digits) still passes while any change of behaviour fails. An intended change of results
regenerates the file with `python tests/pin_records.py` and says why in its commit.
"""

import json

import pytest

from tests.pin_records import PATH, pinned

CASES = json.loads(PATH.read_text())


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c['scenario']}-{c['planner']}-{c['seed']}")
def test_record_is_unchanged(case):
    now = pinned(case["scenario"], case["planner"], case["seed"])
    then = case["record"]
    for key in ("status", "collisions", "time_to_goal", "sim_time"):
        assert now[key] == then[key], key
    if then["first_collision"] is None:
        assert now["first_collision"] is None
    else:
        assert now["first_collision"]["obstacle"] == then["first_collision"]["obstacle"]
        assert now["first_collision"]["time"] == then["first_collision"]["time"]
        assert now["first_collision"]["position"] == pytest.approx(then["first_collision"]["position"], rel=1e-9)
    for key in ("path_length", "min_clearance", "control_effort"):
        assert now[key] == pytest.approx(then[key], rel=1e-9), key
