"""Sweep throughput of `quadplan bench` on 1 and N workers: episodes and simulated seconds per wall second.

The same small suite is run once per worker count into a temporary directory, through the same
`plan_sweep` / `run_sweep` the CLI uses, so the numbers include everything a sweep pays for: worker
start-up (spawned processes import MuJoCo and dm_control), world building, the episodes, the parent's
fsync'ed writes. One worker runs in-process (no start-up). Parallel efficiency = speed-up / workers.
It also checks that the records are the same for every worker count (apart from wall-clock fields).

    python benchmarks/sweep_throughput.py                    # 1 and 2 workers
    python benchmarks/sweep_throughput.py --workers 1,2,4 --json benchmarks/out/sweep_throughput.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

from quadplan.sweeps import bench  # noqa: E402


def run(planners: str, scenarios: str, seeds: str, workers: int) -> dict:
    sweep = bench.plan_sweep(planners, scenarios, seeds)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = bench.run_sweep(sweep, Path(tmp) / "out", workers=workers, progress="none")
        wall = time.perf_counter() - t0
        recs = list(bench.read_episodes(Path(tmp) / "out").values())
    sim = sum(r["sim_time"] for r in recs)
    episode_wall = sum(r["wall_time"] for r in recs)
    return {"workers": workers, "episodes": result.ran, "wall_s": wall, "sim_s": sim,
            "episode_wall_s": episode_wall, "episodes_per_s": result.ran / wall, "sim_s_per_s": sim / wall,
            "records": {tuple(k): {f: v for f, v in r.items() if f not in bench.WALL_CLOCK_FIELDS}
                        for k, r in ((bench.Job(r["scenario"], r["planner"], r["seed"]).key, r) for r in recs)}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--planners", default="straight,apf,fcdapf")
    ap.add_argument("--scenarios", default="paper-static,paper-dynamic,crossing:0-5")
    ap.add_argument("--seeds", default="0-2")
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    ap.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = ap.parse_args(argv)
    counts = [int(w) for w in args.workers.split(",")]
    runs = [run(args.planners, args.scenarios, args.seeds, w) for w in counts]
    base = runs[0]
    print(f"suite: planners {args.planners}; scenarios {args.scenarios}; seeds {args.seeds}; "
          f"{base['episodes']} episodes, {base['sim_s']:.0f} s simulated; {os.cpu_count()} cores")
    print(f"{'workers':>7} {'wall s':>8} {'episodes/s':>11} {'sim-s/s':>9} {'speed-up':>9} {'efficiency':>11}")
    same = True
    for r in runs:
        speedup = base["wall_s"] / r["wall_s"] * base["workers"]
        r["speedup"], r["efficiency"] = speedup, speedup / r["workers"]
        same &= r["records"] == base["records"]
        print(f"{r['workers']:>7} {r['wall_s']:>8.1f} {r['episodes_per_s']:>11.2f} {r['sim_s_per_s']:>9.1f} "
              f"{speedup:>9.2f} {100 * r['efficiency']:>10.0f}%")
    print(f"per-episode wall time (sum over episodes, 1 worker): {base['episode_wall_s']:.1f} s of "
          f"{base['wall_s']:.1f} s; records identical across worker counts: {'yes' if same else 'NO'}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(
            {"suite": {"planners": args.planners, "scenarios": args.scenarios, "seeds": args.seeds},
             "cpu_count": os.cpu_count(), "identical_records": same,
             "runs": [{k: v for k, v in r.items() if k != "records"} for r in runs]}, indent=2) + "\n")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
