"""How many finished episodes the sweep driver can absorb, and what that means for a cluster.

The driver is the single writer of a sweep: every result that comes back is written to
`trajectories/*.npz` (temp file, fsync, rename) and appended to `episodes.jsonl` (flush, fsync), and
the progress bar is updated. This measures that path alone, with a fake executor that hands back a
real episode's result instantly, through the same `run_sweep` as a real sweep:

    python benchmarks/driver_throughput.py [--episodes 3000]

and, for comparison, the cost of one episode of the default suite on one core (from a real short
sweep), to say how many cores one driver can keep busy.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from quadplan.sweeps import bench  # noqa: E402
from quadplan.sweeps.executor import Executor, run_job  # noqa: E402


class InstantExecutor(Executor):
    """Hands back a copy of one real result for every job, at once."""

    name = "instant"

    def __init__(self, template: dict):
        self.template = template

    def run(self, jobs, config):
        for job in jobs:
            record = dict(self.template["record"], scenario=job.scenario, planner=job.planner, seed=job.seed)
            yield job, {"record": record, "trajectory": self.template["trajectory"], "observer": None}

    def close(self):
        pass

    def kill(self):
        pass


def driver_rate(n: int, template: dict) -> float:
    """Records per second through run_sweep's durable log (npz + fsync'ed JSON line each)."""
    sweep = bench.plan_sweep("straight", "paper-dynamic", f"0-{n - 1}")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = bench.run_sweep(sweep, Path(tmp) / "out", progress="none", executor=InstantExecutor(template))
        dt = time.perf_counter() - t0
    assert res.ran == n
    return n / dt


def episode_cost() -> float:
    """Median wall seconds per episode of the default suite's planners on a few of its worlds, one core."""
    walls = []
    for scenario in ("paper-static", "paper-dynamic", "crossing:0", "swarm:0", "dense:0"):
        for planner in ("fcdapf", "astar", "vo", "dstar-lite"):
            res = run_job(bench.Job(scenario, planner, 0))
            walls.append(res["record"]["wall_time"])
    return statistics.median(walls)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=3000, help="records pushed through the driver (default 3000)")
    args = p.parse_args(argv)
    template = run_job(bench.Job("paper-dynamic", "fcdapf", 0))
    rates = [driver_rate(args.episodes, template) for _ in range(3)]
    rate = max(rates)
    cost = episode_cost()
    cores = rate * cost
    print(f"driver: {rate:,.0f} episode records/s through the durable log (best of 3: "
          f"{', '.join(f'{r:,.0f}' for r in rates)})")
    print(f"episode: {cost:.3f} s of wall time per episode on one core (median over the default suite's planners)")
    print(f"one driver keeps about {cores:,.0f} cores busy; a 100k-episode study is "
          f"{100_000 * cost / 3600:,.1f} core-hours, {100_000 / rate:,.0f} s of driver time")
    for n_cores in (2, 32, 128, 512):
        hours = 100_000 * cost / n_cores / 3600
        limit = " (driver-bound)" if n_cores > cores else ""
        print(f"  {n_cores:>4} cores: {max(hours, 100_000 / rate / 3600) * 60:,.1f} min{limit}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
