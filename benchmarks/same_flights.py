"""The same flights before and after a change of the planners' fast paths: records and telemetry compared.

    python benchmarks/same_flights.py --save before.json      # in the tree before the change
    python benchmarks/same_flights.py --check before.json     # in the tree after it

Flies every local planner whose inner loops are kernels (fcd, fcdapf, fcd-online, apf, vo) over the paper
worlds, the built-in scenarios and one world of each family, a few seeds each, under `oracle`, `noisy` and
`range-3`, and keeps each episode's record without its wall-clock fields (metrics.WALL_CLOCK_KEYS) and a
digest of its telemetry (every position, velocity and setpoint logged, to the bit). --check flies them again
and lists every episode whose record or telemetry differs; it exits 1 if any does.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "disable")

import numpy as np  # noqa: E402

from quadplan.flight.metrics import WALL_CLOCK_KEYS  # noqa: E402
from quadplan.flight.sim import run_episode  # noqa: E402
from quadplan.worlds.scenario import load_scenario  # noqa: E402

PLANNERS = ("fcd", "fcdapf", "fcd-online", "apf", "vo")
WORLDS = ("paper-static", "paper-dynamic", "head-on", "u-trap", "slalom", "wall-gap", "sparse:1", "dense:1",
          "crossing:1", "trap:1", "corridor:1", "swarm:1")
SEEDS = (0, 1, 2)
CONDITIONS = ("oracle", "noisy", "range-3")


def fly(scenario, planner: str, seed: int, condition: str) -> dict:
    """One episode: its record less the wall-clock fields, and a digest of its telemetry."""
    episode = run_episode(scenario, planner, seed=seed, condition=condition)
    record = {k: v for k, v in episode.record.items() if k not in WALL_CLOCK_KEYS}
    digest = hashlib.sha256()
    for name in sorted(episode.telemetry):
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(episode.telemetry[name]).tobytes())
    return {"record": record, "telemetry": digest.hexdigest()}


def flights() -> dict:
    out = {}
    for world in WORLDS:
        scenario = load_scenario(world)
        for planner in PLANNERS:
            for seed in SEEDS:
                for condition in CONDITIONS:
                    out[f"{world}/{planner}/{seed}/{condition}"] = fly(scenario, planner, seed, condition)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--save", help="write the flights to this JSON file")
    group.add_argument("--check", help="compare the flights with those saved in this JSON file")
    args = ap.parse_args(argv)
    now = json.loads(json.dumps(flights()))         # as saved: tuples become lists
    if args.save:
        with open(args.save, "w") as f:
            json.dump(now, f, indent=1, sort_keys=True)
        print(f"{len(now)} flights saved to {args.save}")
        return 0
    with open(args.check) as f:
        before = json.load(f)
    differ = sorted(k for k in before.keys() | now.keys() if before.get(k) != now.get(k))
    for k in differ:
        b, n = before.get(k), now.get(k)
        if b is None or n is None:
            print(f"{k}: only {'after' if b is None else 'before'}")
            continue
        fields = [f for f in b["record"].keys() | n["record"].keys() if b["record"].get(f) != n["record"].get(f)]
        print(f"{k}: record fields {sorted(fields)}" + ("" if b["telemetry"] == n["telemetry"] else ", telemetry"))
    print(f"{len(now)} flights, {len(differ)} differ")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
