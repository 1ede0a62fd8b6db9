"""What several test modules share: a tiny world, a slow plug-in planner, readers of a sweep, and a
planner flown tick by tick through an `EpisodeRun`."""

from __future__ import annotations

import json
from pathlib import Path

from quadplan.planners import PlannerStuck
from quadplan.sweeps import bench

# Start and goal 3 m apart on an empty 4 x 4 m arena: a straight flight of about 4 s.
TINY = """name = "tiny"
time_limit = 8.0
[arena]
size = [4.0, 4.0]
[start]
position = [0.5, 0.5]
[goal]
position = [3.5, 0.5]
"""

# Straight at the goal, 20 ms of wall time per tick (a sweep that is still running when a test looks),
# and, where QUADPLAN_TEST_PIDS names a folder, it leaves its process id there for the test to kill.
SLOW_PLANNER = '''
import os, time
from quadplan.planners import register
from quadplan.planners.straight import Straight


@register
class Slow(Straight):
    name = "test-slow"
    description = "straight, 20 ms a tick"

    def plan(self, obs):
        folder = os.environ.get("QUADPLAN_TEST_PIDS")
        if folder:
            open(os.path.join(folder, str(os.getpid())), "w").close()
        time.sleep(0.02)
        return super().plan(obs)
'''


def rows(out: Path) -> list[dict]:
    """Every line of a sweep's episodes.jsonl."""
    return [json.loads(x) for x in (Path(out) / bench.EPISODES).read_text().splitlines()]


def stable(rec: dict) -> dict:
    """A record without the fields that measure the machine."""
    return {k: v for k, v in rec.items() if k not in bench.WALL_CLOCK_FIELDS}


def one_line_error(capsys) -> str:
    """The captured stderr, checked to be exactly one `error: ...` line without a traceback."""
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def fly_run(run, planner) -> list:
    """Fly `planner` through the steppable episode `run` (quadplan.flight.sim.EpisodeRun, not started) to its end
    (a `PlannerStuck` ends it as stuck); returns [(truth, view)] at reset and at every planner tick."""
    view = run.start()
    pairs = [(run.truth, view)]
    planner.reset(view)
    while (view := run.next_tick()) is not None:
        pairs.append((run.truth, view))
        try:
            sp = planner.plan(view)
        except PlannerStuck as e:
            run.end_with("stuck", str(e))
            break
        run.apply(sp)
    return pairs
