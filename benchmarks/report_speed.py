"""Wall time of the report step (`python -m quadplan.outputs.report DIR`) of one source tree against another.

The same results directory (copied once per run, so each starts from the same files), alternating
between the trees `--repeats` times; prints every run's wall time and CPU time (user + system, of the
report and its worker processes) and the ratios of the fastest runs (the least disturbed by other load
on the machine) and of the medians. Worker processes shorten the wall time only on idle cores: the CPU
time says what the work costs.

    python benchmarks/report_speed.py RESULTS --before /work/base [--after .] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(tree: Path, results: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one report of a fresh copy of `results` by the code in `tree`."""
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "res"
        shutil.copytree(results, copy, ignore=shutil.ignore_patterns("plots"))
        env = dict(os.environ, PYTHONPATH=str(tree), MUJOCO_GL="disable")
        t0, c0 = time.perf_counter(), _cpu()
        subprocess.run([sys.executable, "-m", "quadplan.outputs.report", str(copy)], cwd=tree, env=env, check=True,
                       stdout=subprocess.DEVNULL)
        return time.perf_counter() - t0, _cpu() - c0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", type=Path)
    p.add_argument("--before", type=Path, required=True)
    p.add_argument("--after", type=Path, default=Path(__file__).resolve().parent.parent)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args(argv)
    runs: dict[str, list[tuple[float, float]]] = {"before": [], "after": []}
    for _ in range(a.repeats):
        for name, tree in (("before", a.before), ("after", a.after)):
            runs[name].append(timed(tree.resolve(), a.results))
            print(f"{name}: {runs[name][-1][0]:.2f} s wall, {runs[name][-1][1]:.2f} s CPU", flush=True)
    for k, what in ((0, "wall"), (1, "CPU")):
        b, f = [r[k] for r in runs["before"]], [r[k] for r in runs["after"]]
        print(f"{what}: fastest before {min(b):.2f} s, after {min(f):.2f} s, after/before {min(f) / min(b):.2f}; "
              f"median before {statistics.median(b):.2f} s, after {statistics.median(f):.2f} s, "
              f"after/before {statistics.median(f) / statistics.median(b):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
