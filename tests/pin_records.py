"""Regenerate tests/data/pinned_records.json (run only when a change of results is intended and explained).

    python tests/pin_records.py
"""

import json
from pathlib import Path

from quadplan.flight.sim import run_episode
from quadplan.worlds.scenario import load_scenario

CASES = [("paper-static", "fcdapf", 0), ("paper-dynamic", "fcd", 0), ("paper-dynamic", "fcdapf", 1),
         ("slalom", "astar", 1), ("head-on", "vo", 2), ("u-trap", "apf", 1), ("wall-gap", "dstar-lite", 0),
         ("paper-static", "thetastar", 3), ("slalom", "straight", 0), ("sparse:0", "ppo", 0)]
PINNED = ["status", "time_to_goal", "sim_time", "collisions", "first_collision", "path_length", "min_clearance",
          "control_effort"]
PATH = Path(__file__).parent / "data" / "pinned_records.json"


def pinned(scenario: str, planner: str, seed: int) -> dict:
    rec = run_episode(load_scenario(scenario), planner, seed=seed).record
    return {k: rec[k] for k in PINNED}


if __name__ == "__main__":
    data = [{"scenario": s, "planner": p, "seed": n, "record": pinned(s, p, n)} for s, p, n in CASES]
    PATH.write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {len(data)} records to {PATH}")
