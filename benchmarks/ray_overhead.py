"""Ray's overhead: the same sweep on the local executor and on a local 2-CPU Ray instance, same run.

    python benchmarks/ray_overhead.py [--seeds 0-9] [--repeat 2]

Reports the sweep time of each (from the first episode handed out to the last one written, so that
Ray's start-up, reported apart, is not counted) and their ratio; the two sides alternate and the best
of each is compared, as in perf.py (the machine is shared).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from quadplan.sweeps import bench  # noqa: E402


def timed(sweep, executor: str, workers: int) -> tuple[float, float, float]:
    """(sweep seconds from the first episode handed out to the last one written, start-up seconds,
    shut-down seconds)."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        pool = bench.make_executor(executor, workers, plugins=(), episode_timeout=sweep.episode_timeout)
        startup = time.perf_counter() - t0
        marks = {}
        close = pool.close

        def timed_close():           # called once the last episode is in the log
            marks["done"] = time.perf_counter()
            close()
            marks["closed"] = time.perf_counter()

        pool.close = timed_close
        t1 = time.perf_counter()
        res = bench.run_sweep(sweep, Path(tmp) / "out", workers=workers, progress="none", executor=pool)
        assert res.ran == len(sweep.jobs)
        return marks["done"] - t1, startup, marks["closed"] - marks["done"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", default="0-19", help="seeds of each family (default 0-19)")
    p.add_argument("--repeat", type=int, default=2, help="pairs of runs (default 2)")
    args = p.parse_args(argv)
    sweep = bench.plan_sweep("fcdapf,astar,vo", "paper-dynamic,crossing,swarm", args.seeds)
    local, ray, startups, stops = [], [], [], []
    for _ in range(args.repeat):
        local.append(timed(sweep, "local", 2)[0])
        t, s, stop = timed(sweep, "ray", 2)
        ray.append(t)
        startups.append(s)
        stops.append(stop)
    print(f"{len(sweep.jobs)} episodes on 2 CPUs: local {min(local):.1f} s, Ray {min(ray):.1f} s "
          f"(best of {args.repeat}); Ray / local throughput = {min(local) / min(ray):.2f}")
    print(f"Ray start-up (ray.init and the actors) {min(startups):.1f}-{max(startups):.1f} s and shut-down "
          f"{min(stops):.1f}-{max(stops):.1f} s, not counted above")
    return 0


if __name__ == "__main__":
    sys.exit(main())
