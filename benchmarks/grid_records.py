"""The records check of the grid planners: fly them, save their records, compare two saves.

    python benchmarks/grid_records.py save OUT.json [--seeds 0,1] [--instances 3]
                                                    [--planners astar,thetastar,dstar-lite,vo]
    python benchmarks/grid_records.py compare BEFORE.json AFTER.json

Every grid planner (and vo, which searches with Theta* on the same grid) over the default suite's
worlds (each family by its first instances), a few seeds, under the oracle and two sensing
conditions (limited range: the static layer grows; noise: the movers jump). A change to the grid
code that claims to keep the algorithms' results must leave these records identical but for the
wall-clock fields: run `save` before the change (e.g. on a pristine checkout of main:
`cd /work/base && PYTHONPATH=/work/base python /path/to/benchmarks/grid_records.py save before.json`)
and after it, then `compare`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

os.environ.setdefault("MUJOCO_GL", "disable")

from quadplan.flight.metrics import WALL_CLOCK_KEYS  # noqa: E402
from quadplan.flight.sim import run_episode  # noqa: E402
from quadplan.sweeps.suite import default_scenarios  # noqa: E402
from quadplan.worlds.scenario import load_scenario  # noqa: E402

GRID_PLANNERS = "astar,thetastar,dstar-lite,vo"
CONDITIONS = ("oracle", "range-3", "noisy")


def scenario_refs(instances: int) -> list[str]:
    """The default suite's worlds: the built-ins as they are, each family by its first instances."""
    return [ref for name in default_scenarios()
            for ref in ([name] if name.startswith("paper") else [f"{name}:{k}" for k in range(instances)])]


def fly(planners: list[str], seeds: list[int], instances: int) -> dict[str, dict]:
    out = {}
    for ref in scenario_refs(instances):
        scenario = load_scenario(ref)
        for planner in planners:
            for condition in CONDITIONS:
                for seed in seeds if condition == "oracle" else seeds[:1]:
                    rec = run_episode(scenario, planner, seed=seed, condition=condition).record
                    key = f"{ref} | {planner} | {condition} | {seed}"
                    out[key] = {k: v for k, v in rec.items() if k not in WALL_CLOCK_KEYS}
                    print(key, rec["status"], f"{rec['wall_time']:.2f} s", flush=True)
    return out


def same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("save")
    s.add_argument("out")
    s.add_argument("--seeds", default="0,1")
    s.add_argument("--planners", default=GRID_PLANNERS)
    s.add_argument("--instances", type=int, default=3, help="instances of each family (default 3)")
    c = sub.add_parser("compare")
    c.add_argument("before")
    c.add_argument("after")
    args = p.parse_args(argv)
    if args.cmd == "save":
        recs = fly(args.planners.split(","), [int(x) for x in args.seeds.split(",")], args.instances)
        with open(args.out, "w") as f:
            json.dump(recs, f, indent=1, sort_keys=True, default=str)
        print(f"{len(recs)} records -> {args.out}")
        return 0
    with open(args.before) as f:
        before = json.load(f)
    with open(args.after) as f:
        after = json.load(f)
    differ = 0
    for key in sorted(set(before) | set(after)):
        a, b = before.get(key), after.get(key)
        if a is None or b is None:
            print(f"{key}: only in {'after' if a is None else 'before'}")
            differ += 1
            continue
        fields = [k for k in sorted(set(a) | set(b)) if not same(a.get(k), b.get(k))]
        if fields:
            differ += 1
            print(f"{key}: differs in {', '.join(fields)}")
    print(f"{len(before)} before, {len(after)} after, {differ} differ")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
